"""benchmarks/before_after.py runs each checkout's own code: its sb3_pointcloud and its envs/."""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

PROBE = '''
import argparse, json
import search_coverage_envs, sb3_pointcloud
p = argparse.ArgumentParser(); p.add_argument("--json"); a = p.parse_args()
json.dump({"envs": search_coverage_envs.MARK, "agent": sb3_pointcloud.MARK}, open(a.json, "w"))
'''


def _checkout(root, mark: float) -> str:
    for pkg in ("envs", "sb3_pointcloud"):
        os.makedirs(root / pkg)
        (root / pkg / "__init__.py").write_text(f"MARK = {mark}\n")
    os.makedirs(root / "benchmarks")
    (root / "benchmarks" / "probe.py").write_text(PROBE)
    return str(root)


def test_each_checkout_imports_its_own_packages(tmp_path):
    old, new = _checkout(tmp_path / "old", 1.0), _checkout(tmp_path / "new", 2.0)
    out = tmp_path / "medians.json"
    subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "before_after.py"), "--old", old, "--new", new,
                    "--rounds", "1", "--json", str(out), "probe.py"], check=True, capture_output=True, text=True)
    medians = json.loads(out.read_text())["figures"]
    assert medians["envs"]["old"] == 1.0 and medians["envs"]["new"] == 2.0, medians
    assert medians["agent"]["old"] == 1.0 and medians["agent"]["new"] == 2.0, medians
