"""The one copy of the reports' statistics and of the atomic write, against hand-computed values."""

import os

import numpy as np
import pytest
from scipy.stats import trim_mean

from sb3_pointcloud import stats
from sb3_pointcloud.io import atomic_write


def test_t_interval_matches_the_hand_computed_interval():
    mean, half = stats.t_interval([1.0, 2.0, 3.0])
    assert mean == 2.0 and half == pytest.approx(4.302653 / np.sqrt(3), rel=1e-6)  # t(0.975, 2) * sd / sqrt(n)
    mean, half = stats.t_interval(np.array([[1.0, 5.0], [3.0, 5.0]]))
    assert mean.tolist() == [2.0, 5.0] and half[1] == 0.0
    assert stats.t_interval([7.0])[1] == 0.0  # one sample: no width


def test_iqm_is_the_25_percent_trimmed_mean_and_its_ci_holds_it():
    x = np.random.default_rng(0).normal(size=40)
    point, lo, hi = stats.iqm(x, reps=200)
    assert point == pytest.approx(trim_mean(x, 0.25))
    assert lo <= point <= hi


def test_statistics_are_seeded_locally():
    np.random.seed(123)
    expected = np.random.random()
    np.random.seed(123)
    first = stats.iqm(np.arange(20.0), reps=50)
    assert np.random.random() == expected  # the caller's generator is untouched
    assert stats.iqm(np.arange(20.0), reps=50) == first


def test_probability_of_improvement_of_dominating_and_equal_runs():
    y = np.arange(10.0)[None]
    assert stats.probability_of_improvement(y + 100, y, reps=50)[0] == 1.0
    assert stats.probability_of_improvement(y, y, reps=50)[0] == 0.5


def test_the_vectorised_improvement_probability_is_rliables():
    from rliable import library as rly
    from rliable import metrics

    gen = np.random.default_rng(0)
    for runs_x, runs_y in [(3, 5), (1, 1), (5, 1)]:
        x = gen.integers(0, 6, (runs_x, 30)).astype(float)  # small integers: many ties
        y = gen.integers(0, 6, (runs_y, 30)).astype(float)
        y[:, 0] = x[0, 0] if runs_x == runs_y == 1 else y[:, 0]  # an equal task
        assert stats.improvement_probability(x, y) == pytest.approx(metrics.probability_of_improvement(x, y), abs=1e-12)
        ours = stats.probability_of_improvement(x, y, reps=40, seed=3)
        point, ci = stats.seeded(lambda x=x, y=y: rly.get_interval_estimates(  # rliable's metric, same draws
            {"k": (x, y)}, metrics.probability_of_improvement, reps=40), 3)
        np.testing.assert_allclose(ours, [point["k"], *np.ravel(ci["k"])], atol=1e-12)
    with pytest.raises(ValueError, match=r"same tasks, got \(2, 3\) and \(2, 4\)"):
        stats.probability_of_improvement(np.ones((2, 3)), np.ones((2, 4)))


def test_atomic_write_keeps_the_old_file_when_the_writer_fails(tmp_path):
    path = tmp_path / "out" / "r.json"
    atomic_write(str(path), lambda f: f.write("old"))

    def fail(f):
        f.write("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(str(path), fail)
    assert path.read_text() == "old" and os.listdir(path.parent) == ["r.json"]


def test_storage_passwords_are_redacted_and_moved_to_pgpassword(monkeypatch):
    import sys

    from sb3_pointcloud.credentials import hide_storage_passwords, redact

    assert redact("a postgresql://u:p:w@h/db b mysql+pymysql://x:y@z/d") == "a postgresql://u:***@h/db b mysql+pymysql://x:***@z/d"
    assert redact("sqlite:///local.db journal.log") == "sqlite:///local.db journal.log"
    monkeypatch.delenv("PGPASSWORD", raising=False)
    monkeypatch.setattr(sys, "argv", ["sb3-pointcloud", "--storage", "postgresql://u:pw1@h/db"])
    monkeypatch.setattr(sys, "orig_argv", ["python", "-m", "sb3_pointcloud", "--storage", "postgresql://u:pw1@h/db"])
    out = hide_storage_passwords(["study", "--storage", "postgresql://u:pw1@h/db"])
    assert out == ["study", "--storage", "postgresql://u@h/db"]
    assert os.environ["PGPASSWORD"] == "pw1" and "pw1" not in " ".join(sys.argv + sys.orig_argv)
    with pytest.raises(SystemExit, match="differs from PGPASSWORD"):
        hide_storage_passwords(["--storage", "postgresql://u:other@h/db"])
