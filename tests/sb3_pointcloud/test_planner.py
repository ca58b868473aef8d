"""The seen map reads the observations alone: an unseen object changes none of its predictions,
and once every object is seen it predicts the env's own peek. The planner plays legal moves with
SB3's predict signature."""

import numpy as np
import pytest

from sb3_pointcloud.planner import PLANNERS, Rule, SeenMap, SeenPlanner, observed_cells, observed_pose, two_step_gains
from search_coverage_envs.contract import OBSTACLE, TARGET, ObsLayout
from search_coverage_envs.search_coverage import SearchCoverageEnv

KW = {"sensor_resolution": (80, 48), "max_episode_steps": None, "trail": True, "time_feature": True,
      "time_horizon": 60}


def _cells(rows):
    return np.array(rows, dtype=np.int64).reshape(-1, 2)


def test_the_pose_and_the_cells_are_read_from_the_observation():
    env = SearchCoverageEnv(**KW, scene="clutter")
    obs, _ = env.reset(seed=3)
    lay = ObsLayout.of_space(env.observation_space)
    for a in (0, 4, 0, 5, 0):
        if env.action_masks()[a]:
            obs, *_ = env.step(a)
        assert observed_pose(obs, lay, env.grid_shape) == env.pose
    layout = env.layout
    cells_t, cells_o = observed_cells(obs, lay, env.grid_shape, TARGET, OBSTACLE)
    seen_t, seen_o = {tuple(c) for c in cells_t}, {tuple(c) for c in cells_o}
    assert seen_t <= {tuple(c) for c in layout.targets} and seen_o <= {tuple(c) for c in layout.obstacles}


def test_an_unseen_object_changes_no_prediction():
    """Two worlds that differ only by a target the agent has not seen: the same predictions."""
    pose = (2, 6, 0)  # at the west wall, looking east
    seen_target, hidden = (8, 6), (1, 1)  # the second sits behind the agent's back
    worlds = []
    for targets in ([seen_target], [seen_target, hidden]):
        env = SearchCoverageEnv(**KW, n_targets=len(targets))
        obs, _ = env.reset(options={"targets": _cells(targets), "obstacles": _cells([]), "pose": pose})
        worlds.append((env, obs))
    lay = ObsLayout.of_space(worlds[0][0].observation_space)
    predictions = []
    for env, obs in worlds:
        assert tuple(hidden) not in {tuple(c) for c in observed_cells(obs, lay, env.grid_shape, TARGET)[0]}
        seen = SeenMap(env)
        seen.update(obs)
        mask = env.action_masks()
        predictions.append(([seen.peek(a) for a in range(6)], two_step_gains(seen, mask).tolist()))
    assert predictions[0] == predictions[1]
    # ... where the env itself, which knows the hidden target, differs on some two-step paths
    import itertools

    paths = list(itertools.product(range(6), repeat=2))
    assert any(worlds[0][0].peek_path(list(p)) != worlds[1][0].peek_path(list(p)) for p in paths)


def test_once_every_object_is_seen_the_seen_map_peeks_as_the_env():
    from sb3_pointcloud.baselines import GreedyOracle

    env = SearchCoverageEnv(**KW, scene="clutter")
    for seed in (0, 1, 2):
        obs, _ = env.reset(seed=seed)
        seen, greedy = SeenMap(env), GreedyOracle(env)
        seen.update(obs)
        layout = env.layout
        want = ({tuple(c) for c in layout.targets}, {tuple(c) for c in layout.obstacles})
        for _ in range(60):
            got = ({tuple(c) for c in seen.targets}, {tuple(c) for c in seen.obstacles})
            if got == want:
                break
            obs, _, term, trunc, _ = env.step(greedy.act(obs))
            seen.update(obs)
        assert got == want, f"seed {seed}: not every object was seen in 60 greedy steps"
        for a in np.flatnonzero(env.action_masks()):
            assert seen.peek(int(a)) == pytest.approx(env.peek(int(a)))
            for b in range(6):
                assert seen.peek_path([int(a), b]) == pytest.approx(env.peek_path([int(a), b]))


def test_rules_choose_legal_actions_by_their_definition():
    mask = np.array([True, True, False, True, True, True])
    gains = np.array([10.0, 10.0, -np.inf, 2.0, 0.0, 0.0])
    q = np.array([1.0, 5.0, 99.0, 3.0, 4.0, 0.0])
    assert Rule("threshold", 4.0).choose(gains, q, mask) == 1  # the most-gaining, ties to the higher Q
    assert Rule("threshold", 20.0).choose(gains, q, mask) == 1  # under the threshold: Q's legal argmax
    assert Rule("mix", 1.0).choose(gains, q, mask) == 1
    assert Rule("mix", 100.0).choose(gains, q, mask) == 1
    assert Rule("threshold", 0.0).choose(np.where(mask, 0.0, -np.inf), q, mask) == 1  # nothing to gain: Q


