"""Batched, padding-aware point operations: FPS, kNN and gather.

Shape legend: B batch, N points, S centroids, K neighbours, C channels.
``mask`` is (B, N) bool, True where a row is a valid point. Valid rows come first.
"""

from __future__ import annotations

import torch as th


def _check(xyz: th.Tensor, mask: th.Tensor) -> None:
    if xyz.dim() != 3 or xyz.shape[-1] != 3:
        raise ValueError(f"xyz must be (B, N, 3), got {tuple(xyz.shape)}")
    if mask.shape != xyz.shape[:2] or mask.dtype != th.bool:
        raise ValueError(f"mask must be a bool (B, N) = {tuple(xyz.shape[:2])}, got {mask.dtype} {tuple(mask.shape)}")


def farthest_point_sample(xyz: th.Tensor, mask: th.Tensor, n_samples: int) -> tuple[th.Tensor, th.Tensor]:
    """Farthest point sampling from row 0, deterministic, never picking a padding row.

    When a cloud has fewer valid points than ``n_samples``, its extra slots repeat row 0 and
    are marked invalid in the returned mask.

    :param xyz: (B, N, 3)
    :param mask: (B, N) bool
    :return: idx (B, S) long, and the sample mask (B, S) bool
    """
    _check(xyz, mask)
    b, n, _ = xyz.shape
    if not 0 < n_samples <= n:
        raise ValueError(f"n_samples must lie in [1, N={n}], got {n_samples}")
    idx = th.zeros(b, n_samples, dtype=th.long, device=xyz.device)
    dist = th.full((b, n), float("inf"), device=xyz.device, dtype=xyz.dtype)
    dist = dist.masked_fill(~mask, -1.0)  # padding is never the farthest
    cur = th.zeros(b, dtype=th.long, device=xyz.device)
    ar = th.arange(b, device=xyz.device)
    for s in range(n_samples):
        idx[:, s] = cur
        d = ((xyz - xyz[ar, cur][:, None, :]) ** 2).sum(-1)  # (B, N)
        dist = th.minimum(dist, d)
        dist[ar, cur] = -1.0
        cur = dist.argmax(dim=1)
    n_valid = mask.sum(1, keepdim=True)  # (B, 1)
    sample_mask = th.arange(n_samples, device=xyz.device)[None, :] < n_valid
    idx = idx.masked_fill(~sample_mask, 0)
    return idx, sample_mask


_INF_BITS = 0x7F800000  # float32 +inf as int32


def squared_distances(query: th.Tensor, xyz: th.Tensor) -> th.Tensor:
    """(B, S, 3), (B, N, 3) -> (B, S, N) float32: dx² + dy² + dz², each pair on its own.

    Each entry is the same whatever the batch and N, unlike ``cdist``, whose matrix-product
    form rounds by shape and breaks near-ties (neighbours 1e-8 apart) differently: the
    neighbours that a replay buffer keeps for one observation are those that a batch finds.
    """
    xyz_t = xyz.float().transpose(1, 2).contiguous()  # (B, 3, N): each coordinate a contiguous row
    query = query.float()
    d = (query[..., 0, None] - xyz_t[:, None, 0]).square_()
    d += (query[..., 1, None] - xyz_t[:, None, 1]).square_()
    d += (query[..., 2, None] - xyz_t[:, None, 2]).square_()
    return d


def knn(query: th.Tensor, xyz: th.Tensor, mask: th.Tensor, k: int, self_idx: th.Tensor) -> th.Tensor:
    """The k nearest valid points of each query.

    Where a cloud has fewer than ``k`` valid points, the missing neighbours are the query's
    own row ``self_idx``: a repeated neighbour leaves a max over K unchanged. Points at equal
    distances go to the lower row, whatever the batch and N.

    :param query: (B, S, 3)
    :param xyz: (B, N, 3)
    :param mask: (B, N) bool
    :param self_idx: (B, S) long, the row of each query in ``xyz``
    :return: idx (B, S, K) long
    """
    _check(xyz, mask)
    n = xyz.shape[1]
    k_eff = min(k, n)
    d = squared_distances(query, xyz)  # (B, S, N)
    # Padding is pushed to +inf by adding a (B, 1, N) row: the same numbers as a masked_fill of
    # the (B, S, N) distances, which on CPU costs a bool pass over all of them (about 5x slower).
    d.add_(th.zeros(mask.shape, dtype=d.dtype, device=d.device).masked_fill_(~mask, float("inf"))[:, None, :])
    # Ties (the sensor's rays land symmetrically: equal distances are common) go to the lower
    # row, whatever N: the key is the distance's bits (ordered as the floats, all >= 0) then the
    # row. An int64 topk is also faster than a float32 one here.
    bits = max(n - 1, 1).bit_length()
    key = (d.view(th.int32).long() << bits) + th.arange(n, device=d.device)
    top, idx = key.topk(k_eff, dim=-1, largest=False)  # (B, S, K)
    far = top >= (_INF_BITS << bits)
    idx = th.where(far, self_idx[..., None].expand_as(idx), idx)
    if k_eff < k:
        idx = th.cat([idx, self_idx[..., None].expand(-1, -1, k - k_eff)], dim=-1)
    return idx


