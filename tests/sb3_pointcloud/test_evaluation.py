"""The evaluation protocol: determinism, file schemas, pictures."""

import csv
import json
import os

import numpy as np
import pytest
from conftest import import_open3d
from PIL import Image

from sb3_pointcloud.cli import main

ENV_KW = ["sensor_resolution:(80,48)"]


def _run(tmp_path, name, agents=("greedy", "random")):
    out = tmp_path / name
    main(["evaluate", "--agents", *agents, "--episodes", "3", "--steps", "12", "--out", str(out), "--no-progress",
          "--env-kwargs", *ENV_KW])
    return out


def test_same_seeds_give_the_same_evaluation(tmp_path):
    a, b = _run(tmp_path, "a"), _run(tmp_path, "b")
    assert (a / "episodes.csv").read_text() == (b / "episodes.csv").read_text()
    assert json.loads((a / "summary.json").read_text()) == json.loads((b / "summary.json").read_text())


def test_csv_and_json_schema(tmp_path):
    out = _run(tmp_path, "s")
    with open(out / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["agent", "episode", "seed", "step", "points", "targets", "floor"]
    assert len(rows) == 2 * 3 * 13
    for r in rows:
        assert int(r["points"]) == int(r["targets"]) + int(r["floor"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["episodes"] == 3 and summary["meta"]["steps"] == 12
    for name in ("greedy", "random"):
        s = summary["agents"][name]
        assert set(s) >= {"mean", "ci95_low", "ci95_high", "best", "worst", "final_points", "auc",
                          "time_to_first_target", "collisions"}
        assert len(s["mean"]) == 13 and len(s["best"]["points"]) == 13
        assert all(lo <= m <= hi for lo, m, hi in zip(s["ci95_low"], s["mean"], s["ci95_high"]))
        assert s["final_points"]["iqm_ci95"][0] <= s["final_points"]["iqm"] <= s["final_points"]["iqm_ci95"][1]
        np.testing.assert_allclose(s["mean"][-1], s["final_points"]["mean"], atol=0.01)
        assert s["worst"]["points"][-1] <= s["final_points"]["mean"] <= s["best"]["points"][-1]


def test_comparison_plot_is_a_real_png(tmp_path):
    out = _run(tmp_path, "p", agents=("greedy",))
    img = Image.open(out / "comparison.png")
    assert img.size == (770, 495)
    assert len(np.unique(np.asarray(img.convert("RGB")).reshape(-1, 3), axis=0)) > 20


def test_record_episode_writes_picture_gif_and_ply(tmp_path):
    out = tmp_path / "ep"
    main(["record-episode", "--agent", "greedy", "--steps", "8", "--out", str(out), "--env-kwargs", *ENV_KW])
    img = Image.open(out / "trajectory.png")
    assert img.size[0] > 600 and img.size[1] > 300
    gif = Image.open(out / "episode.gif")
    assert gif.n_frames == 9
    o3d = import_open3d()
    cloud = o3d.io.read_point_cloud(str(out / "cloud.ply"))
    assert len(cloud.points) > 10 and cloud.has_colors()


def test_plot_training_reads_monitor_logs(tmp_path):
    from stable_baselines3.common.monitor import Monitor

    from search_coverage_envs.search_coverage import SearchCoverageEnv

    for run in ("a", "b"):
        env = Monitor(SearchCoverageEnv(sensor_resolution=(40, 24), max_episode_steps=5), str(tmp_path / run / "0"))
        for ep in range(4):
            env.reset(seed=ep)
            done = False
            while not done:
                _, _, te, tr, _ = env.step(4)
                done = te or tr
        env.close()
    main(["plot-training", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "t.png")])
    assert Image.open(tmp_path / "t.png").size == (770, 495)
    with pytest.raises(SystemExit, match="no \\*monitor.csv"):
        main(["plot-training", str(tmp_path / "nothing")])


def test_ema_matches_the_paper_formula():
    from sb3_pointcloud.plots import ema

    r = np.array([10.0, 0.0, 20.0])
    x0 = 10.0
    x1 = 0.99 * x0 + 0.01 * 10.0
    x2 = 0.99 * x1 + 0.01 * 0.0
    x3 = 0.99 * x2 + 0.01 * 20.0
    np.testing.assert_allclose(ema(r, 0.99), [x1, x2, x3])


def test_bad_cli_arguments():
    with pytest.raises(SystemExit, match="episodes"):
        main(["evaluate", "--agents", "greedy", "--episodes", "0"])
    with pytest.raises(SystemExit, match="gredy"):
        main(["evaluate", "--agents", "gredy", "--episodes", "1", "--steps", "2", "--env-kwargs", *ENV_KW])


class _Always:
    """A stand-in agent that always proposes the same action and records the masks it got."""

    def __init__(self, action):
        self.action, self.masks = action, []

    def predict(self, obs, state=None, episode_start=None, deterministic=True, action_masks=None):
        self.masks.append(action_masks)
        return np.int64(self.action), state


def test_epsilon_greedy_draws_uniformly_among_legal_actions():
    from sb3_pointcloud.evaluation import EpsilonGreedy

    mask = np.array([False, True, True, False, True, False])
    inner = _Always(0)
    agent = EpsilonGreedy(inner, 1.0, 6, seed=3)
    acts = np.array([int(agent.predict(None, action_masks=mask)[0]) for _ in range(3000)])
    assert set(np.unique(acts)) == {1, 2, 4}
    counts = np.bincount(acts, minlength=6)[[1, 2, 4]]
    assert np.all(np.abs(counts / 3000 - 1 / 3) < 0.04), counts
    assert inner.masks == []  # epsilon = 1 never asks the agent


def test_epsilon_greedy_mixes_at_the_given_rate_and_passes_masks():
    from sb3_pointcloud.evaluation import EpsilonGreedy

    mask = np.array([True, False, True, True, True, True])
    inner = _Always(5)
    agent = EpsilonGreedy(inner, 0.2, 6, seed=0)
    acts = np.array([int(agent.predict(None, action_masks=mask)[0]) for _ in range(4000)])
    # the agent's action 5 comes from the agent (0.8) or from the random draw (0.2 / 5)
    assert abs(np.mean(acts == 5) - (0.8 + 0.2 / 5)) < 0.03
    assert 1 not in acts
    assert all(m is mask for m in inner.masks) and abs(len(inner.masks) / 4000 - 0.8) < 0.03
    zero = EpsilonGreedy(_Always(2), 0.0, 6, seed=0)
    assert all(int(zero.predict(None, action_masks=mask)[0]) == 2 for _ in range(200))
    with pytest.raises(ValueError, match="epsilon"):
        EpsilonGreedy(inner, 1.5, 6)


def test_cli_epsilon_is_checked_and_recorded(tmp_path):
    with pytest.raises(SystemExit, match="--epsilon"):
        main(["evaluate", "--agents", "greedy", "--epsilon", "-0.1", "--episodes", "1", "--steps", "2"])
    out = tmp_path / "e"
    main(["evaluate", "--agents", "greedy", "--epsilon", "0.05", "--episodes", "1", "--steps", "3",
          "--out", str(out), "--no-progress", "--env-kwargs", *ENV_KW])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["epsilon"] == 0.05
    assert list(summary["agents"]) == ["greedy"]  # baselines keep their own policy and name


def test_agent_labels_tell_same_named_runs_apart():
    from sb3_pointcloud.evaluation import agent_labels

    specs = ["greedy", "a/rainbow/SearchCoverage-v0_1/best_model.zip", "b/rainbow/SearchCoverage-v0_1/best_model.zip",
             "b/rainbow/SearchCoverage-v0_1/SearchCoverage-v0.zip"]
    assert agent_labels(specs) == ["greedy", "a/rainbow/SearchCoverage-v0_1/best_model",
                                   "b/rainbow/SearchCoverage-v0_1/best_model", "b/rainbow/SearchCoverage-v0_1/SearchCoverage-v0"]
    assert agent_labels(["x/run/m.zip", "random"]) == ["run/m", "random"]
    with pytest.raises(SystemExit, match="given twice"):
        main(["evaluate", "--agents", "greedy", "greedy", "--episodes", "1", "--steps", "2"])


class _FirstAllowed:
    """Prefers actions in a fixed order; takes the first one the masks allow."""

    def __init__(self, order):
        self.order = list(order)

    def predict(self, obs, state=None, episode_start=None, deterministic=True, action_masks=None):
        allowed = np.ones(6, bool) if action_masks is None else np.asarray(action_masks)
        return np.int64(next(a for a in self.order if allowed[a])), state


def test_loop_breaker_hands_out_the_least_tried_legal_actions_at_a_repeated_observation():
    from sb3_pointcloud.evaluation import LoopBreaker

    agent = LoopBreaker(_FirstAllowed([3, 0, 1, 2, 4, 5]), 6)
    same, other = np.zeros((3, 2), np.float32), np.ones((3, 2), np.float32)
    legal = np.array([True, False, True, True, True, True])
    got = [int(agent.predict(same, action_masks=legal)[0]) for _ in range(7)]
    # the agent's order, skipping the illegal 1, each action once, then round again
    assert got == [3, 0, 2, 4, 5, 3, 0]
    assert int(agent.predict(other, action_masks=legal)[0]) == 3  # a new observation: the agent's own choice
    assert agent.repeats == 6
    agent.reset()
    assert int(agent.predict(same, action_masks=legal)[0]) == 3 and agent.repeats == 0
    with pytest.raises(ValueError, match="action_masks"):
        LoopBreaker(object(), 6)


def test_loop_breaker_gets_a_spinning_agent_out_of_its_cycle():
    import gymnasium as gym

    import search_coverage_envs  # noqa: F401
    from sb3_pointcloud.evaluation import LoopBreaker, run_agent

    env = gym.make("SearchCoverage-v0", sensor_resolution=(80, 48), max_episode_steps=40)
    spinner = _FirstAllowed([4, 0, 2, 3, 1, 5])  # rotates clockwise for ever
    plain = run_agent(spinner, env, episodes=3, steps=40)
    broken = run_agent(LoopBreaker(spinner, 6), env, episodes=3, steps=40)
    # four turns see everything the spot offers, then the plain spinner adds nothing
    assert np.all(plain["points"][:, 40] == plain["points"][:, 8])
    assert np.all(broken["points"][:, 40] > plain["points"][:, 40])
    assert broken["collisions"].sum() == 0


def test_iqm_ci_leaves_numpys_global_generator_alone():
    from sb3_pointcloud.evaluation import iqm_ci

    np.random.seed(123)
    expected = np.random.random(3)
    np.random.seed(123)
    iqm_ci(np.arange(20.0), reps=50)
    np.testing.assert_array_equal(np.random.random(3), expected)
    assert iqm_ci(np.arange(20.0), reps=50) == iqm_ci(np.arange(20.0), reps=50)


def test_evaluate_refuses_to_overwrite_results_unless_told_and_replaces_them_whole(tmp_path):
    out = tmp_path / "ev"
    args = ["evaluate", "--agents", "random", "--episodes", "1", "--steps", "3", "--out", str(out), "--no-progress",
            "--env-kwargs", *ENV_KW]
    main(args)
    first = (out / "summary.json").read_text()
    (out / "stray.txt").write_text("from an older run")
    with pytest.raises(SystemExit, match="already holds results; pass --overwrite"):
        main(args)
    assert (out / "summary.json").read_text() == first
    main([*args, "--overwrite", "--seed", "5"])
    # --overwrite replaces the command's own files and nothing else: the user's file stays
    assert sorted(os.listdir(out)) == ["comparison.png", "episodes.csv", "stray.txt", "summary.json"]
    assert (out / "stray.txt").read_text() == "from an older run"
    assert json.loads((out / "summary.json").read_text())["meta"]["seed"] == 5
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".ev.")]  # no staging folder left


