"""FPS, kNN, gather and the raster against brute-force numpy references."""

import numpy as np
import pytest
import torch as th

from sb3_pointcloud.point_ops import GroupedMaxMLP, farthest_point_sample, gather, grouped_max_mlp_reference, knn, rasterise
from search_coverage_envs.voxel_map import fps_order


def _cloud(rng, b=3, n=40, n_valid=(40, 25, 7)):
    xyz = th.as_tensor(rng.normal(size=(b, n, 3)), dtype=th.float32)
    mask = th.zeros(b, n, dtype=th.bool)
    for i, v in enumerate(n_valid):
        mask[i, :v] = True
    return xyz * mask[..., None], mask


def _fps_reference(x, n):
    """Textbook FPS from row 0 with float64 distances."""
    chosen = [0]
    d = ((x - x[0]) ** 2).sum(1)
    while len(chosen) < min(n, len(x)):
        d[chosen] = -1
        nxt = int(d.argmax())
        chosen.append(nxt)
        d = np.minimum(d, ((x - x[nxt]) ** 2).sum(1))
    return chosen


def test_fps_matches_brute_force_and_never_picks_padding(rng):
    xyz, mask = _cloud(rng)
    idx, smask = farthest_point_sample(xyz, mask, 16)
    for b in range(3):
        v = int(mask[b].sum())
        ref = _fps_reference(xyz[b, :v].double().numpy(), 16)
        assert idx[b, : len(ref)].tolist() == ref
        assert smask[b].sum() == min(v, 16)
        assert mask[b][idx[b][smask[b]]].all()


def test_env_fps_order_matches_torch_fps(rng):
    xyz, mask = _cloud(rng, b=1, n_valid=(40,))
    env_order = fps_order(xyz[0].numpy())
    idx, _ = farthest_point_sample(xyz, mask, 40)
    assert idx[0].tolist() == env_order.tolist()


def test_knn_matches_brute_force_and_pads_with_self(rng):
    xyz, mask = _cloud(rng)
    q_idx = th.tensor([[0, 3, 5], [1, 2, 4], [0, 1, 6]])
    query = gather(xyz, q_idx)
    idx = knn(query, xyz, mask, 10, q_idx)
    assert idx.shape == (3, 3, 10)
    for b in range(3):
        v = int(mask[b].sum())
        pts = xyz[b, :v].double().numpy()
        for s in range(3):
            d = ((pts - pts[q_idx[b, s]]) ** 2).sum(1)
            ref = set(np.argsort(d, kind="stable")[: min(10, v)].tolist())
            got = idx[b, s].tolist()
            assert set(got) == ref | ({int(q_idx[b, s])} if v < 10 else set())
            assert all(mask[b, g] for g in got), "a padding row was a neighbour"
            if v < 10:
                assert got.count(int(q_idx[b, s])) == 10 - v + 1


def test_gather_shapes_and_values(rng):
    feats = th.arange(2 * 5 * 3, dtype=th.float32).view(2, 5, 3)
    idx = th.tensor([[[0, 4], [2, 2]], [[1, 3], [0, 0]]])
    out = gather(feats, idx)
    assert out.shape == (2, 2, 2, 3)
    assert th.equal(out[1, 0, 1], feats[1, 3])


def test_bad_shapes_are_reported():
    with pytest.raises(ValueError, match=r"xyz must be \(B, N, 3\), got \(2, 5\)"):
        farthest_point_sample(th.zeros(2, 5), th.ones(2, 5, dtype=th.bool), 2)
    with pytest.raises(ValueError, match="n_samples"):
        farthest_point_sample(th.zeros(1, 5, 3), th.ones(1, 5, dtype=th.bool), 9)
    with pytest.raises(ValueError, match="mask"):
        knn(th.zeros(1, 2, 3), th.zeros(1, 5, 3), th.ones(1, 4, dtype=th.bool), 2, th.zeros(1, 2, dtype=th.long))


