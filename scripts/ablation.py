"""The issue-11 ablation on the tiny configuration: each variant over seeds, resumable.

    python scripts/ablation.py --seeds 0 1 2 3 --out results/ablation/tiny.csv
    python scripts/ablation.py --report results/ablation/tiny.csv     # rliable IQM per variant

Each (variant, seed) is one ``scripts/tiny_learning.py`` run (Rainbow, ``--v-max 300
--egocentric``, 3,000 steps, masked deterministic evaluation on layouts 1000-1009, not the
protocol's 0-99). Rows are appended to the CSV as they finish, so a killed run resumes where it
stopped.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tiny_learning import run  # noqa: E402

BASE = {"algo": "rainbow", "steps": 3000, "lr": 1e-3, "v_max": 300.0, "no_per": False, "plain": False,
        "no_side": False, "side_fraction": None, "egocentric": True}
VARIANTS = {
    "rainbow (before)": {"no_masked_targets": True},
    "rainbow + masked targets": {},
    "rainbow + trail": {"no_masked_targets": True, "trail": True},
    "rainbow + time feature": {"no_masked_targets": True, "time_feature": True},
    "rainbow + all three": {"trail": True, "time_feature": True},
    "qrdqn (before)": {"algo": "masked_qrdqn", "no_masked_targets": True},
    "qrdqn + masked targets": {"algo": "masked_qrdqn"},
}
FIELDS = ["variant", "seed", "return", "random_legal", "rotations", "seconds"]


def _done(path: str) -> set[tuple[str, int]]:
    if not os.path.exists(path):
        return set()
    with open(path) as f:
        return {(r["variant"], int(r["seed"])) for r in csv.DictReader(f)}


def report(path: str) -> None:
    from sb3_pointcloud import stats

    rows = list(csv.DictReader(open(path)))
    print(f"{'variant':28s} {'n':>2s} {'mean':>7s} {'IQM':>7s} {'95% CI':>16s}  per seed")
    for name in VARIANTS:
        rs = sorted((int(r["seed"]), float(r["return"])) for r in rows if r["variant"] == name)
        if not rs:
            continue
        x = np.array([v for _, v in rs])
        point, lo, hi = stats.iqm(x)
        seeds = ", ".join(f"{s}: {v:.1f}" for s, v in rs)
        print(f"{name:28s} {len(rs):2d} {x.mean():7.1f} {point:7.1f} [{lo:6.1f}, {hi:6.1f}]  {seeds}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--out", default="results/ablation/tiny.csv")
    p.add_argument("--report", default=None, help="print the aggregate of a CSV and exit")
    a = p.parse_args()
    if a.report:
        report(a.report)
        return 0
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    done = _done(a.out)
    for seed in a.seeds:  # seeds outermost: a partial run still covers every variant
        for name in a.variants:
            if (name, seed) in done:
                continue
            args = SimpleNamespace(**{**BASE, "no_masked_targets": False, "trail": False, "time_feature": False,
                                      "seed": seed, **VARIANTS[name]})
            res = run(args)
            new = not os.path.exists(a.out)
            with open(a.out, "a", newline="") as f:
                w = csv.DictWriter(f, FIELDS)
                if new:
                    w.writeheader()
                w.writerow({"variant": name, "seed": seed, **{k: res[k] for k in FIELDS[2:]}})
                f.flush()
                os.fsync(f.fileno())
            print(f"{name} seed {seed}: {res['return']:.1f} (random {res['random_legal']:.1f}, {res['seconds']:.0f} s)",
                  flush=True)
    report(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
