"""A naive reference of the same network, in the common public PointNet++/PCT style.

Written only as the yardstick of benchmarks/learner_update.py: FPS as a Python loop and
cdist + topk recomputed in every forward, grouped features concatenated at full size
(B, S, K, 2C) before the first layer, BatchNorm after each layer, the attention in PCT's conv layout.
"""

from __future__ import annotations

import torch as th
from torch import nn


def loop_fps(xyz: th.Tensor, n: int) -> th.Tensor:
    b, m, _ = xyz.shape
    idx = th.zeros(b, n, dtype=th.long)
    dist = th.full((b, m), 1e10)
    far = th.zeros(b, dtype=th.long)
    ar = th.arange(b)
    for i in range(n):
        idx[:, i] = far
        c = xyz[ar, far][:, None, :]
        dist = th.minimum(dist, ((xyz - c) ** 2).sum(-1))
        far = dist.argmax(-1)
    return idx


def index_points(points: th.Tensor, idx: th.Tensor) -> th.Tensor:
    b = points.shape[0]
    view = [b] + [1] * (idx.dim() - 1)
    batch = th.arange(b).view(view).expand_as(idx)
    return points[batch, idx]


class LocalOp(nn.Module):
    def __init__(self, c_in: int, c_out: int, n: int, k: int) -> None:
        super().__init__()
        self.n, self.k = n, k
        self.conv1 = nn.Conv1d(2 * c_in, c_out, 1, bias=False)
        self.conv2 = nn.Conv1d(c_out, c_out, 1, bias=False)
        self.bn1, self.bn2 = nn.BatchNorm1d(c_out), nn.BatchNorm1d(c_out)

    def forward(self, xyz, feats):
        fps = loop_fps(xyz, self.n)
        new_xyz = index_points(xyz, fps)
        new_f = index_points(feats, fps)
        nb = th.cdist(new_xyz, xyz).topk(self.k, largest=False).indices
        grouped = index_points(feats, nb)
        x = th.cat([grouped - new_f[:, :, None], new_f[:, :, None].expand_as(grouped)], -1)
        b, s, k, c = x.shape
        x = x.permute(0, 1, 3, 2).reshape(b * s, c, k)
        x = th.relu(self.bn1(self.conv1(x)))
        x = th.relu(self.bn2(self.conv2(x)))
        x = x.amax(-1).view(b, s, -1)
        return new_xyz, x


class SALayer(nn.Module):
    """PCT's SA_Layer, split into heads like ours (same math), with BatchNorm."""

    def __init__(self, c: int, heads: int) -> None:
        super().__init__()
        self.h, self.dh = heads, c // heads
        self.qk = nn.Conv1d(c, c, 1, bias=False)
        self.v = nn.Conv1d(c, c, 1)
        self.merge = nn.Conv1d(c, c, 1)
        self.trans = nn.Conv1d(c, c, 1)
        self.bn = nn.BatchNorm1d(c)

    def forward(self, x):  # (B, C, N)
        b, c, n = x.shape
        q = self.qk(x).view(b, self.h, self.dh, n)
        energy = q.transpose(-1, -2) @ q / self.dh**0.5  # (B, H, N, N)
        attn = energy.softmax(-1)
        attn = attn / (1e-9 + attn.sum(2, keepdim=True))
        x_r = self.v(x).view(b, self.h, self.dh, n) @ attn  # (B, H, dh, N)
        x_r = self.merge(x_r.reshape(b, c, n))
        return x + th.relu(self.bn(self.trans(x - x_r)))


class NaivePCT(nn.Module):
    """Cs256s128hX: the same layers as ours, written the common way."""

    def __init__(self, c_in: int = 11, k: int = 32, heads: int = 8, n_actions: int = 6, n_atoms: int = 51) -> None:
        super().__init__()
        self.embed = nn.Sequential(nn.Conv1d(c_in, 64, 1), nn.BatchNorm1d(64), nn.ReLU(),
                                   nn.Conv1d(64, 64, 1), nn.BatchNorm1d(64), nn.ReLU())
        self.b1, self.b2 = LocalOp(64, 128, 256, k), LocalOp(128, 256, 128, k)
        self.sa = SALayer(256, heads)
        self.fuse = nn.Sequential(nn.Conv1d(512, 256, 1), nn.BatchNorm1d(256), nn.ReLU())
        self.value = nn.Sequential(nn.Linear(512, 256), nn.ReLU(), nn.Linear(256, n_atoms))
        self.adv = nn.Sequential(nn.Linear(512, 256), nn.ReLU(), nn.Linear(256, n_actions * n_atoms))
        self.n_actions, self.n_atoms = n_actions, n_atoms

    def forward(self, obs):  # (B, N, C) -> logits (B, A, Z)
        xyz = obs[..., :3].contiguous()
        f = self.embed(obs.permute(0, 2, 1)).permute(0, 2, 1)
        xyz, f = self.b1(xyz, f)
        xyz, f = self.b2(xyz, f)
        x = f.permute(0, 2, 1)
        x = self.sa(x)
        pooled = x.amax(-1, keepdim=True)
        x = self.fuse(th.cat([x, pooled.expand_as(x)], 1))
        feats = th.cat([x.amax(-1), x[:, :, 0]], -1)
        v = self.value(feats)[:, None]
        a = self.adv(feats).view(-1, self.n_actions, self.n_atoms)
        return v + a - a.mean(1, keepdim=True)
