"""The default pipeline computes what it computed before.

``data/golden_plain_td.json`` was recorded by ``golden_run.py`` at commit aefe908, the last
commit before the fused embedding block and the one-forward acting step (issue 12), when the
default was plain TD: with the two switches of issue 23 off (``plain_td=True``), the code must
still reproduce it. ``data/golden_default.json`` was recorded at commit 5b8fa7e, when the
default became the gain head with peek labels and time-limit terminals (issue 23), so that a
later change that claims to change nothing is checked against the new default too. Same seed,
one thread: the same actions, and the same loss at every update within float tolerance (the
fused block adds the bias after the max, which rounds differently in the last bit).
"""

import json
import pathlib

import numpy as np
import pytest
from golden_run import record

DATA = pathlib.Path(__file__).parent / "data"


@pytest.mark.parametrize("name, plain_td", [("golden_plain_td.json", True), ("golden_default.json", False)])
def test_default_pipeline_matches_the_recorded_run(name, plain_td):
    want = json.loads((DATA / name).read_text())
    got = record(want["steps"], plain_td=plain_td)
    assert len(got["losses"]) == len(want["losses"]) > 30
    assert got["actions"] == want["actions"]
    np.testing.assert_allclose(got["losses"], want["losses"], rtol=1e-4)


def test_the_two_records_differ():
    """The gain head and terminal time limits change the losses (the switches are live)."""
    plain = json.loads((DATA / "golden_plain_td.json").read_text())["losses"]
    default = json.loads((DATA / "golden_default.json").read_text())["losses"]
    assert not np.allclose(plain, default, rtol=1e-3)