def gather(feats: th.Tensor, idx: th.Tensor) -> th.Tensor:
    """Rows of ``feats`` (B, N, C) at ``idx`` (B, S) or (B, S, K): (B, S, C) or (B, S, K, C).

    One ``index_select`` on the flattened rows: much cheaper than ``th.gather`` with an
    expanded (B, S*K, C) index, forwards and backwards (index_add instead of scatter_add).
    """
    if feats.dim() != 3 or idx.shape[0] != feats.shape[0]:
        raise ValueError(f"feats must be (B, N, C) and idx (B, ...), got {tuple(feats.shape)} and {tuple(idx.shape)}")
    b, n, c = feats.shape
    offset = (th.arange(b, device=idx.device) * n).view(b, *([1] * (idx.dim() - 1)))
    flat = (idx + offset).reshape(-1)  # (B*S*K,)
    out = feats.reshape(b * n, c).index_select(0, flat)  # (B*S*K, C)
    return out.view(*idx.shape, c)


def grouped_max_mlp_reference(per_point, per_centroid, idx, k: int, linear: th.nn.Linear) -> th.Tensor:
    """``max_k relu(linear(relu(A[nb] + P)))`` in plain autograd: :class:`GroupedMaxMLP`'s reference.

    Shapes as in :class:`GroupedMaxMLP`; also the path under autocast.
    """
    bs = per_centroid.shape[0]
    h = th.add(per_point.index_select(0, idx).view(bs, k, -1), per_centroid[:, None]).relu()
    return linear(h).relu().amax(dim=1)


class GroupedMaxMLP(th.autograd.Function):
    """``relu(max_k(relu(A[nb] + P) W^T) + b)``: an embedding block's grouped MLP and its max.

    The same numbers as ``max_k relu(Linear(relu(A[nb] + P)))`` (bias and ReLU are monotone, so
    they commute with the max), with a hand-written backward that makes few passes over the
    (B·S, K, C) tensors: the max's gradient goes to the entries equal to the max, split between
    ties (duplicate neighbours), as ``amax`` does; no autograd copies of in-place views.

    :param per_point: (B·N, C_in) rows, the first linear layer's share of the neighbours
    :param per_centroid: (B·S, C_in), its share of the centroids (with the first bias)
    :param idx: (B·S·K,) long, rows of ``per_point``, grouped by centroid
    :param k: neighbours per centroid
    :param weight: (C_out, C_in), the second linear layer
    :param bias: (C_out,)
    :return: (B·S, C_out)
    """

    @staticmethod
    @th.amp.custom_fwd(device_type="cpu", cast_inputs=th.bfloat16)  # under CPU autocast: all in bf16
    def forward(ctx, per_point, per_centroid, idx, k: int, weight, bias):
        bs, c_in = per_centroid.shape
        h = per_point.index_select(0, idx).view(bs, k, c_in)
        h.add_(per_centroid[:, None]).relu_()  # (BS, K, C_in); its own storage, in place is free
        z = th.mm(h.view(bs * k, c_in), weight.t()).view(bs, k, -1)  # (BS, K, C_out)
        peak = z.amax(dim=1)  # (BS, C_out); amax is ten times faster than max with indices
        out = (peak + bias).relu_()
        ctx.save_for_backward(h, z, peak, out, weight, idx)
        ctx.n_rows = per_point.shape[0]
        return out

    @staticmethod
    @th.amp.custom_bwd(device_type="cpu")
    def backward(ctx, grad_out):
        h, z, peak, out, weight, idx = ctx.saved_tensors
        bs, k, c_in = h.shape
        g_peak = grad_out.masked_fill(out <= 0, 0.0)  # (BS, C_out)
        # 1 where z is the max, else 0: z - peak is 0 exactly there and negative elsewhere. Float
        # ops only; a bool compare and its conversion cost about 6x more on CPU.
        at_peak = th.sub(z, peak[:, None]).sign_().add_(1.0)  # (BS, K, C_out)
        share = g_peak / at_peak.sum(dim=1)  # ties split the gradient, as amax does
        g_z = at_peak.mul_(share[:, None])  # (BS, K, C_out)
        g_z2 = g_z.view(bs * k, -1)
        g_weight = g_z2.t() @ h.view(bs * k, c_in) if ctx.needs_input_grad[4] else None
        g_bias = g_peak.sum(0) if ctx.needs_input_grad[5] else None
        g_point = g_centroid = None
        if ctx.needs_input_grad[0] or ctx.needs_input_grad[1]:
            g_h = th.ops.aten.threshold_backward(g_z2 @ weight, h.view(bs * k, c_in), 0).view(bs, k, c_in)  # first ReLU
            if ctx.needs_input_grad[1]:
                g_centroid = g_h.sum(dim=1)
            if ctx.needs_input_grad[0]:
                g_point = th.zeros(ctx.n_rows, c_in, dtype=g_h.dtype, device=g_h.device)
                g_point.index_add_(0, idx, g_h.view(bs * k, c_in))
        return g_point, g_centroid, None, None, g_weight, g_bias


