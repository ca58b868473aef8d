"""The extractor: shapes, invariances, FPS prefix, gradients."""

import warnings

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from envs.search_coverage import SearchCoverageEnv
from sb3_pointcloud import PAPER_ARCHS, PointCloudExtractor


@pytest.fixture(scope="module")
def env_obs():
    """A batch of real observations from short random walks."""
    env = SearchCoverageEnv(sensor_resolution=(80, 48))
    out = []
    rng = np.random.default_rng(0)
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        for _ in range(8 + 4 * seed):
            obs, *_ = env.step(rng.choice(np.flatnonzero(env.action_masks())))
        out.append(obs)
    return env.observation_space, th.as_tensor(np.stack(out))


def _small(space, arch, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return PointCloudExtractor(space, arch=arch, **kw)


@pytest.mark.parametrize("arch", PAPER_ARCHS)
def test_output_shape_for_every_paper_arch(env_obs, arch):
    space, obs = env_obs
    ex = _small(space, arch, k=8)
    out = ex(obs)
    assert out.shape == (4, ex.features_dim) and th.isfinite(out).all()


def _shuffle_valid(obs, rng):
    out = obs.clone()
    for b in range(len(obs)):
        n = int(obs[b, :, -1].sum())
        perm = 1 + th.as_tensor(rng.permutation(n - 1))
        out[b, 1:n] = obs[b, perm]
    return out


@pytest.mark.parametrize("arch", ["Cs64s32h4", "Ss64s32h2", "Ss0s0h8"])
def test_permutation_and_padding_invariance_when_fps_is_computed(env_obs, arch, rng):
    space, obs = env_obs
    th.manual_seed(0)
    ex = _small(space, arch, k=8, fps_ordered=False).eval()
    with th.no_grad():
        ref = ex(obs)
        np.testing.assert_allclose(ex(_shuffle_valid(obs, rng)).numpy(), ref.numpy(), atol=1e-5)
        padded = th.cat([obs, th.zeros(len(obs), 37, obs.shape[2])], dim=1)
        np.testing.assert_allclose(ex(padded).numpy(), ref.numpy(), atol=1e-5)


def test_fps_prefix_equals_computed_fps_on_env_observations(env_obs):
    space, obs = env_obs
    th.manual_seed(0)
    a = _small(space, "Cs64s32h4", k=8, fps_ordered=True).eval()
    b = _small(space, "Cs64s32h4", k=8, fps_ordered=False).eval()
    b.load_state_dict(a.state_dict())
    with th.no_grad():
        np.testing.assert_allclose(a(obs).numpy(), b(obs).numpy(), atol=1e-5)


def test_gradients_reach_every_parameter(env_obs):
    space, obs = env_obs
    ex = _small(space, "Cs64s32h4", k=8)
    ex(obs).square().sum().backward()
    for name, p in ex.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_no_batchnorm_anywhere(env_obs):
    ex = _small(env_obs[0], "Cs256s128h8")
    assert not any(isinstance(m, th.nn.modules.batchnorm._BatchNorm) for m in ex.modules())


def test_bf16_autocast_gives_float32_features_close_to_fp32(env_obs):
    space, obs = env_obs
    th.manual_seed(0)
    a = _small(space, "Cs64s32h4", k=8).eval()
    b = _small(space, "Cs64s32h4", k=8, bf16=True).eval()
    b.load_state_dict(a.state_dict())
    with th.no_grad():
        fa, fb = a(obs), b(obs)
    assert fb.dtype == th.float32
    assert (fa - fb).abs().max() < 0.05 * fa.abs().max()


def test_bad_observation_space_is_reported():
    with pytest.raises(ValueError, match="observation_space must be a Box"):
        PointCloudExtractor(spaces.Box(-1, 1, (10,)), arch="Cs4h1")
