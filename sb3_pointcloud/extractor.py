"""PointCloudExtractor: the paper's network up to the RL tail, as an SB3 features extractor.

Shape legend: B batch, N points, S centroids, K neighbours, C channels, H heads.

Input: the env's observation (B, 1 + max_points, C_in), row 0 the agent, valid rows first,
the last channel the validity flag, channels 0..2 the coordinates.

i) embedding blocks (FPS centroids, kNN, grouped MLP, max over K), ii) multi-head offset
attention, iii) max-pool over points broadcast and concatenated with the per-point features,
then a point-wise layer, a second max-pool and the agent row's features, giving (B, 2 * D).
"""

from __future__ import annotations

from contextlib import contextmanager

import gymnasium as gym
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from search_coverage_envs.contract import ObsLayout

from .arch import ArchSpec
from .checks import check_bool, check_number
from .point_ops import GroupedMaxMLP, farthest_point_sample, gather, grouped_max_mlp_reference, knn, rasterise

# Coordinates and heading sit at the same channels in every layout of the contract; validity
# is always the last channel. The other channels (classes, trail, time) are plain features.
XYZ, HEAD = ObsLayout().xyz, ObsLayout().heading


class NeighbourCache:
    """FPS and kNN shared between forwards on the same observation tensor, inside ``active()``.

    A double-DQN target runs the online and the target net on the same next observations; the
    neighbourhoods depend only on the coordinates and on the blocks' settings, so computing
    them once halves that work. A policy gives its online and target extractors one cache
    (:meth:`NeighbourPolicyMixin.shared_neighbours`). Outside ``active()`` nothing is kept.
    The key holds the tensor's memory, shape, strides and version (an in-place change
    invalidates it) and the settings of the blocks up to this one, so tensors must stay alive
    for the whole block.
    """

    def __init__(self) -> None:
        self._store: dict | None = None

    @contextmanager
    def active(self):
        """Keep what is computed until the outermost ``active()`` ends (a nested one shares it)."""
        previous = self._store
        if previous is None:
            self._store = {}
        try:
            yield self
        finally:
            self._store = previous

    def get(self, key):
        return None if self._store is None else self._store.get(key)

    def put(self, key, value) -> None:
        if self._store is not None:
            self._store[key] = value

    def __len__(self) -> int:
        return 0 if self._store is None else len(self._store)


def _masked_max(x: th.Tensor, mask: th.Tensor) -> th.Tensor:
    """Max over dim 1 of (B, N, C) where mask (B, N) holds."""
    fill = th.finfo(x.dtype).min
    return x.masked_fill(~mask[..., None], fill).amax(dim=1)


