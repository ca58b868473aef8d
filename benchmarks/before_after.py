"""Run a benchmark script on two checkouts, alternating, and report the medians and ratios.

Speed claims on a noisy machine need the reference in the same run. This runs
``<checkout>/benchmarks/<script>`` with the checkout first on ``PYTHONPATH`` (its
``sb3_pointcloud``, and its ``envs/`` as ``search_coverage_envs``) for the old and the new
checkout in turn, ``--rounds`` times, reads each run's ``--json`` output and prints, for every
numeric figure, the median old, the median new and new / old.

    git worktree add /tmp/old <old commit>
    python benchmarks/before_after.py --old /tmp/old --rounds 3 env_step.py --steps 200 --repeats 1
    python benchmarks/before_after.py --old /tmp/old learner_update.py --skip-naive --updates 4
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _flatten(d: dict, prefix: str = "") -> dict[str, float]:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "/"))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[key] = float(v)
    return out


def run_once(checkout: str, script: str, args: list[str]) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "res.json")
        # The env package is the checkout's envs/ folder, installed under another name
        # (pyproject's package-dir): without this link the installed copy would be imported for
        # both checkouts, and an env change would compare with itself.
        os.symlink(os.path.join(os.path.abspath(checkout), "envs"), os.path.join(tmp, "search_coverage_envs"))
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([tmp, checkout])}
        subprocess.run([sys.executable, os.path.join(checkout, "benchmarks", script), *args, "--json", out],
                       check=True, env=env, cwd=checkout, stdout=subprocess.DEVNULL)
        with open(out) as f:
            return _flatten(json.load(f))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--old", required=True, help="the old checkout (e.g. a git worktree)")
    p.add_argument("--new", default=HERE, help="the new checkout (default: this one)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--json", default=None, help="also write the medians here")
    p.add_argument("script", help="a script in benchmarks/ that takes --json")
    p.add_argument("args", nargs=argparse.REMAINDER)
    a = p.parse_args()
    if a.rounds < 1:
        raise SystemExit(f"--rounds must be >= 1, got {a.rounds}")
    for name, path in (("--old", a.old), ("--new", a.new)):
        if not os.path.isfile(os.path.join(path, "benchmarks", a.script)):
            raise SystemExit(f"{name} {path!r} has no benchmarks/{a.script}")
    runs: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
    for r in range(a.rounds):
        for side, path in (("old", a.old), ("new", a.new)) if r % 2 == 0 else (("new", a.new), ("old", a.old)):
            runs[side].append(run_once(path, a.script, a.args))
            print(f"round {r + 1}/{a.rounds}: {side} done", file=sys.stderr)
    keys = [k for k in runs["new"][0] if all(k in res for side in runs.values() for res in side)]
    table = {}
    print(f"{'figure':60s} {'old':>10s} {'new':>10s} {'new/old':>8s}")
    for k in keys:
        old = statistics.median(res[k] for res in runs["old"])
        new = statistics.median(res[k] for res in runs["new"])
        ratio = new / old if old else float("nan")
        table[k] = {"old": old, "new": new, "ratio": round(ratio, 3)}
        print(f"{k:60s} {old:10.3f} {new:10.3f} {ratio:8.3f}")
    if a.json:
        with open(a.json + ".tmp", "w") as f:
            json.dump({"script": a.script, "args": a.args, "rounds": a.rounds, "figures": table}, f, indent=1)
        os.replace(a.json + ".tmp", a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
