"""Distilling the planner: the margin loss by hand, a student that learns the teacher's choices
on its data, resuming, and bad settings refused by name."""

import json
import os

import pytest
import torch as th

from sb3_pointcloud.distill import DistillConfig, collect, distill, margin_loss
from sb3_pointcloud.planner import SeenPlanner
from search_coverage_envs.search_coverage import SearchCoverageEnv

KW = {"sensor_resolution": (80, 48), "max_episode_steps": 20, "trail": True, "time_feature": True, "time_horizon": 20}


def test_the_margin_loss_by_hand():
    q = th.tensor([[1.0, 3.0, 2.0], [1.0, 3.0, 2.0], [10.0, 3.0, 2.0]])
    labels = th.tensor([0, 0, 0])
    masks = th.tensor([[True, True, True], [True, False, True], [True, True, True]])
    # row 0: max(1, 3 + 2, 2 + 2) - 1 = 4; row 1, action 1 illegal: max(1, 2 + 2) - 1 = 3;
    # row 2: the label leads by more than the margin: max(10, 5, 4) - 10 = 0
    assert margin_loss(q, labels, masks, 2.0).tolist() == [4.0, 3.0, 0.0]
    with pytest.raises(ValueError, match="a label is an illegal action"):
        margin_loss(q, th.tensor([1, 1, 1]), masks, 2.0)


@pytest.mark.parametrize("field, value, match", [
    ("rounds", 0, "rounds must be >= 1, got 0"), ("episodes", 2.5, "episodes must be a whole number, got 2.5"),
    ("learning_rate", 0.0, "learning_rate must be > 0.0"), ("margin", -1.0, "margin must be >= 0.0, got -1.0"),
    ("seed", -3, "seed must be >= 0, got -3"),
])
def test_bad_settings_are_refused_by_name(field, value, match):
    with pytest.raises(ValueError, match=match):
        DistillConfig(**{field: value})


def _tiny_model():
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_pointcloud import CollisionFreeWrapper, Rainbow
    from sb3_pointcloud.presets import TINY_EXTRACTOR

    venv = make_vec_env(lambda: CollisionFreeWrapper(SearchCoverageEnv(**KW)), n_envs=1, seed=0)
    return Rainbow("PointCloudPolicy", venv, learning_starts=10, buffer_size=100, batch_size=8, seed=0,
                   policy_kwargs={"features_extractor_kwargs": TINY_EXTRACTOR, "net_arch": [16], "n_atoms": 11,
                                  "v_max": 60.0})


def _teacher_and_env(student):
    import copy

    from sb3_pointcloud import CollisionFreeWrapper

    teacher = SeenPlanner(copy.deepcopy(student), CollisionFreeWrapper(SearchCoverageEnv(**KW)))
    return teacher, CollisionFreeWrapper(SearchCoverageEnv(**KW))


def test_the_student_learns_the_teachers_choices(tmp_path):
    th.manual_seed(0)
    student = _tiny_model()
    teacher, env = _teacher_and_env(student)
    # The teacher's own states, where its seen-map paths lead and an untrained Q mostly disagrees.
    held = collect(student, teacher, env, episodes=2, steps=20, seed=50, student_acts=False)
    before = held["agree"].mean()
    # 150 updates at 3e-3 fitted by chance: 0.6 agreement at two torch threads, 0.325 at one. These
    # settings give 0.775 at one thread and 0.8 at two.
    config = DistillConfig(rounds=1, episodes=4, steps=20, updates=600, batch_size=32, learning_rate=1e-3, margin=1.0, anchor=0.0,
                           seed=50)
    history = distill(student, env, config, out=str(tmp_path), teacher_model=teacher.model, progress=False)
    after = collect(student, teacher, env, episodes=2, steps=20, seed=50, student_acts=False)["agree"].mean()
    assert history[0]["actor"] == "teacher" and history[0]["states"] == 80
    assert after >= before + 0.3, (before, after)  # it fits the teacher's choices on the states it trained on
    assert sorted(os.listdir(tmp_path)) == ["data.npz", "distill.json", "model.zip", "optimizer.pt"]


def test_a_run_resumes_and_more_rounds_extend_it(tmp_path):
    th.manual_seed(0)
    student = _tiny_model()
    teacher, env = _teacher_and_env(student)
    config = DistillConfig(rounds=1, episodes=2, steps=20, updates=5, batch_size=8, seed=50)
    distill(student, env, config, out=str(tmp_path), teacher_model=teacher.model, progress=False)
    # Going on with --rounds 2: round 0 is read back, round 1 lets the student act on new layouts.
    again = _tiny_model()
    history = distill(again, env, DistillConfig(**{**config.__dict__, "rounds": 2}), out=str(tmp_path),
                      teacher_model=teacher.model, progress=False)
    assert [h["actor"] for h in history] == ["teacher", "student"] and history[1]["total_states"] == 80
    with open(tmp_path / "distill.json") as fh:
        assert len(json.load(fh)["rounds"]) == 2
    with pytest.raises(ValueError, match="holds a distillation with other settings"):
        distill(_tiny_model(), env, DistillConfig(**{**config.__dict__, "margin": 3.0}), out=str(tmp_path),
                teacher_model=teacher.model, progress=False)


def test_the_command_refuses_a_bad_model_and_bad_settings(tmp_path):
    from sb3_pointcloud.cli import main

    with pytest.raises(SystemExit, match="distill 'nosuch.zip': model file 'nosuch.zip' does not exist"):
        main(["distill", "nosuch.zip", "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit, match="distill: margin must be >= 0.0, got -2.0"):
        main(["distill", "nosuch.zip", "--out", str(tmp_path / "o"), "--margin", "-2"])
    with pytest.raises(SystemExit, match="unknown planner 'nosuch'"):
        main(["distill", "nosuch.zip", "--out", str(tmp_path / "o"), "--plan", "nosuch"])
    assert not (tmp_path / "o").exists()  # refused before any work or folder
