"""Two `evaluate` runs of the same layouts, compared layout by layout: the mean difference (A - B)
at the last step and in area (mean points over steps 1..T), with a bootstrap 95 % interval over
layouts. `python scripts/paired_diff.py A_DIR B_DIR` (each folder's episodes.csv, one agent each)."""

import argparse

import numpy as np

from sb3_pointcloud.report import load_episodes


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("a")
    p.add_argument("b")
    p.add_argument("--reps", type=int, default=5000)
    args = p.parse_args()
    (a,), (b,) = load_episodes(args.a).values(), load_episodes(args.b).values()
    if a.shape != b.shape:
        raise SystemExit(f"the runs differ in shape ({a.shape} against {b.shape}): give runs of the same layouts")
    rng = np.random.default_rng(0)
    for name, x, y in (("last step", a[:, -1], b[:, -1]), ("area", a[:, 1:].mean(1), b[:, 1:].mean(1))):
        d = x - y
        boot = d[rng.integers(0, len(d), size=(args.reps, len(d)))].mean(1)
        lo, hi = np.percentile(boot, [2.5, 97.5])
        print(f"{name}: {d.mean():+.2f} [{lo:+.2f}, {hi:+.2f}] over {len(d)} layouts")


if __name__ == "__main__":
    main()