@pytest.mark.parametrize("command, outputs", [
    (["evaluate", "--agents", "random", "--episodes", "1", "--steps", "3", "--no-progress"],
     {"comparison.png", "episodes.csv", "summary.json"}),
    (["record-episode", "--agent", "random", "--steps", "3"], {"trajectory.png", "episode.gif", "cloud.ply"}),
])
def test_overwrite_keeps_a_users_files_and_folders(command, outputs, tmp_path):
    out = tmp_path / "mine"
    (out / "notes").mkdir(parents=True)
    (out / "notes" / "todo.md").write_text("my notes")
    (out / "README.txt").write_text("mine")
    main([*command, "--out", str(out), "--env-kwargs", *ENV_KW])  # no results there yet: no --overwrite needed
    main([*command, "--out", str(out), "--env-kwargs", *ENV_KW, "--overwrite"])
    assert set(os.listdir(out)) == outputs | {"notes", "README.txt"}
    assert (out / "notes" / "todo.md").read_text() == "my notes" and (out / "README.txt").read_text() == "mine"


@pytest.mark.parametrize("where", [".", "..", "HOME", "link"])
def test_out_that_is_not_a_folder_of_its_own_is_refused(where, tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    (work / "keep.txt").write_text("keep")
    monkeypatch.chdir(work)
    (tmp_path / "home").mkdir()
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    where = str(tmp_path / "home") if where == "HOME" else where
    (tmp_path / "real").mkdir()
    os.symlink(tmp_path / "real", work / "link")
    with pytest.raises(SystemExit, match="symlink|working directory, the home folder or a folder above them"):
        main(["evaluate", "--agents", "random", "--episodes", "1", "--steps", "3", "--out", where, "--overwrite",
              "--no-progress", "--env-kwargs", *ENV_KW])
    assert (work / "keep.txt").read_text() == "keep" and os.listdir(tmp_path / "real") == []


def test_a_failed_evaluation_leaves_the_previous_results(tmp_path, monkeypatch):
    from sb3_pointcloud import evaluation

    out = tmp_path / "ev"
    args = ["evaluate", "--agents", "random", "--episodes", "1", "--steps", "3", "--out", str(out), "--no-progress",
            "--env-kwargs", *ENV_KW]
    main(args)
    before = {f: (out / f).read_bytes() for f in os.listdir(out)}

    def full_disk(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(evaluation, "plot_comparison", full_disk, raising=False)
    monkeypatch.setattr("sb3_pointcloud.plots.plot_comparison", full_disk)
    with pytest.raises(SystemExit, match="No space left on device"):  # one line, no traceback
        main([*args, "--overwrite"])
    with pytest.raises(OSError):  # --debug: the exception itself
        main([*args, "--overwrite", "--debug"])
    assert {f: (out / f).read_bytes() for f in os.listdir(out)} == before