class EmbeddingBlock(nn.Module):
    """Grouped features [f_j - f_i ; f_i] -> Linear -> ReLU -> Linear -> ReLU -> max over K.

    The first linear layer is split, W [f_j - f_i; f_i] = W_a f_j + (W_b - W_a) f_i, and
    applied per point before the gather: the same result for K times less work.
    """

    def __init__(self, c_in: int, c_out: int, n_samples: int, k: int, mode: str) -> None:
        super().__init__()
        self.n_samples, self.k, self.mode = n_samples, k, mode
        self.lin1 = nn.Linear(2 * c_in, c_out)
        self.lin2 = nn.Linear(c_out, c_out)
        self.c_in = c_in
        self.fused = True  # GroupedMaxMLP; False: the same numbers through plain autograd

    def forward(self, xyz, feats, mask, fps_ordered: bool, cache: NeighbourCache | None = None, cache_key=None):
        """(B, N, 3), (B, N, C), (B, N) -> (B, S, 3), (B, S, C_out), (B, S)"""
        cached = cache.get(cache_key) if cache is not None else None
        if cached is None:
            cached = self.groups(xyz, mask, fps_ordered)
            if cache is not None:
                cache.put(cache_key, cached)
        c_idx, c_mask, nb, keep_idx = cached
        if self.mode == "S":
            xyz, feats, mask = gather(xyz, keep_idx), gather(feats, keep_idx), c_mask
        return self._group(xyz, feats, c_idx, c_mask, nb)

    def groups(self, xyz, mask, fps_ordered: bool):
        """(B, N, 3), (B, N) -> the centroids (B, S), their mask (B, S), the neighbours (B, S, K)
        and the rows kept (B, S): all that the block's grouping takes from the geometry."""
        n = xyz.shape[1]
        s = min(self.n_samples, n)
        if fps_ordered:
            c_idx = th.arange(s, device=xyz.device).expand(xyz.shape[0], s)  # the FPS prefix
            c_mask = mask[:, :s]
        else:
            c_idx, c_mask = farthest_point_sample(xyz, mask, s)  # (B, S)
        keep_idx = c_idx
        if self.mode == "S":
            # Segmentation: keep only the s sampled points, every one a centroid.
            xyz, mask = gather(xyz, c_idx), c_mask  # (B, S, .)
            c_idx = th.arange(s, device=xyz.device).expand(xyz.shape[0], s)  # (B, S)
        nb = knn(gather(xyz, c_idx), xyz, mask, self.k, c_idx)  # (B, S, K)
        return c_idx, c_mask, nb, keep_idx

    def prefix_groups(self, mask, nb):
        """The :meth:`groups` of FPS-ordered rows, whose neighbours ``nb`` (B, S', K) were found
        before (S' >= this batch's S: rows past a cloud's own centroids are masked out)."""
        s = min(self.n_samples, mask.shape[1])
        c_idx = th.arange(s, device=mask.device).expand(mask.shape[0], s)
        return c_idx, mask[:, :s], nb[:, :s], c_idx

    def _group(self, xyz, feats, c_idx, c_mask, nb):
        c_xyz = gather(xyz, c_idx)  # (B, S, 3)
        b, s, k = nb.shape
        w_a, w_b = self.lin1.weight[:, : self.c_in], self.lin1.weight[:, self.c_in :]
        per_point = feats @ w_a.T  # (B, N, C_out)
        c_feats = gather(feats, c_idx)  # (B, S, C)
        per_centroid = c_feats @ (w_b - w_a).T + self.lin1.bias  # (B, S, C_out)
        flat_nb = (nb + (th.arange(b, device=nb.device) * per_point.shape[1]).view(b, 1, 1)).reshape(-1)
        args = (per_point.reshape(-1, per_point.shape[-1]), per_centroid.reshape(b * s, -1), flat_nb, k)
        if self.fused and (per_point.device.type == "cpu" or not th.is_autocast_enabled(per_point.device.type)):
            out = GroupedMaxMLP.apply(*args, self.lin2.weight, self.lin2.bias)
        else:
            out = grouped_max_mlp_reference(*args, self.lin2)
        return c_xyz, out.view(b, s, -1) * c_mask[..., None], c_mask