def test_the_planner_plays_a_model_with_sb3s_predict_and_stays_legal():
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_pointcloud import CollisionFreeWrapper, Rainbow
    from sb3_pointcloud.presets import TINY_EXTRACTOR

    kw = {**KW, "max_episode_steps": 30, "time_horizon": 30}
    venv = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**kw)), n_envs=1, seed=0)
    model = Rainbow("PointCloudPolicy", venv, learning_starts=10, buffer_size=100, batch_size=8, seed=0,
                    policy_kwargs={"features_extractor_kwargs": TINY_EXTRACTOR, "net_arch": [16], "n_atoms": 11})
    env = CollisionFreeWrapper(SearchCoverageEnv(**kw))
    for name in PLANNERS:
        planner = SeenPlanner(model, env, name)
        obs, info = env.reset(seed=5)
        planner.reset()
        total = 0.0
        for _ in range(30):
            action, _ = planner.predict(obs, deterministic=True, action_masks=env.action_masks())
            obs, r, term, trunc, info = env.step(int(action))  # the wrapper refuses an illegal move
            total += r
            if term or trunc:
                break
        assert not info["collided"] and planner.forwards == 30
        if name == "seen2":  # the seen map's gains lead while they are large: it gains (an untrained Q may not)
            assert total > 0
    with pytest.raises(ValueError, match="unknown planner 'nosuch'; choose from seen2, seen2-mix"):
        SeenPlanner(model, env, "nosuch")


@pytest.mark.parametrize("text, rule", [("seen2", PLANNERS["seen2"]), ("threshold:4", Rule("threshold", 4.0)),
                                        ("mix:0.25", Rule("mix", 0.25))])
def test_planner_names_and_spelled_rules(text, rule):
    from sb3_pointcloud.planner import parse_rule

    assert parse_rule(text) == rule


@pytest.mark.parametrize("text", ["nosuch", "mix:-1", "threshold:", "threshold:nan", "mix:x", "pick:1"])
def test_bad_planner_names_are_refused_with_the_choices(text):
    from sb3_pointcloud.planner import parse_rule

    with pytest.raises(ValueError, match=f"unknown planner {text!r}; choose from seen2, seen2-mix, or threshold"):
        parse_rule(text)


def test_evaluate_plans_with_plan_alone_and_names_the_planner(tmp_path):
    import json

    from stable_baselines3.common.env_util import make_vec_env

    from sb3_pointcloud import CollisionFreeWrapper, Rainbow
    from sb3_pointcloud.cli import main
    from sb3_pointcloud.presets import TINY_EXTRACTOR

    kw = {**KW, "max_episode_steps": 20, "time_horizon": 20}
    venv = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**kw)), n_envs=1, seed=0)
    model = Rainbow("PointCloudPolicy", venv, learning_starts=10, buffer_size=100, batch_size=8, seed=0,
                    policy_kwargs={"features_extractor_kwargs": TINY_EXTRACTOR, "net_arch": [16], "n_atoms": 11})
    model.save(tmp_path / "tiny.zip")
    main(["evaluate", "--agents", str(tmp_path / "tiny.zip"), "--plan", "--episodes", "1", "--steps", "5",
          "--env-kwargs", "sensor_resolution:(80,48)", "--out", str(tmp_path / "ev"), "--no-progress"])
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert [a.split("/")[-1] for a in summary["agents"]] == ["tiny (plan=seen2)"] and summary["meta"]["plan"] == ""
    with pytest.raises(SystemExit, match="--plan with .*unknown planner 'x'"):
        main(["evaluate", "--agents", str(tmp_path / "tiny.zip"), "--plan", "x", "--episodes", "1", "--steps", "5",
              "--env-kwargs", "sensor_resolution:(80,48)", "--out", str(tmp_path / "ev2"), "--no-progress"])


def test_enjoy_plays_the_shipped_agent_through_the_planner(tmp_path):
    import os
    import subprocess
    import sys

    root = os.path.join(os.path.dirname(__file__), "..", "..")
    out = subprocess.run([sys.executable, "-m", "sb3_pointcloud", "enjoy", "--algo", "rainbow", "--env",
                          "SearchCoverage-v0", "-f", os.path.join(root, "pretrained"), "--no-render", "-n", "40",
                          "--plan"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    bad = subprocess.run([sys.executable, "-m", "sb3_pointcloud", "enjoy", "--algo", "rainbow", "--env",
                          "SearchCoverage-v0", "-f", os.path.join(root, "pretrained"), "--plan", "nosuch"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert bad.returncode != 0 and "--plan: unknown planner 'nosuch'" in bad.stderr
