"""The main job: train the shipped default over seeds, play each on the protocol against greedy, report.

``python -m sb3_pointcloud main-job --seeds 0 1 2 3 4 --steps 50000 --out runs/main`` (``make train``)

- Each seed trains as its own process, ``python -m sb3_pointcloud train --algo rainbow --env
  SearchCoverage-v0`` with the shipped ``zoo_configs/rainbow.yml``, one torch thread each, and
  ``--jobs`` processes at a time (default: one per core). Small tensors gain little from a
  second thread, and more processes than cores only stretch each run's CPU time.
- Resumable: a seed whose final model exists is not trained again, and a killed seed resumes
  from its last checkpoint (every 10k steps). Rerun the same command.
- Then the protocol (``--episodes`` layouts x 100 steps, ``reset(seed=0..)``), plain play
  (masked, deterministic), for each seed's final model and for greedy, and one report
  (:mod:`.report`): steps 5, 20, 50, 100 and the area, with each seed's CPU-minutes.
- Everything is written under ``--out`` (``runs/`` is ignored by git); nothing committed is read.
- ``--preset NAME`` trains a ``NAME-SearchCoverage-v0`` section of the YAML instead (a row of
  docs/results.md's "Tried, not adopted"), at that section's ``n_timesteps`` unless ``--steps``
  is given: the same table for an ablation's seeds.
"""

from __future__ import annotations

import glob
import json
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

from .io import atomic_write

ENV_ID, ALGO = "SearchCoverage-v0", "rainbow"
EVAL_STEPS = 100


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _child_env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def run_logged(cmd: list[str], log: str) -> dict[str, float]:
    """Run ``cmd`` with its output appended to ``log``; its user, system and wall seconds.
    A failure raises, with the end of the log."""
    os.makedirs(os.path.dirname(log), exist_ok=True)
    start = time.monotonic()
    with open(log, "a") as fh:
        fh.write(f"$ {' '.join(cmd)}\n")
        fh.flush()
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=_child_env())
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        with open(log) as fh:
            tail = "".join(fh.readlines()[-15:])
        raise RuntimeError(f"`{' '.join(cmd[2:5])} ...` failed (exit {proc.returncode}); the end of {log}:\n{tail}")
    return {"user_s": usage.ru_utime, "sys_s": usage.ru_stime, "wall_s": time.monotonic() - start}


def config_steps(preset: str | None = None) -> int:
    """The env steps a seed of the shipped section (or of ``preset``'s) trains for."""
    from .zoo import config_section

    return int(float(config_section(ALGO, ENV_ID, preset)["n_timesteps"]))


class Seed:
    """One training seed's folder: ``<out>/seed<S>/`` holds the zoo's log folders and train.log."""

    def __init__(self, out: str, seed: int, steps: int, preset: str | None = None) -> None:
        self.seed, self.steps, self.preset = seed, steps, preset
        self.dir = os.path.join(out, f"seed{seed}")
        self.model = os.path.join(out, "models", f"seed{seed}.zip")  # a short, distinct agent label
        self.eval_dir = os.path.join(out, "eval", f"seed{seed}")
        self.cpu_file = os.path.join(self.dir, "cpu.json")

    def _runs(self) -> list[str]:
        runs = glob.glob(os.path.join(self.dir, ALGO, f"{ENV_ID}_*"))
        return sorted(runs, key=lambda p: int(p.rsplit("_", 1)[1]))

    def final(self) -> str | None:
        """The newest run's final model (a 0-byte file, from a kill during the save, does not count)."""
        done = [os.path.join(r, f"{ENV_ID}.zip") for r in self._runs()]
        done = [z for z in done if os.path.isfile(z) and os.path.getsize(z)]
        return done[-1] if done else None

    def checkpoint(self) -> str | None:
        found = [os.path.join(r, "checkpoint", "model.zip") for r in self._runs()]
        found = [c for c in found if os.path.isfile(c)]
        return found[-1] if found else None

    def steps_done(self) -> int:
        """Env steps so far, from the runs' monitor files (episode lengths), at most ``steps``."""
        if self.final():
            return self.steps
        total = 0
        for monitor in glob.glob(os.path.join(self.dir, ALGO, f"{ENV_ID}_*", "*.monitor.csv")):
            try:
                with open(monitor) as fh:
                    lines = fh.read().splitlines()[2:]  # a JSON header, then the column names
                total += sum(int(float(line.split(",")[1])) for line in lines if line.count(",") >= 2)
            except (OSError, ValueError, IndexError):
                continue
        return min(total, self.steps)

    def train(self) -> None:
        if self.final():
            return
        cmd = [sys.executable, "-m", "sb3_pointcloud", "train", "--algo", ALGO, "--env", ENV_ID,
               "-n", str(self.steps), "-f", self.dir, "--seed", str(self.seed), "--eval-freq", "5000",
               "--eval-episodes", "5", "--num-threads", "1"] + (["--preset", self.preset] if self.preset else [])
        ckpt = self.checkpoint()
        if ckpt:
            cmd += ["-i", ckpt]
        cpu = run_logged(cmd, os.path.join(self.dir, "train.log"))
        before = self.cpu()
        total = {k: round(before.get(k, 0.0) + v, 1) for k, v in cpu.items()}  # a resumed run adds up
        atomic_write(self.cpu_file, lambda fh: json.dump(total, fh))

    def cpu(self) -> dict[str, float]:
        try:
            with open(self.cpu_file) as fh:
                return json.load(fh)
        except (OSError, ValueError):
            return {}

    def evaluate(self, episodes: int) -> None:
        final = self.final()
        if final is None:
            raise RuntimeError(f"seed {self.seed} has no final model under {self.dir}")
        with open(final, "rb") as src:
            atomic_write(self.model, lambda fh: shutil.copyfileobj(src, fh), binary=True)
        evaluate([self.model], self.eval_dir, episodes, os.path.join(self.dir, "eval.log"))


