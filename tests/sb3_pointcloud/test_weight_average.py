"""WeightAverage: Polyak averages of the policy's weights, saved as models beside the run.

Checked against a float64 average written from the formula over the weights recorded after
every update, and against a run without the callback (the training must be the same run)."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from test_aux_gain import TINY, _env  # tests/ directories are on sys.path (pytest prepend mode)

from sb3_pointcloud import Rainbow
from sb3_pointcloud.callbacks import WeightAverage
from sb3_pointcloud.evaluation import load_model

RUN = {**TINY, "train_freq": 2, "gradient_steps": 2, "target_update_interval": 20}  # 2 updates per train call


class _Recorder(BaseCallback):
    """The policy's parameters after each train call, with the update count then."""

    def __init__(self):
        super().__init__()
        self.seen = []

    def _on_step(self) -> bool:
        n = self.model._n_updates
        if n and (not self.seen or self.seen[-1][0] != n):
            self.seen.append((n, {k: v.detach().double().clone() for k, v in self.model.policy.named_parameters()}))
        return True

    def _on_training_end(self) -> None:  # learn() ends with a train call after the last env step
        self._on_step()


def _train(callbacks, steps=80):
    th.manual_seed(0)
    model = Rainbow("PointCloudPolicy", _env(n_envs=1), **RUN)
    model.learn(steps, callback=callbacks)
    return model


def test_averages_follow_the_formula_and_leave_the_run_unchanged(tmp_path):
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        rec = _Recorder()
        wa = WeightAverage(decays=[0.5, 0.9], save_path=str(tmp_path))
        model = _train([rec, wa])
        plain = _train([])
    finally:
        th.set_num_threads(threads)
    # The run is the run without the callback, weight for weight.
    for (k, a), b in zip(model.policy.state_dict().items(), plain.policy.state_dict().values()):
        assert th.equal(a, b), k
    assert len(rec.seen) >= 5 and all(b - a == 2 for (a, _), (b, _) in zip(rec.seen, rec.seen[1:]))
    for d in (0.5, 0.9):
        # From the formula: start at the first recorded update, then each train call's 2 updates
        # move the average as two steps toward the weights after them.
        ref = dict(rec.seen[0][1])
        for (n0, _), (n1, w) in zip(rec.seen, rec.seen[1:]):
            for _ in range(n1 - n0):
                ref = {k: d * ref[k] + (1 - d) * w[k] for k in ref}
        saved = load_model(str(tmp_path / f"weight_average_{d:g}.zip"))
        params = dict(saved.policy.named_parameters())
        final = dict(model.policy.named_parameters())
        moved = 0
        for k, v in ref.items():
            np.testing.assert_allclose(params[k].detach().double().numpy(), v.numpy(), rtol=1e-5, atol=1e-6, err_msg=k)
            moved += not th.equal(params[k], final[k])
        assert moved > 0, "the average is not the final weights"
        # buffers (the spectral norm's power-iteration vectors) are the final model's
        for (k, a), b in zip(saved.policy.named_buffers(), model.policy.buffers()):
            assert th.equal(a, b), k
    assert wa.paths[0.9].endswith("weight_average_0.9.zip")


def test_no_update_no_file(tmp_path):
    wa = WeightAverage(decays=0.99, save_path=str(tmp_path))
    Rainbow("PointCloudPolicy", _env(n_envs=1), **{**RUN, "learning_starts": 1000}).learn(20, callback=wa)
    assert not list(tmp_path.iterdir()) and wa.paths == {}


@pytest.mark.parametrize("decays", [[], 1.0, [0.9, 0.0], [True], "0.9"])
def test_bad_decays_are_refused_by_name(decays):
    with pytest.raises(ValueError, match="decays must be one or more numbers in"):
        WeightAverage(decays=decays)


def test_deploy_leaves_the_average_in_the_model_and_saves_the_online_weights(tmp_path):
    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        wa = WeightAverage(decays=[0.5, 0.9], deploy=0.9, save_path=str(tmp_path))
        model = _train([wa])
        plain = _train([])
    finally:
        th.set_num_threads(threads)
    average = dict(load_model(str(tmp_path / "weight_average_0.9.zip")).policy.named_parameters())
    online = dict(load_model(str(tmp_path / "weight_online.zip")).policy.named_parameters())
    for k, v in model.policy.named_parameters():
        assert th.equal(v, average[k]), k  # the model learn() returns is the deployed average
        assert th.equal(online[k], dict(plain.policy.named_parameters())[k]), k  # the weights that trained


@pytest.mark.parametrize("deploy", [0.95, True])
def test_deploy_must_be_one_of_the_decays(deploy):
    with pytest.raises(ValueError, match="deploy must be None or one of decays"):
        WeightAverage(decays=[0.9], deploy=deploy)
