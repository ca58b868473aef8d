"""The default pipeline computes what it computed before the throughput work (issue 12).

``data/golden_default.json`` was recorded by ``golden_run.py`` at commit aefe908, the last
commit before the fused embedding block and the one-forward acting step. Same seed, one
thread: the same actions, and the same loss at every update within float tolerance (the fused
block adds the bias after the max, which rounds differently in the last bit).
"""

import json
import pathlib

import numpy as np
from golden_run import record

GOLDEN = pathlib.Path(__file__).parent / "data" / "golden_default.json"


def test_default_pipeline_matches_the_recorded_run():
    want = json.loads(GOLDEN.read_text())
    got = record(want["steps"])
    assert len(got["losses"]) == len(want["losses"]) > 30
    assert got["actions"] == want["actions"]
    np.testing.assert_allclose(got["losses"], want["losses"], rtol=1e-4)
