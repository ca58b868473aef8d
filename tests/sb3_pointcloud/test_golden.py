"""The default pipeline computes what it computed before.

``data/golden_plain_td.json`` was recorded by ``golden_run.py`` at commit aefe908, the last
commit before the fused embedding block and the one-forward acting step (issue 12), when the
default was plain TD: with the two switches of issue 23 off (``plain_td=True``), the code must
still reproduce it. ``data/golden_peek_term.json`` was recorded at commit 5b8fa7e, when the
default became the gain head with peek labels and time-limit terminals (issue 23): with the
raster branch off (``raster=False``) the code must still reproduce it. ``data/golden_default.json``
was recorded when the default added the raster branch (``raster_size=27``, issue 23: better on
layouts 1000-1029 over 5 seeds, docs/results.md), so that a later change that claims to change
nothing is checked against today's default too. All three were re-recorded at the commit of
issue 46 that gave kNN ties to the lower row (before, the rounding of ``cdist``, which depends
on the batch's shape, and ``topk``'s order decided them: on the sensor's symmetric rays equal
distances are common), so that a replay buffer can keep each observation's neighbours. Same seed,
one thread: the same actions, and the same loss at every update within float tolerance (the
fused block adds the bias after the max, which rounds differently in the last bit).
"""

import json
import pathlib

import numpy as np
import pytest
from golden_run import record

DATA = pathlib.Path(__file__).parent / "data"


@pytest.mark.parametrize("name, plain_td, raster", [("golden_plain_td.json", True, False),
                                                    ("golden_peek_term.json", False, False),
                                                    ("golden_default.json", False, True)])
def test_default_pipeline_matches_the_recorded_run(name, plain_td, raster):
    want = json.loads((DATA / name).read_text())
    got = record(want["steps"], plain_td=plain_td, raster=raster)
    assert len(got["losses"]) == len(want["losses"]) > 30
    assert got["actions"] == want["actions"]
    np.testing.assert_allclose(got["losses"], want["losses"], rtol=1e-4)


def test_the_records_differ():
    """The gain head with terminal time limits, and the raster, change the losses (the switches
    are live)."""
    plain, peek_term, default = (json.loads((DATA / f"golden_{n}.json").read_text())["losses"]
                                 for n in ("plain_td", "peek_term", "default"))
    assert not np.allclose(plain, peek_term, rtol=1e-3)
    assert not np.allclose(peek_term, default, rtol=1e-3)


def test_kept_neighbours_change_nothing():
    """Updates that read the neighbours the replay buffer kept when it stored each observation
    compute what updates that find them anew compute: the same actions and losses, bit for bit."""
    kept, found = record(120), record(120, kept_neighbours=False)
    assert kept["actions"] == found["actions"]
    assert kept["losses"] == found["losses"]
