"""The report of a ``study``: the paper's claims, figure by figure, with rliable's aggregates.

``python -m sb3_pointcloud study-report --study-dir results/arch_study [--storage URL] [--out DIR]``

Reads the finished trials from the study's storage (their user attributes hold everything, so
a database study needs no shared files) and writes to ``--out`` (default: the study folder):

- ``claim_<n>.png`` for each of the paper's claims: the training returns smoothed with the
  paper's EMA 0.99 (left) and the masked evaluations during training (right), the mean over
  seeds with its 95 % t-interval shaded, and the baselines' protocol means as dashed lines;
- ``report.json`` and ``report.md``: per arch, each seed's protocol points at the last step;
  the IQM over runs x layouts with a stratified-bootstrap 95 % CI (rliable), the same for the
  area under the points-versus-step curve; per claim, rliable's probability of improvement
  for each of its pairs with a bootstrap CI, and a verdict at this budget.

Verdicts: a claim "X is better than Y" is *confirmed* when the CI of P(X > Y) lies above 0.5,
*contradicted* when it lies below, *inconclusive* otherwise; "X and Y converge to the same
result" is *consistent* when the CI contains 0.5, *contradicted* when it does not. A test with
fewer than 3 training seeds of an arch gets no verdict (the bootstrap over runs cannot see the
seed-to-seed spread); a baseline is one deterministic run over the same layouts.
"""

from __future__ import annotations

import json
import os

import numpy as np

from . import stats
from .io import atomic_write

# The paper's claims about its architectures (§V), as tests on the study's runs. A test is
# (x, y, metric, relation): metric "final" = the protocol's points at the last step per layout;
# "learning" = the masked evaluations during training, one task per evaluation step (how fast
# it learns: P(X > Y) is then the chance that X is ahead at a random point of training).
CLAIMS = (
    {"id": 1, "text": "Cs256s128h1 overtakes Ss512s512h1 at the end",
     "archs": ("Cs256s128h1", "Ss512s512h1"), "tests": (("Cs256s128h1", "Ss512s512h1", "final", ">"),)},
    {"id": 2, "text": "Eight heads learn faster and converge to the same result",
     "archs": ("Cs256s128h8", "Cs256s128h1", "Cs32h8", "Cs32h1"),
     "tests": (("Cs256s128h8", "Cs256s128h1", "learning", ">"), ("Cs256s128h8", "Cs256s128h1", "final", "="),
               ("Cs32h8", "Cs32h1", "learning", ">"), ("Cs32h8", "Cs32h1", "final", "="))},
    {"id": 3, "text": "With only 32 FPS points (Cs32h1, Cs32h8) it still learns",
     "archs": ("Cs32h1", "Cs32h8"), "tests": (("Cs32h1", "random", "final", ">"), ("Cs32h8", "random", "final", ">"))},
    {"id": 4, "text": "Without the kNN embedding (Ss0s0h8) it is worse",
     "archs": ("Ss256s128h8", "Cs256s128h8", "Ss0s0h8"),
     "tests": (("Ss256s128h8", "Ss0s0h8", "final", ">"), ("Cs256s128h8", "Ss0s0h8", "final", ">"))},
)
BASELINES = ("random", "greedy")
MIN_SEEDS = 3  # a verdict needs at least this many training seeds of each arch it compares


def load_runs(study) -> tuple[dict, dict[str, list[dict]]]:
    """The study's config, and arch -> finished runs (one per seed and other factors; a grid
    point run twice keeps its latest)."""
    from optuna.trial import TrialState

    from .study import grid_key

    config = study.user_attrs.get("config")
    if config is None:
        raise SystemExit(f"study {study.study_name!r} has no config: it was not made by `sb3_pointcloud study`")
    latest: dict[str, dict] = {}
    for t in sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.number):
        latest[grid_key(t.params)] = {"params": dict(t.params), "number": t.number, **t.user_attrs}
    runs: dict[str, list[dict]] = {}
    for r in latest.values():
        runs.setdefault(r["params"]["arch"], []).append(r)
    for rs in runs.values():
        rs.sort(key=lambda r: r["params"]["seed"])
    return config, runs