class OffsetAttention(nn.Module):
    """PCT offset attention with H heads, concatenated, then a linear layer back to D.

    Per head: softmax over keys, then an L1 renormalisation over queries (PCT's), x_r = A^T v;
    the offset x - x_r goes through Linear -> LayerNorm -> ReLU and is added back to x.
    """

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"attention width {dim} must be divisible by the heads {heads}")
        self.heads, self.dh = heads, dim // heads
        self.qk = nn.Linear(dim, dim, bias=False)  # PCT shares the query and key weights
        self.v = nn.Linear(dim, dim)
        self.merge = nn.Linear(dim, dim)  # the heads' concat back to D
        self.trans = nn.Linear(dim, dim)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: th.Tensor, mask: th.Tensor) -> th.Tensor:
        """(B, S, D), (B, S) -> (B, S, D)"""
        b, s, d = x.shape
        q = self.qk(x).view(b, s, self.heads, self.dh).transpose(1, 2)  # (B, H, S, dh)
        v = self.v(x).view(b, s, self.heads, self.dh).transpose(1, 2)  # (B, H, S, dh)
        energy = q @ q.transpose(-1, -2) / self.dh**0.5  # (B, H, S, S) queries x keys
        # Padding keys get the dtype's lowest value, added as a (B, 1, 1, S) row: the softmax gives
        # them exactly 0, as a masked_fill would, without a bool pass over (B, H, S, S).
        far = th.zeros(mask.shape, dtype=energy.dtype, device=energy.device).masked_fill_(~mask, th.finfo(energy.dtype).min)
        energy = energy + far[:, None, None, :]
        attn = energy.softmax(dim=-1)
        attn = attn * mask[:, None, :, None]  # padding queries do not vote
        attn = attn / (1e-9 + attn.sum(dim=2, keepdim=True))  # L1 over queries, per key
        x_r = attn.transpose(-1, -2) @ v  # (B, H, S, dh): key j gathers from its queries
        x_r = self.merge(x_r.transpose(1, 2).reshape(b, s, d))  # (B, S, D)
        out = x + th.relu(self.norm(self.trans(x - x_r)))
        return out * mask[..., None]


# The CPU preset, chosen by benchmarks/learner_update.py (its updates/s against the paper's
# network: docs/results.md). It gives up the second embedding block and width: 32 centroids of
# 20 neighbours (640 > 513 keeps the coverage condition), 64 channels instead of 256, and puts
# the points in the agent's frame (egocentric; its effect on learning: docs/results.md).
CPU_PRESET = {"arch": "Cs32h4", "k": 20, "embed_dim": 32, "block_dims": (64,), "attn_dim": 64, "egocentric": True}
PAPER_PRESET = {"arch": "Cs256s128h8", "k": 32, "embed_dim": 64, "block_dims": (128, 256), "attn_dim": 256}


