"""scripts/snapshot_mix.py: two saved models mixed by their weights (the parameters' mean, checked
against the two files' own parameters) or by their Q-values (the mean of each model's Q)."""

import numpy as np
import pytest
import torch as th
from test_aux_gain import TINY, _env  # tests/ directories are on sys.path (pytest prepend mode)
from test_cloud_report import script  # noqa: F401  (the fixture that loads a file of scripts/)

from sb3_pointcloud import Rainbow
from sb3_pointcloud.evaluation import load_model


@pytest.fixture(scope="module")
def two_models(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mix")
    model = Rainbow("PointCloudPolicy", _env(n_envs=1), **{**TINY, "learning_starts": 20})
    model.learn(40)
    model.save(folder / "a.zip")
    model.learn(40, reset_num_timesteps=False)  # more updates: other weights
    model.save(folder / "b.zip")
    obs = model.env.reset()
    return str(folder / "a.zip"), str(folder / "b.zip"), obs


def test_weights_mix_is_the_parameters_mean(two_models, script):  # noqa: F811 (the imported fixture)
    a, b, _ = two_models
    mixed = script("snapshot_mix").mix([a, b], "weights")
    pa, pb = (dict(load_model(f).policy.named_parameters()) for f in (a, b))
    moved = 0
    for k, v in mixed.policy.named_parameters():
        np.testing.assert_allclose(v.detach().numpy(), ((pa[k] + pb[k]) / 2).detach().numpy(), rtol=1e-6, atol=1e-7)
        moved += not th.equal(pa[k], pb[k])
    assert moved > 0, "the two models must differ for the test to mean anything"


def test_q_mix_is_the_mean_of_the_models_q(two_models, script):  # noqa: F811 (the imported fixture)
    a, b, obs = two_models
    mixed = script("snapshot_mix").mix([a, b], "q")
    qa, qb = (load_model(f)._q_numpy(obs) for f in (a, b))
    assert not np.allclose(qa, qb)
    np.testing.assert_allclose(mixed._q_numpy(obs), (qa + qb) / 2, rtol=1e-6)


def test_bad_mode_is_refused_by_name(two_models, script):  # noqa: F811 (the imported fixture)
    a, b, _ = two_models
    with pytest.raises(ValueError, match="mode must be 'weights' or 'q', got 'median'"):
        script("snapshot_mix").mix([a, b], "median")