def baseline_runs(config: dict, study_dir: str, names=BASELINES) -> dict[str, dict]:
    """The baselines on the study's protocol (the same layouts), cached in ``baselines.json``."""
    path = os.path.join(study_dir, "baselines.json")
    cached = json.load(open(path)) if os.path.exists(path) else {}
    key = json.dumps([config["env"], config["env_kwargs"], config["protocol_episodes"], config["protocol_steps"]])
    if cached.get("key") != key:
        cached = {"key": key, "agents": {}}
    missing = [n for n in names if n not in cached["agents"]]
    if missing:
        from .evaluation import load_agent, run_agent
        from .experiment import make_env

        env_kwargs = {k: v for k, v in config["env_kwargs"].items() if k not in ("max_episode_steps", "time_horizon")}
        for name in missing:
            env = make_env(config["env"], env_kwargs, config["protocol_steps"])
            run = run_agent(load_agent(name, env, seed=0), env, config["protocol_episodes"], config["protocol_steps"])
            pts = run["points"].astype(np.float64)
            cached["agents"][name] = {"finals": pts[:, -1].tolist(), "aucs": pts[:, 1:].mean(axis=1).round(3).tolist()}
            env.close()
        atomic_write(path, lambda f: json.dump(cached, f))
    return cached["agents"]


def _scores(runs: list[dict], metric: str) -> np.ndarray:
    """(runs, tasks): per layout for the protocol metrics, one task for the learning curve."""
    if metric == "final":
        return np.array([r["finals"] for r in runs], dtype=np.float64)
    if metric == "auc":
        return np.array([r["aucs"] for r in runs], dtype=np.float64)
    if metric == "learning":
        # The evaluation steps every run has (a run resumed from a checkpoint may repeat one:
        # its latest value counts), as tasks.
        per_run = [dict(zip(r["curve"]["eval_steps"], r["curve"]["eval_mean"])) for r in runs]
        steps = sorted(set.intersection(*(set(d) for d in per_run))) if per_run else []
        if not steps:
            return np.full((len(runs), 1), np.nan)
        return np.array([[d[s] for s in steps] for d in per_run], dtype=np.float64)
    raise ValueError(f"unknown metric {metric!r}")


def iqm(scores: np.ndarray, reps: int = 2000) -> tuple[float, float, float]:
    return stats.iqm(scores, reps=reps)


def prob_improvement(x: np.ndarray, y: np.ndarray, reps: int = 2000) -> tuple[float, float, float]:
    return stats.probability_of_improvement(x, y, reps=reps)


def verdict(relation: str, lo: float, hi: float) -> str:
    if relation == ">":
        return "confirmed" if lo > 0.5 else "contradicted" if hi < 0.5 else "inconclusive"
    return "consistent" if lo <= 0.5 <= hi else "contradicted"


def _t_band(curves: list[tuple[np.ndarray, np.ndarray]], n: int = 100):
    """Mean and 95 % t-interval over seeds of curves interpolated onto a shared step grid."""
    curves = [(s, v) for s, v in curves if len(s) > 1]
    if not curves:
        return None
    end = min(s[-1] for s, _ in curves)
    start = max(s[0] for s, _ in curves)
    if end <= start:
        return None
    grid = np.linspace(start, end, n)
    ys = np.stack([np.interp(grid, s, v) for s, v in curves])
    mean, half = stats.t_interval(ys)
    return grid, mean, mean - half, mean + half