def _to_agent_frame(obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """Points relative to the agent (row 0), rotated so that +x is its heading.

    Returns the network input (agent row unchanged: world position and heading) and the
    geometry for FPS / kNN (agent at the origin).
    """
    xyz = obs[..., XYZ]
    c, s = obs[:, :1, HEAD.start], obs[:, :1, HEAD.start + 1]  # (B, 1)
    d = xyz - xyz[:, :1]
    ego = th.stack([c * d[..., 0] + s * d[..., 1], c * d[..., 1] - s * d[..., 0], d[..., 2]], dim=-1)
    inp = th.cat([ego, obs[..., XYZ.stop :]], dim=-1)
    inp = th.cat([obs[:, :1], inp[:, 1:]], dim=1)
    return inp, ego


class EgoRaster(nn.Module):
    """A bird's-eye grid of the points around the agent, read by a small CNN.

    In the agent's frame (agent at the grid's centre, +x its heading, as the actions), each cell
    holds log(1 + the count) of each point class over it and log(1 + the summed trail recency).
    Three 3 x 3 convolutions (the last two of stride 2) and a linear layer give ``dim`` features
    that keep where things are relative to the agent: which side is unobserved, what a step
    would bring into view.
    """

    def __init__(self, layout: ObsLayout, size: int, extent: float, dim: int) -> None:
        super().__init__()
        self.size, self.extent, self.dim = size, extent, dim
        self.channels = [layout.class_channel(c) for c in layout.class_ids] + list(layout.row_scalars)
        c = len(self.channels)
        self.conv = nn.Sequential(
            nn.Conv2d(c, 16, 3, padding=1), nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Flatten(),
        )
        side = (size + 1) // 2
        side = (side + 1) // 2
        self.out = nn.Sequential(nn.Linear(32 * side * side, dim), nn.ReLU())

    def grid(self, obs: th.Tensor, ego: th.Tensor, mask: th.Tensor) -> th.Tensor:
        """(B, N, C_in), (B, N, 3), (B, N) -> (B, C_r, size, size); the agent row is left out."""
        points = mask.clone()
        points[:, 0] = False
        return th.log1p(rasterise(ego[..., :2], obs[..., self.channels], points, self.size, self.extent))

    def forward(self, obs: th.Tensor, ego: th.Tensor, mask: th.Tensor) -> th.Tensor:
        return self.out(self.conv(self.grid(obs, ego, mask)))


class PointCloudExtractor(BaseFeaturesExtractor):
    """The paper's point-cloud network, configured by an arch string.

    :param observation_space: Box (1 + max_points, C_in); last channel the validity flag
    :param arch: ``NsXXXsXXXhX`` (see :mod:`sb3_pointcloud.arch`)
    :param k: neighbours per centroid (paper: 32)
    :param embed_dim: width of the point-wise input embedding
    :param block_dims: width of each embedding block (the last one is the attention width D
        when blocks exist)
    :param attn_dim: attention width D (paper: 256 features after attention)
    :param n_attn_layers: offset-attention layers in sequence
    :param fps_ordered: the observation rows are already in FPS order (the env's layout), so
        FPS is a prefix; set False to compute FPS in every forward
    :param bf16: run the network under bfloat16 autocast on CPU (features come out float32)
    :param egocentric: express the points in the agent's frame (origin at the agent, x along
        its heading) before the network sees them, so the geometry lines up with the actions,
        which are in the agent's frame too. The agent row keeps its world position and heading
        as features. Distances do not change, so FPS order and neighbourhoods are the same.
    :param raster_size: 0 (off), or the cells on a side of a bird's-eye grid in the agent's
        frame read by a small CNN (:class:`EgoRaster`), whose ``raster_dim`` features are
        concatenated to the point network's (the features grow to 2 * D + raster_dim). Needs an
        observation of the env's contract (its space, or its channel count, names its layout).
    :param raster_extent: half the grid's side, in the observation's normalised units (2.0: the
        whole scene from any pose, since coordinates lie in [-1, 1])
    :param raster_dim: the CNN's output width
    :param point_net: False drops the point network (embedding blocks, attention): the features
        are then the raster's ``raster_dim`` and the agent row's ``embed_dim`` (its pose and time
        left, through the point-wise embedding). Needs the raster; a far cheaper forward, since
        there is no FPS, kNN or attention (docs/network.md).
    """

    def __init__(
        self,
        observation_space: gym.spaces.Box,
        arch: str = "Cs256s128h8",
        k: int = 32,
        embed_dim: int = 64,
        block_dims: tuple[int, ...] = (128, 256),
        attn_dim: int = 256,
        n_attn_layers: int = 1,
        fps_ordered: bool = True,
        bf16: bool = False,
        egocentric: bool = False,
        raster_size: int = 0,
        raster_extent: float = 2.0,
        raster_dim: int = 128,
        point_net: bool = True,
    ) -> None:
        if not isinstance(observation_space, gym.spaces.Box) or len(observation_space.shape) != 2:
            raise ValueError(f"observation_space must be a Box (N, C), got {observation_space}")
        spec = ArchSpec.parse(arch)
        n_rows, c_in = observation_space.shape
        if str(observation_space.dtype) != "float32":
            raise ValueError(f"observation_space must be float32 point rows, got dtype {observation_space.dtype}")
        if c_in < 4:
            raise ValueError(f"observations need at least 4 channels (x, y, z, ..., valid), got {c_in}")
        if not isinstance(block_dims, (tuple, list)):
            raise ValueError(f"block_dims must be a tuple of widths, one per block, got {block_dims!r}")
        for name, value in (("egocentric", egocentric), ("fps_ordered", fps_ordered), ("bf16", bf16),
                            ("point_net", point_net)):
            check_bool(name, value)
        for name, value in (("embed_dim", embed_dim), ("attn_dim", attn_dim), ("n_attn_layers", n_attn_layers),
                            *((f"block_dims[{i}]", d) for i, d in enumerate(block_dims))):
            if not isinstance(value, int) or isinstance(value, bool) or value < (0 if name == "n_attn_layers" else 1):
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"k must be >= 1 (a whole number), got {k!r}")
        if spec.blocks and len(block_dims) < len(spec.blocks):
            raise ValueError(f"block_dims {block_dims} needs one width per block of {spec} ({len(spec.blocks)})")
        check_number("raster_size", raster_size, 0, integer=True)
        check_number("raster_dim", raster_dim, 1, integer=True)
        if raster_size:
            check_number("raster_extent", raster_extent, 0, low_open=True)
        elif not point_net:
            raise ValueError("point_net=False needs the raster (raster_size > 0): without either there are no features")
        layout = None
        if raster_size:
            try:
                layout = ObsLayout.of_space(observation_space)
            except ValueError as e:
                raise ValueError(f"raster_size={raster_size} needs an observation of the env's contract: {e}") from None
        points_dim = 2 * attn_dim if point_net else embed_dim
        super().__init__(observation_space, features_dim=points_dim + (raster_dim if raster_size else 0))
        if point_net:
            spec.check_coverage(n_rows, k)
        if egocentric and c_in < HEAD.stop:
            raise ValueError(f"egocentric needs the heading channels (cos, sin at {HEAD.start}, {HEAD.start + 1}); "
                             f"observations have {c_in}")
        self.spec, self.k, self.fps_ordered, self.bf16 = spec, k, fps_ordered, bf16
        self.egocentric, self.point_net = egocentric, point_net
        self.embed = nn.Sequential(nn.Linear(c_in, embed_dim), nn.ReLU(), nn.Linear(embed_dim, embed_dim), nn.ReLU())
        self.neighbour_cache = NeighbourCache()
        if point_net:
            blocks, c = [], embed_dim
            for s, width in zip(spec.blocks, block_dims):
                blocks.append(EmbeddingBlock(c, width, s, k, spec.mode))
                c = width
            self.blocks = nn.ModuleList(blocks)
            self.to_attn = nn.Linear(c, attn_dim) if c != attn_dim else nn.Identity()
            self.attn = nn.ModuleList(OffsetAttention(attn_dim, spec.heads) for _ in range(n_attn_layers))
            self.fuse = nn.Sequential(nn.Linear(2 * attn_dim, attn_dim), nn.ReLU())
        # Built last, so that the point network's initial weights do not depend on the raster.
        self.raster = EgoRaster(layout, raster_size, float(raster_extent), raster_dim) if raster_size else None

    def forward(self, observations: th.Tensor) -> th.Tensor:
        """(B, N, C_in) -> (B, features_dim): 2 * D, plus raster_dim with the raster (raster_dim +
        embed_dim without the point network)"""
        if observations.dim() != 3:
            raise ValueError(f"observations must be (B, N, C), got {tuple(observations.shape)}")
        with th.autocast("cpu", dtype=th.bfloat16, enabled=self.bf16 and observations.device.type == "cpu"):
            feats = self._features(observations)
        return feats.float()

    @staticmethod
    def _trim(obs: th.Tensor) -> tuple[th.Tensor, th.Tensor, tuple]:
        """The rows up to the fullest cloud of the batch, their mask, and the neighbour cache's key."""
        mask = obs[..., -1] > 0.5  # (B, N); validity is the contract's last channel
        # Valid rows come first, so the padding past the fullest cloud of the batch can go:
        # the same result, and early in an episode far less work.
        n_eff = max(int(mask.sum(1).max()), 1)
        obs, mask = obs[:, :n_eff], mask[:, :n_eff].clone()
        mask[:, 0] = True  # the agent row is always there
        # Same tensor, same neighbourhoods: the key for the neighbour cache.
        return obs, mask, (obs.data_ptr(), tuple(obs.shape), obs.stride(), obs._version)

    def _block_key(self, key: tuple, upto: int) -> tuple:
        """The cache key of block ``upto``: the tensor's, and the settings of the blocks so far."""
        return (*key, self.fps_ordered, *((b.mode, b.n_samples, b.k) for b in self.blocks[: upto + 1]))

    def _geometry(self, obs: th.Tensor) -> th.Tensor:
        return _to_agent_frame(obs)[1] if self.egocentric else obs[..., XYZ]

    @property
    def caches_first_groups(self) -> bool:
        """Whether the first block's neighbours can be found once per observation and given back
        (:meth:`first_neighbours`, :meth:`give_first_neighbours`): FPS-ordered rows only."""
        return self.point_net and self.fps_ordered

    def first_neighbours(self, obs: th.Tensor) -> th.Tensor:
        """(B, N, C) -> (B, S, K) long: the first block's neighbour rows, as a forward finds them.

        Rows past a cloud's own centroids (fewer than S points) hold the centroid's own row. A
        replay buffer keeps them per observation, so that updates skip the kNN.
        """
        if not self.caches_first_groups:
            raise ValueError("first_neighbours needs the point network and FPS-ordered rows (fps_ordered=True)")
        obs, mask, _ = self._trim(obs)
        block = self.blocks[0]
        _, _, nb, _ = block.groups(self._geometry(obs), mask, True)
        s = nb.shape[1]
        if s < block.n_samples:
            own = th.arange(s, block.n_samples, device=nb.device)[None, :, None].expand(nb.shape[0], -1, block.k)
            nb = th.cat([nb, own], dim=1)
        return nb

    def give_first_neighbours(self, obs: th.Tensor, nb: th.Tensor) -> None:
        """Put the first block's neighbours ``nb`` (B, S, K) of ``obs`` (from :meth:`first_neighbours`)
        into the active neighbour cache, for the forwards on this same tensor."""
        obs, mask, key = self._trim(obs)
        self.neighbour_cache.put(self._block_key(key, 0), self.blocks[0].prefix_groups(mask, nb.long()))

    def _features(self, obs: th.Tensor) -> th.Tensor:
        if not self.point_net:
            return self._grid_features(obs)
        obs, mask, key = self._trim(obs)
        xyz = obs[..., XYZ]  # (B, N, 3)
        grid = None
        if self.egocentric or self.raster is not None:
            ego_obs, ego = _to_agent_frame(obs)
            if self.raster is not None:
                grid = self.raster(obs, ego, mask)  # (B, raster_dim)
            if self.egocentric:
                obs, xyz = ego_obs, ego
        x = self.embed(obs) * mask[..., None]  # (B, N, C)
        for i, block in enumerate(self.blocks):
            xyz, x, mask = block(xyz, x, mask, self.fps_ordered, self.neighbour_cache, self._block_key(key, i))
        x = self.to_attn(x) * mask[..., None]  # (B, S, D)
        for layer in self.attn:
            x = layer(x, mask)
        pooled = _masked_max(x, mask)  # (B, D)
        x = self.fuse(th.cat([x, pooled[:, None, :].expand_as(x)], dim=-1))  # (B, S, D)
        # The agent's row (row 0, always the first centroid) keeps the pose explicit.
        out = th.cat([_masked_max(x, mask), x[:, 0]], dim=-1)  # (B, 2D)
        return out if grid is None else th.cat([out, grid.to(out.dtype)], dim=-1)  # (B, 2D + raster_dim)

    def _grid_features(self, obs: th.Tensor) -> th.Tensor:
        """Without the point network: the raster beside the agent row's embedding."""
        mask = obs[..., -1] > 0.5
        grid = self.raster(obs, _to_agent_frame(obs)[1], mask)  # (B, raster_dim)
        agent = self.embed(obs[:, 0])  # (B, embed_dim): world pose, heading, time left
        return th.cat([grid, agent.to(grid.dtype)], dim=-1)
