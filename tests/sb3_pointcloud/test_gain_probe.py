"""scripts/gain_probe.py's reading figures on a hand-computed example (its pose transform is the
library's, tested against the simulator in test_pose_gain.py)."""

import importlib.util
import os

import numpy as np
import pytest

SCRIPT = os.path.join(os.path.dirname(__file__), "..", "..", "scripts", "gain_probe.py")


@pytest.fixture(scope="module")
def probe():
    spec = importlib.util.spec_from_file_location("gain_probe", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_reading_on_a_hand_computed_example(probe):
    masks = np.array([[True, True, False], [True, True, True], [True, False, True]])
    gains = np.array([[5.0, 1.0, 0.0], [0.0, 0.0, 0.0], [2.0, 0.0, 4.0]])
    pred = np.array([[0.1, 0.9, 9.0], [1.0, 0.0, 0.0], [0.2, 9.0, 0.8]])
    r = probe.reading(pred, masks, gains)
    # state 0: the legal argmax is action 1 (action 2 is illegal): gains 1 of 5, loses 4;
    # state 1 offers nothing and is left out; state 2: argmax over {0, 2} is action 2, the best.
    assert r["states"] == 2
    assert r["best_share"] == pytest.approx(0.5)
    assert r["lost_per_step"] == pytest.approx(2.0)
    assert r["offered_per_step"] == pytest.approx(4.5)
    # correlations over legal actions: state 0 ([0.1, 0.9] vs [5, 1]) -1, state 2 ([0.2, 0.8] vs [2, 4]) +1
    assert r["corr"] == pytest.approx(0.0)
