"""Baselines against the env's own oracle, and their legality."""

import numpy as np
import pytest

from sb3_pointcloud.baselines import GreedyOracle, Lookahead, make_baseline
from search_coverage_envs.search_coverage import SearchCoverageEnv

KW = {"sensor_resolution": (80, 48), "max_episode_steps": 40}


def _state(env):
    return (env.pose, env.map.counts.copy(), env.map.n_voxels, env._t)


def test_greedy_picks_the_max_peek_among_legal_actions_and_changes_nothing():
    env = SearchCoverageEnv(**KW)
    obs, _ = env.reset(seed=0)
    greedy = GreedyOracle(env)
    for _ in range(40):
        mask = env.action_masks()
        peeks = {a: env.peek(a) for a in np.flatnonzero(mask)}
        before = _state(env)
        obs_before = obs.copy()
        a, _ = greedy.predict(obs)
        after = _state(env)
        assert before[0] == after[0] and before[2:] == after[2:] and (before[1] == after[1]).all()
        np.testing.assert_array_equal(env._observation(), obs_before)
        assert mask[int(a)] and peeks[int(a)] == max(peeks.values())
        assert int(a) == min(k for k, v in peeks.items() if v == max(peeks.values())), "ties go to the lowest index"
        obs, r, term, trunc, _ = env.step(a)
        assert r == peeks[int(a)]
        if term or trunc:
            break


def test_lookahead_1_equals_greedy():
    env = SearchCoverageEnv(**KW)
    obs, _ = env.reset(seed=3)
    greedy, look = GreedyOracle(env), Lookahead(env, 1)
    for _ in range(30):
        a, _ = greedy.predict(obs)
        assert look.predict(obs)[0] == a
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break


def test_peek_path_equals_stepping_the_path():
    env = SearchCoverageEnv(**KW)
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(10):
        seq = [int(a) for a in rng.integers(0, 6, size=2)]
        expected = env.peek_path(seq)
        twin = SearchCoverageEnv(**KW)
        twin.reset(seed=1, options={"pose": env.pose, "targets": env.layout.targets})
        for p in env.trajectory[1:]:
            twin.map.insert(*twin.view.scan(p))
        total = 0.0
        for a in seq:
            _, r, term, _, _ = twin.step(a)
            total += r
            if term:
                break
        assert total == expected
        env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))


@pytest.mark.parametrize("name", ["random", "frontier", "lawnmower", "lookahead-2", "greedy"])
def test_baselines_never_choose_an_illegal_action(name):
    env = SearchCoverageEnv(scene="clutter", **KW)
    agent = make_baseline(name, env)
    for ep in range(2):
        obs, _ = env.reset(seed=ep)
        agent.reset()
        for _ in range(40 if name != "lookahead-2" else 10):
            a, _ = agent.predict(obs)
            assert env.action_masks()[int(a)]
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break


def test_unknown_baseline_is_a_clear_error():
    env = SearchCoverageEnv(**KW)
    with pytest.raises(ValueError, match=r"unknown baseline 'gredy'"):
        make_baseline("gredy", env)
    with pytest.raises(ValueError, match="lookahead needs an integer"):
        make_baseline("lookahead-x", env)


def test_frontier_explores_multiroom_and_beats_random_legal():
    """Behind interior walls a pose can be in range of an unseen cell and still never see it: the
    frontier must not wait there (it once stalled at 72.8 points while random legal got 153.6)."""
    import gymnasium as gym

    import search_coverage_envs  # noqa: F401
    from sb3_pointcloud.evaluation import run_agent

    env = gym.make("SearchCoverage-MultiRoom-v0", max_episode_steps=50)
    finals = {}
    for name in ("frontier", "random"):
        run = run_agent(make_baseline(name, env, seed=0), env, episodes=2, steps=50, seed=1000)
        finals[name] = run["points"][:, -1].mean()
        if name == "frontier":
            assert (run["points"][:, 50] > run["points"][:, 25] + 40).all(), "still finding points after step 25"
    assert finals["frontier"] > 2 * finals["random"], finals



def test_a_new_baseline_is_one_table_entry(monkeypatch):
    """Registering a toy baseline makes it a name that load_agent, the protocol and the CLI's help know."""
    from sb3_pointcloud import baselines
    from sb3_pointcloud.evaluation import load_agent, run_agent

    class AlwaysFirstLegal(baselines.Baseline):
        name = "first-legal"

        def act(self, obs):
            return int(np.flatnonzero(self.env.unwrapped.action_masks())[0])

    monkeypatch.setattr(baselines, "BASELINES", dict(baselines.BASELINES))
    baselines.register_baseline("first-legal", lambda env, seed: AlwaysFirstLegal(env))
    assert "first-legal" in baselines.baseline_names()
    with pytest.raises(ValueError, match="already registered"):
        baselines.register_baseline("first-legal", lambda env, seed: AlwaysFirstLegal(env))
    env = SearchCoverageEnv(**KW)
    agent = load_agent("first-legal", env)
    assert isinstance(agent, AlwaysFirstLegal)
    run = run_agent(agent, env, episodes=1, steps=5, seed=0)
    assert run["points"].shape == (1, 6)


def test_every_name_in_the_table_builds_and_unknown_ones_list_the_table():
    from sb3_pointcloud import baselines

    env = SearchCoverageEnv(**KW)
    for name in [*baselines.BASELINES, "lookahead-2", "lookahead-1-seen"]:
        assert isinstance(baselines.make_baseline(name, env), baselines.Baseline), name
    with pytest.raises(ValueError, match="choose from greedy, greedy-seen, random, frontier, lawnmower, lookahead-K"):
        baselines.make_baseline("nosuch", env)