def plot_claim(claim: dict, runs: dict[str, list[dict]], path: str, baselines: dict | None = None) -> bool:
    from .plots import _plt

    archs = [a for a in claim["archs"] if a in runs]
    if not archs:
        return False
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
    for i, arch in enumerate(archs):
        colour = f"C{i}"
        for ax, (xs, ys) in zip(axes, (("train_steps", "train_return_ema99"), ("eval_steps", "eval_mean"))):
            band = _t_band([(np.asarray(r["curve"].get(xs, []), float), np.asarray(r["curve"].get(ys, []), float))
                            for r in runs[arch]])
            if band is None:
                continue
            grid, mean, lo, hi = band
            ax.plot(grid, mean, color=colour, label=f"{arch} ({len(runs[arch])} seeds)")
            ax.fill_between(grid, lo, hi, color=colour, alpha=0.2, linewidth=0)
    for j, (name, b) in enumerate((baselines or {}).items()):  # their protocol means, for scale
        axes[1].axhline(float(np.mean(b["finals"])), color="0.4", linestyle=("--", ":")[j % 2], linewidth=0.9,
                        label=f"{name} (protocol, step 100)")
    axes[0].set_title("training return, EMA 0.99")
    axes[1].set_title("masked evaluation during training")
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    axes[0].set_ylabel("|T| + |F| per episode")
    fig.suptitle(f"claim {claim['id']}: {claim['text']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def _mean_minutes(seconds: list) -> float | None:
    """Mean minutes over the runs that recorded them (runs of older versions did not)."""
    known = [v for v in seconds if v is not None]
    return round(float(np.mean(known)) / 60, 1) if known else None


def build_report(config: dict, runs: dict[str, list[dict]], baselines: dict[str, dict]) -> dict:
    archs = {}
    for arch, rs in runs.items():
        finals, aucs = _scores(rs, "final"), _scores(rs, "auc")
        archs[arch] = {
            "seeds": [r["params"]["seed"] for r in rs],
            "final_per_seed": [round(float(v), 2) for v in finals.mean(1)],
            "final_iqm": [round(v, 2) for v in iqm(finals)],
            "auc_iqm": [round(v, 2) for v in iqm(aucs)],
            "learning_per_seed": [round(float(v), 2) for v in _scores(rs, "learning").mean(1)],
            "train_minutes_per_run": round(float(np.mean([r.get("train_seconds", np.nan) for r in rs])) / 60, 1),
            "train_cpu_minutes_per_run": _mean_minutes([r.get("train_cpu_seconds") for r in rs]),
        }
    pool = runs
    claims = []
    for c in CLAIMS:
        tests = []
        for x, y, metric, rel in c["tests"]:
            entry = {"x": x, "y": y, "metric": metric, "relation": rel}
            xs = ys = None
            if y in baselines and metric == "final":
                ys = np.array([baselines[y]["finals"]], dtype=np.float64)
                xs = _scores(pool[x], metric) if x in pool else None
            elif x in pool and y in pool:  # scored together: the same tasks (layouts, eval steps)
                both = _scores(pool[x] + pool[y], metric)
                xs, ys = both[: len(pool[x])], both[len(pool[x]):]
            if xs is None or ys is None or np.isnan(xs).any() or np.isnan(ys).any():
                entry["verdict"] = "not run"
            else:
                p, lo, hi = prob_improvement(xs, ys)
                entry.update(p=round(p, 3), ci=[round(lo, 3), round(hi, 3)], runs=[len(xs), len(ys)])
                few = len(xs) < MIN_SEEDS or (y not in baselines and len(ys) < MIN_SEEDS)
                # With one or two runs the bootstrap over runs cannot see the seed-to-seed spread.
                entry["verdict"] = f"too few seeds (needs {MIN_SEEDS})" if few else verdict(rel, lo, hi)
            tests.append(entry)
        claims.append({"id": c["id"], "text": c["text"], "tests": tests})
    base = {n: {"final_mean": round(float(np.mean(b["finals"])), 2), "auc_mean": round(float(np.mean(b["aucs"])), 2)}
            for n, b in baselines.items()}
    return {"config": config, "archs": archs, "baselines": base, "claims": claims}


def markdown(report: dict) -> str:
    cfg = report["config"]
    lines = [f"Study: {cfg['algo']} on {cfg['env']}, {cfg['n_timesteps']:,} env steps per run, widths {cfg['widths']}; "
             f"protocol {cfg['protocol_episodes']} layouts x {cfg['protocol_steps']} steps.", "",
             "| arch | seeds | points at the last step, per seed | IQM (95 % CI) | AUC IQM (95 % CI) | "
             "learning (mean masked eval) per seed | wall minutes per run | CPU minutes per run |",
             "|---|---|---|---|---|---|---|---|"]
    for arch, a in sorted(report["archs"].items()):
        f, u = a["final_iqm"], a["auc_iqm"]
        lines.append(f"| {arch} | {len(a['seeds'])} | {' / '.join(f'{v:.1f}' for v in a['final_per_seed'])} | "
                     f"{f[0]:.1f} [{f[1]:.1f}, {f[2]:.1f}] | {u[0]:.1f} [{u[1]:.1f}, {u[2]:.1f}] | "
                     f"{' / '.join(f'{v:.1f}' for v in a['learning_per_seed'])} | {a['train_minutes_per_run']} | "
                     f"{'-' if a.get('train_cpu_minutes_per_run') is None else a['train_cpu_minutes_per_run']} |")
    for n, b in report["baselines"].items():
        lines.append(f"| {n} (baseline) | - | {b['final_mean']:.1f} | | {b['auc_mean']:.1f} (mean) | | | |")
    lines += ["", "| claim | test | P(X > Y) (95 % CI) | runs X, Y | verdict |", "|---|---|---|---|---|"]
    for c in report["claims"]:
        for t in c["tests"]:
            rel = "better than" if t["relation"] == ">" else "same as"
            p = f"{t['p']:.3f} [{t['ci'][0]:.3f}, {t['ci'][1]:.3f}]" if "p" in t else "-"
            runs = f"{t['runs'][0]}, {t['runs'][1]}" if "runs" in t else "-"
            lines.append(f"| {c['id']}. {c['text']} | {t['x']} {rel} {t['y']} ({t['metric']}) | {p} | {runs} | "
                         f"{t['verdict']} |")
    return "\n".join(lines) + "\n"


def run_report(args) -> int:
    import optuna

    from .study import open_storage

    storage = open_storage(args.storage, args.study_dir, 60, 300, 3)
    try:
        study = optuna.load_study(study_name=args.study_name, storage=storage)
    except KeyError:
        raise SystemExit(f"no study {args.study_name!r} in {args.storage or os.path.join(args.study_dir, 'journal.log')}") from None
    config, runs = load_runs(study)
    if not runs:
        raise SystemExit(f"study {args.study_name!r} has no finished trial yet")
    out = args.out or args.study_dir
    os.makedirs(out, exist_ok=True)
    baselines = baseline_runs(config, args.study_dir) if not args.no_baselines else {}
    report = build_report(config, runs, baselines)
    for c in CLAIMS:
        if plot_claim(c, runs, os.path.join(out, f"claim_{c['id']}.png"), baselines):
            report.setdefault("figures", []).append(f"claim_{c['id']}.png")
    text = markdown(report)
    atomic_write(os.path.join(out, "report.json"), lambda f: json.dump(report, f, indent=1))
    atomic_write(os.path.join(out, "report.md"), lambda f: f.write(text))
    print(text)
    print(f"wrote {os.path.join(out, 'report.md')}, report.json and {len(report.get('figures', []))} claim figures")
    return 0


def add_parser(sub) -> None:
    r = sub.add_parser("study-report", help="figures, rliable aggregates and a table for a `study`",
                       description=__doc__.split("\n\n")[0])
    r.add_argument("--study-dir", required=True)
    r.add_argument("--study-name", default="arch-study")
    r.add_argument("--storage", default=None, help="as for `study` (default: <study-dir>/journal.log)")
    r.add_argument("--out", default=None, help="where to write (default: the study folder)")
    r.add_argument("--no-baselines", action="store_true", help="skip the random / greedy protocol runs")
    r.set_defaults(func=run_report)
