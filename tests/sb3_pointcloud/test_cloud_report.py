"""scripts/cloud_report.py's curve arithmetic (the CPU minutes to greedy's area, the mean over seeds of the
old-beside-new figure) and scripts/area_curve.py's snapshot names, on hand-computed examples."""

import importlib.util
import os

import numpy as np
import pytest

SCRIPTS = os.path.join(os.path.dirname(__file__), "..", "..", "scripts")


@pytest.fixture
def script(monkeypatch):
    monkeypatch.syspath_prepend(SCRIPTS)  # cloud_report imports its neighbour main_report

    def load(name):
        spec = importlib.util.spec_from_file_location(name, os.path.join(SCRIPTS, f"{name}.py"))
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return load


def _row(steps, cpu_s, area):
    return {"timesteps": steps, "cpu_seconds": cpu_s, "area": area}


def test_cpu_to_area_reads_the_first_snapshot_at_the_level(script):
    report = script("cloud_report")
    curve = [_row(5000, 300, 250.0), _row(10000, 600, 298.1), _row(15000, 900, 310.0)]
    assert report.cpu_to_area(curve, 298.1) == pytest.approx(10.0)  # 600 s, the first row at the level
    assert report.cpu_to_area(curve, 400.0) == "never"
    assert report.cpu_to_area([], 298.1) is None  # no snapshots played
    assert report.cpu_to_area([_row(5000, None, 299.0)], 298.1) == "?"  # no CPU time at that step


def test_seed_band_averages_the_steps_every_seed_has(script):
    report = script("cloud_report")
    a = [_row(5000, 60, 200.0), _row(10000, 120, 260.0), _row(15000, 180, 280.0)]
    b = [_row(5000, 120, 220.0), _row(10000, 240, 300.0)]  # no 15k row: that step is left out
    c = [_row(5000, None, 999.0)]  # no CPU time anywhere: this seed is left out
    band = report.seed_band([a, b, c, []], "area")
    np.testing.assert_array_equal(band["steps"], [5000, 10000])
    np.testing.assert_allclose(band["cpu_minutes"], [1.5, 3.0])  # (1 + 2) / 2, (2 + 4) / 2
    np.testing.assert_allclose(band["mean"], [210.0, 280.0])
    np.testing.assert_allclose(band["low"], [200.0, 260.0])
    np.testing.assert_allclose(band["high"], [220.0, 300.0])
    assert len(report.seed_band([[], c], "area")["steps"]) == 0


def test_old_new_figure_is_written(script, tmp_path):
    report = script("cloud_report")

    def run(shift):
        curve = [{"timesteps": n, "cpu_seconds": n / 50, "mean_reward": 250 + shift + n / 500} for n in (5000, 10000)]
        return {"curve": curve, "area_curve": [_row(n, n / 50, 240 + shift + n / 1000) for n in (5000, 10000)]}
    average = {"cpu_s": 600.0, "auc": np.array([300.0, 302.0])}  # the shipped average: a point at the end
    runs = {"base": {0: run(0), 1: run(5)}, report.SHIPPED: {0: run(30), 1: {"curve": [], "area_curve": []}},
            report.DEFAULT: {0: average, 1: average}}
    path = tmp_path / "old_new.png"
    report.plot_old_new(runs, 327.9, 298.1, str(path))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_snapshot_names(script):
    area = script("area_curve")
    assert area.snapshot_steps("logs/x/rl_model_15000_steps.zip") == 15000  # the zoo's --save-freq
    assert area.snapshot_steps("logs/x/snapshots/model_20000.zip") == 20000
    assert area.snapshot_steps("logs/x/model_20000.zip") is None  # model_<N> only inside snapshots/
    assert area.snapshot_steps("logs/x/best_model.zip") is None


def _play(final, auc):
    return {"final": np.array(final, float), "auc": np.array(auc, float)}


def test_average_table_pairs_each_average_with_its_own_run(script):
    report = script("cloud_report")
    runs = {"v": {0: {**_play([340, 350], [290, 300]), "averages": {"0.999": _play([346, 354], [296, 302])}},
                  1: {**_play([330, 330], [280, 280]), "averages": {"0.999": _play([326, 330], [276, 276]),
                                                                    "0.9995": _play([340, 340], [290, 290])}},
                  2: {**_play([300, 300], [250, 250]), "averages": {}}}}  # no averages: not a row
    table = report.average_table(runs)
    assert "| v seed 0 | 345.0 / 295.0 | 350.0 / 299.0 |  |" in table
    assert "| v seed 2 |" not in table
    # decay 0.999: (+5, +4) and (-2, -4) -> (+1.5, +0.0) over 2; decay 0.9995: (+10, +10) over 1
    assert table.splitlines()[-1] == ("| mean difference (average - final) | | +1.5 / +0.0 over 2 | "
                                      "+10.0 / +10.0 over 1 |")
    assert report.average_table({"v": {0: {**_play([1], [1]), "averages": {}}}}) == ""


def test_step_table_reads_the_mean_curve_against_greedy(script):
    report = script("cloud_report")
    t = np.arange(101, dtype=float)
    greedy = {"points": np.stack([2 * t, 2 * t])}  # 2 points a step
    la2 = {"points": np.stack([3 * t])}
    runs = {"v": {0: {"points": np.stack([t, t])}, 1: {"points": np.stack([3 * t, 3 * t])}}}  # mean: 2 t
    table = report.step_table(runs, greedy, la2)
    row = next(line for line in table.splitlines() if line.startswith("| v |"))
    assert "| 2.0 (+0.0) | 4.0 (+0.0) |" in row and row.endswith("200.0 (+0.0) |")
    assert next(line for line in table.splitlines() if line.startswith("| lookahead-2 |")).endswith("| 300.0 |")