def evaluate(agents: list[str], out: str, episodes: int, log: str) -> None:
    """The protocol for ``agents`` into ``out``, unless a finished run of it is there."""
    if os.path.isfile(os.path.join(out, "summary.json")):
        return
    run_logged([sys.executable, "-m", "sb3_pointcloud", "evaluate", "--agents", *agents, "--env", ENV_ID,
                "--episodes", str(episodes), "--steps", str(EVAL_STEPS), "--out", out, "--overwrite",
                "--no-progress"], log)


def _check_job(out: str, steps: int, episodes: int, preset: str | None = None) -> None:
    """A folder keeps one job's settings: refuse to mix runs of other steps, episodes or presets into it."""
    path = os.path.join(out, "job.json")
    want = {"steps": steps, "episodes": episodes, **({"preset": preset} if preset else {})}
    if os.path.isfile(path):
        with open(path) as fh:
            have = json.load(fh)
        if have != want:
            raise ValueError(f"--out {out!r} holds a main job with {have}, not {want}: give another --out "
                             "or remove that folder")
        return
    atomic_write(path, lambda fh: json.dump(want, fh))


def main_job(seeds: list[int], steps: int | None = None, out: str = "runs/main", episodes: int = 100,
             jobs: int | None = None, progress: bool = True, preset: str | None = None) -> str:
    """Train, evaluate and report; return the report's markdown (see the module's docstring).
    ``steps`` None: the section's ``n_timesteps`` (the shipped default's 50,000)."""
    from tqdm.auto import tqdm

    from .evaluation import agent_label
    from .report import report

    if not seeds or len(set(seeds)) != len(seeds) or any(s < 0 for s in seeds):
        raise ValueError(f"seeds must be distinct whole numbers >= 0, got {seeds}")
    if steps is None:
        steps = config_steps(preset)  # an unknown preset fails here, naming the presets there are
    if steps < 1 or episodes < 1:
        raise ValueError(f"steps and episodes must be >= 1, got steps={steps}, episodes={episodes}")
    jobs = jobs or cores()
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    _check_job(out, steps, episodes, preset)
    runs = [Seed(out, s, steps, preset) for s in seeds]
    what = f"the {preset!r} preset" if preset else "the shipped default"
    print(f"main job: {what}, {len(seeds)} seed(s) x {steps} steps, {jobs} at a time, one torch thread each, into {out}/ "
          f"(a 50k-step seed of the default takes 25-29 CPU-minutes on a 2-core EPYC)", flush=True)
    greedy_dir = os.path.join(out, "eval", "greedy")
    errors: list[BaseException] = []

    def seed_task(run: Seed) -> None:
        run.train()
        run.evaluate(episodes)

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(seed_task, r) for r in runs]
        futures.append(pool.submit(evaluate, ["greedy"], greedy_dir, episodes, os.path.join(out, "greedy.log")))
        tty = sys.stderr.isatty()
        bars = [tqdm(total=steps, desc=f"seed {r.seed}", unit="step", position=i + 1, disable=not progress,
                     mininterval=1 if tty else 60, leave=True) for i, r in enumerate(runs)]
        overall = tqdm(total=steps * len(runs), desc="all seeds", unit="step", position=0, disable=not progress,
                       mininterval=1 if tty else 60)
        while not all(f.done() for f in futures):
            done = [r.steps_done() for r in runs]
            for bar, n in zip(bars, done):
                bar.update(n - bar.n)
            overall.update(sum(done) - overall.n)
            time.sleep(2)
        for bar, r in zip(bars, runs):
            bar.update(r.steps_done() - bar.n)
            bar.close()
        overall.update(sum(r.steps_done() for r in runs) - overall.n)
        overall.close()
        for f in futures:
            if f.exception() is not None:
                errors.append(f.exception())
    if errors:
        raise RuntimeError("\n".join(str(e) for e in errors))
    extra = {}
    for r in runs:
        cpu = r.cpu()
        if cpu:
            extra[agent_label(r.model)] = {"CPU-min": f"{(cpu['user_s'] + cpu['sys_s']) / 60:.1f}"}
    text = report([greedy_dir, *(r.eval_dir for r in runs)], os.path.join(out, "report"), "greedy",
                  tuple(agent_label(r.model) for r in runs), extra=extra)
    print(text + f"\nwrote {os.path.join(out, 'report')}/report.md, report.json, curves.png", flush=True)
    return text


def add_parser(sub) -> None:
    m = sub.add_parser("main-job", help="train the shipped default over seeds, play the protocol against greedy")
    m.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    m.add_argument("--steps", type=int, default=None,
                   help="env steps a seed (default: the section's n_timesteps, the shipped default's 50000)")
    m.add_argument("--preset", default=None,
                   help="train the YAML's <preset>-SearchCoverage-v0 section (an ablation) instead of the default")
    m.add_argument("--episodes", type=int, default=100, help="protocol layouts (reset(seed=0..))")
    m.add_argument("--out", default="runs/main", help="the job's folder (runs/ is ignored by git)")
    m.add_argument("--jobs", type=int, default=None, help="seeds at a time (default: one per core)")
    m.add_argument("--no-progress", action="store_true")
    m.set_defaults(func=lambda a: main_job(a.seeds, a.steps, a.out, a.episodes, a.jobs, not a.no_progress,
                                                 a.preset) and 0)
