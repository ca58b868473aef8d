"""What gets installed: the wheel's top-level names are ours alone (no `envs`, a PyPI package)."""

import os
import subprocess
import sys
import zipfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.timeout(300)
def test_wheel_installs_only_names_of_its_own(tmp_path):
    pytest.importorskip("setuptools")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp_path),
                    ROOT], check=True, capture_output=True, text=True)
    (wheel,) = [f for f in os.listdir(tmp_path) if f.endswith(".whl")]
    names = zipfile.ZipFile(tmp_path / wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"sb3_pointcloud", "search_coverage_envs"}
    assert "envs" not in top
    # the env package comes from the envs/ source folder, whole; the zoo configs ship inside
    assert {os.path.basename(f) for f in os.listdir(os.path.join(ROOT, "envs")) if f.endswith(".py")} <= \
        {os.path.basename(n) for n in names if n.startswith("search_coverage_envs/")}
    assert {"rainbow.yml", "masked_dqn.yml", "masked_qrdqn.yml"} <= \
        {os.path.basename(n) for n in names if n.startswith("sb3_pointcloud/zoo_configs/")}
