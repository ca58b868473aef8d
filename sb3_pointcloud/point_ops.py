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


def knn(query: th.Tensor, xyz: th.Tensor, mask: th.Tensor, k: int, self_idx: th.Tensor) -> th.Tensor:
    """The k nearest valid points of each query.

    Where a cloud has fewer than ``k`` valid points, the missing neighbours are the query's
    own row ``self_idx``: a repeated neighbour leaves a max over K unchanged.

    :param query: (B, S, 3)
    :param xyz: (B, N, 3)
    :param mask: (B, N) bool
    :param self_idx: (B, S) long, the row of each query in ``xyz``
    :return: idx (B, S, K) long
    """
    _check(xyz, mask)
    n = xyz.shape[1]
    k_eff = min(k, n)
    d = th.cdist(query.float(), xyz.float()).square()  # (B, S, N)
    d = d.masked_fill(~mask[:, None, :], float("inf"))
    dist, idx = d.topk(k_eff, dim=-1, largest=False)  # (B, S, K)
    idx = th.where(th.isinf(dist), self_idx[..., None].expand_as(idx), idx)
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