def _grouped_inputs(dtype):
    g = th.Generator().manual_seed(0)
    bn, bs, k, c_in, c_out = 50, 12, 5, 6, 7
    per_point = th.randn(bn, c_in, dtype=dtype, generator=g, requires_grad=True)
    per_centroid = th.randn(bs, c_in, dtype=dtype, generator=g, requires_grad=True)
    idx = th.randint(0, bn, (bs * k,), generator=g)
    idx[::k] = idx[1::k]  # duplicate neighbours (knn's padding): ties in the max
    linear = th.nn.Linear(c_in, c_out).to(dtype)
    return per_point, per_centroid, idx, k, linear


def test_grouped_max_mlp_matches_plain_autograd_with_ties():
    per_point, per_centroid, idx, k, linear = _grouped_inputs(th.float64)
    params = (per_point, per_centroid, linear.weight, linear.bias)
    ref = grouped_max_mlp_reference(per_point, per_centroid, idx, k, linear)
    out = GroupedMaxMLP.apply(per_point, per_centroid, idx, k, linear.weight, linear.bias)
    grad = th.randn_like(ref)
    th.testing.assert_close(out, ref, rtol=0, atol=1e-12)
    for a, b in zip(th.autograd.grad(out, params, grad), th.autograd.grad(ref, params, grad)):
        th.testing.assert_close(a, b, rtol=0, atol=1e-12)
    assert th.autograd.gradcheck(lambda a, p, w, b: GroupedMaxMLP.apply(a, p, idx, k, w, b), params)


def test_grouped_max_mlp_only_computes_the_gradients_asked_for():
    per_point, per_centroid, idx, k, linear = _grouped_inputs(th.float32)
    per_point.requires_grad_(False)
    out = GroupedMaxMLP.apply(per_point, per_centroid, idx, k, linear.weight, linear.bias)
    out.sum().backward()
    assert per_point.grad is None and per_centroid.grad is not None and linear.weight.grad is not None


def test_rasterise_matches_a_loop_over_points(rng):
    """Each valid point inside the square adds its values to the cell under it (numpy's
    floor of the scaled coordinate); padding and points outside add nothing."""
    b, n, c, size, extent = 3, 50, 4, 7, 1.5
    xy = th.as_tensor(rng.uniform(-2.0, 2.0, size=(b, n, 2)), dtype=th.float32)
    vals = th.as_tensor(rng.normal(size=(b, n, c)), dtype=th.float32)
    mask = th.as_tensor(rng.random((b, n)) < 0.7)
    ref = np.zeros((b, c, size, size))
    for i in range(b):
        for j in range(n):
            x, y = xy[i, j].double().numpy()
            ix, iy = int(np.floor((x + extent) / (2 * extent) * size)), int(np.floor((y + extent) / (2 * extent) * size))
            if mask[i, j] and 0 <= ix < size and 0 <= iy < size:
                ref[i, :, ix, iy] += vals[i, j].double().numpy()
    out = rasterise(xy, vals, mask, size, extent)
    assert out.shape == (b, c, size, size)
    np.testing.assert_allclose(out.double().numpy(), ref, atol=1e-5)
    assert (ref != 0).any(axis=1).sum() > 20, "the test must put points in many cells"


def test_rasterise_passes_gradients_to_the_values_and_checks_shapes(rng):
    xy = th.zeros(1, 3, 2)
    vals = th.ones(1, 3, 2, requires_grad=True)
    mask = th.tensor([[True, True, False]])
    rasterise(xy, vals, mask, 4, 1.0).sum().backward()
    assert vals.grad.tolist() == [[[1.0, 1.0], [1.0, 1.0], [0.0, 0.0]]]
    with pytest.raises(ValueError, match="xy must be"):
        rasterise(th.zeros(1, 3, 3), vals, mask, 4, 1.0)
    with pytest.raises(ValueError, match="values must be"):
        rasterise(xy, th.ones(1, 2, 2), mask, 4, 1.0)
    with pytest.raises(ValueError, match="mask must be"):
        rasterise(xy, vals, mask.float(), 4, 1.0)