def rasterise(xy: th.Tensor, values: th.Tensor, mask: th.Tensor, size: int, extent: float) -> th.Tensor:
    """Sum each valid point's values into the square grid cell under it.

    The grid covers ``[-extent, extent)`` on both axes in ``size`` x ``size`` cells, axis 0 along
    x and axis 1 along y; points outside it, and padding, add nothing.

    :param xy: (B, N, 2) coordinates
    :param values: (B, N, C) what each point adds to its cell
    :param mask: (B, N) bool
    :return: (B, C, size, size)
    """
    if xy.dim() != 3 or xy.shape[-1] != 2:
        raise ValueError(f"xy must be (B, N, 2), got {tuple(xy.shape)}")
    if values.dim() != 3 or values.shape[:2] != xy.shape[:2]:
        raise ValueError(f"values must be (B, N, C) = {tuple(xy.shape[:2])} + (C,), got {tuple(values.shape)}")
    if mask.shape != xy.shape[:2] or mask.dtype != th.bool:
        raise ValueError(f"mask must be a bool (B, N) = {tuple(xy.shape[:2])}, got {mask.dtype} {tuple(mask.shape)}")
    b, n, c = values.shape
    cell = th.floor((xy + extent) * (size / (2.0 * extent))).long()  # (B, N, 2)
    inside = mask & (cell >= 0).all(-1) & (cell < size).all(-1)
    flat = (th.arange(b, device=xy.device)[:, None] * size + cell[..., 0]) * size + cell[..., 1]  # (B, N)
    flat = th.where(inside, flat, b * size * size)  # one spare row takes what falls outside
    out = values.new_zeros(b * size * size + 1, c).index_add_(0, flat.reshape(-1), values.reshape(b * n, c))
    return out[:-1].view(b, size, size, c).permute(0, 3, 1, 2)


def to_pose_frame(points: th.Tensor, dx: float, dy: float, turns: int) -> th.Tensor:
    """Agent-frame points (..., 3) as the frame of another pose sees them: one at (dx, dy) in
    this frame, turned ``turns`` quarter turns counter-clockwise (the pose an action leads to).

    The new frame's origin is that pose and its +x the pose's heading; z is unchanged.
    """
    if points.shape[-1] != 3:
        raise ValueError(f"points must be (..., 3), got {tuple(points.shape)}")
    if isinstance(turns, bool) or not isinstance(turns, int):
        raise ValueError(f"turns must be a whole number of quarter turns, got {turns!r}")
    x, y = points[..., 0] - dx, points[..., 1] - dy
    for _ in range(turns % 4):  # the frame turns a quarter counter-clockwise: the coordinates turn clockwise
        x, y = y, -x
    return th.stack([x, y, points[..., 2]], dim=-1)
