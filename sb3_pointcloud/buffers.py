"""Replay for the point-cloud agents: n-step, prioritized, compact, with a side store.

One buffer, ``PointCloudReplayBuffer``, does what SB3's buffers cannot do together:

- **n-step returns** computed at sampling time, the episode's end and the write head cut into
  account. The env index of each sample is chosen with the sample (so a priority can belong
  to it), not redrawn inside ``_get_samples``.
- **Prioritized replay** (Schaul et al. 2016) on a sum tree, optional: a slot is drawn with
  probability p_i^alpha / sum p^alpha, new transitions get the largest priority so far, and
  the importance weights (N P(i))^-beta are divided by the batch's largest. ``beta`` is
  annealed by the algorithm through :meth:`set_progress`.
- **Compact observations**: the env's layout (see ``envs.search_coverage``) is stored as
  int16 coordinates, a uint8 class code per row, and the agent row's heading, about 3.6 KB
  per observation instead of 22.6 KB of float32 (7.2 KB per transition with next_obs).
  Decoding is exact to 1/32767 in the coordinates.
- **A side store of illegal transitions**, (obs, illegal action, collision reward, obs,
  done = 1). They never enter the main ring, so they cannot cut an n-step return: a real
  transition's look-ahead would otherwise hit the injected done (measured: 0.1 with done = 1
  instead of 2.71 bootstrapped). Batches mix them in proportionally to the counts: the
  number of side samples in a batch of B is Binomial(B, n_side / (n_side + n_main)). Side
  samples get weight 1 and are not prioritized. ``side_fraction`` fixes the share instead
  (Rainbow's default is 0: see :mod:`sb3_pointcloud.algorithms.rainbow`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

# The env's observation channels (kept here so the agent needs nothing from envs/).
_XYZ, _HEAD, _ONEHOT, _VALID = slice(0, 3), slice(3, 5), slice(5, 10), 10
_N_CHANNELS = 11
_Q = 32767.0


class Samples(NamedTuple):
    """SB3's ReplayBufferSamples fields, plus importance weights and tree indices."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None = None
    weights: th.Tensor | None = None  # (B, 1), all ones without PER
    indices: np.ndarray | None = None  # (B,) flat slots, -1 for side-store samples


class ObsCodec:
    """Lossless-enough packing of the (1 + max_points, 11) point-cloud observation."""

    def __init__(self, observation_space: spaces.Box) -> None:
        shape = observation_space.shape
        if len(shape) != 2 or shape[1] != _N_CHANNELS:
            raise ValueError(
                f"compress=True needs the SearchCoverage layout (N, {_N_CHANNELS}), got observation shape {shape}; "
                "pass compress=False for other observations"
            )
        self.rows = shape[0]

    def empty(self, lead: tuple[int, ...]) -> dict[str, np.ndarray]:
        return {
            "xyz": np.zeros((*lead, self.rows, 3), dtype=np.int16),
            "code": np.zeros((*lead, self.rows), dtype=np.uint8),
            "head": np.zeros((*lead, 2), dtype=np.int16),
        }

    @staticmethod
    def encode(obs: np.ndarray) -> dict[str, np.ndarray]:
        """(..., N, 11) float -> packed arrays; code 0 = padding, 1 + class index otherwise."""
        valid = obs[..., _VALID] > 0.5
        code = np.where(valid, 1 + obs[..., _ONEHOT].argmax(-1), 0).astype(np.uint8)
        return {
            "xyz": np.round(np.clip(obs[..., _XYZ], -1, 1) * _Q).astype(np.int16),
            "code": code,
            "head": np.round(np.clip(obs[..., 0, _HEAD], -1, 1) * _Q).astype(np.int16),
        }

    def decode(self, packed: dict[str, np.ndarray]) -> np.ndarray:
        code = packed["code"]
        out = np.zeros((*code.shape, _N_CHANNELS), dtype=np.float32)
        valid = code > 0
        out[..., _XYZ] = packed["xyz"].astype(np.float32) / _Q
        out[..., 0, _HEAD] = packed["head"].astype(np.float32) / _Q
        onehot = np.eye(5, dtype=np.float32)[np.maximum(code.astype(np.int64) - 1, 0)]
        out[..., _ONEHOT] = onehot * valid[..., None]
        out[..., _VALID] = valid
        return out


class SumTree:
    """Sums over a power-of-two tree of priorities, for proportional sampling in O(log n)."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.size = 1 << max(int(np.ceil(np.log2(max(capacity, 1)))), 0)
        self.tree = np.zeros(2 * self.size, dtype=np.float64)

    def set(self, idx: np.ndarray, values: np.ndarray) -> None:
        idx = np.asarray(idx, dtype=np.int64)
        pos = idx + self.size
        self.tree[pos] = values
        pos = np.unique(pos // 2)
        while len(pos) and pos[0] >= 1:
            self.tree[pos] = self.tree[2 * pos] + self.tree[2 * pos + 1]
            if pos[0] == 1:
                break
            pos = np.unique(pos // 2)

    def get(self, idx: np.ndarray) -> np.ndarray:
        return self.tree[np.asarray(idx) + self.size]

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def find(self, mass: np.ndarray) -> np.ndarray:
        """Leaf indices whose prefix-sum interval holds each ``mass`` (vectorized descent)."""
        pos = np.ones(len(mass), dtype=np.int64)
        mass = np.array(mass, dtype=np.float64)
        while pos[0] < self.size:
            left = self.tree[2 * pos]
            go_right = mass >= left
            mass = np.where(go_right, mass - left, mass)
            pos = 2 * pos + go_right
        return np.minimum(pos - self.size, self.capacity - 1)


class PointCloudReplayBuffer(ReplayBuffer):
    """n-step + optional PER + compact storage + side store (see the module docstring).

    :param n_steps: n of the n-step return (1 = plain TD)
    :param gamma: discount for the n-step return
    :param prioritized: use prioritized replay
    :param alpha: priority exponent; ``beta``, ``beta_final``: importance-weight exponent,
        annealed linearly with training progress
    :param compress: pack observations (needs the SearchCoverage layout)
    :param side_store_size: capacity of the illegal-transition store (default: buffer_size // 4)
    :param side_fraction: expected share of side-store samples per batch; None (default):
        proportional to the counts. Measured: proportional mixing stops C51 (Rainbow) from
        learning on the tiny test config (45 vs random 107); with ``side_fraction=0`` it reaches
        180, which is Rainbow's default
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        n_steps: int = 3,
        gamma: float = 0.99,
        prioritized: bool = False,
        alpha: float = 0.5,
        beta: float = 0.4,
        beta_final: float = 1.0,
        priority_eps: float = 1e-6,
        compress: bool = True,
        side_store_size: int | None = None,
        side_fraction: float | None = None,
    ) -> None:
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
        if optimize_memory_usage:
            raise ValueError("optimize_memory_usage is not supported: compress=True already packs observations")
        if not isinstance(action_space, spaces.Discrete):
            raise ValueError(f"PointCloudReplayBuffer needs a Discrete action space, got {action_space}")
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps}")
        if side_fraction is not None and not 0.0 <= side_fraction <= 1.0:
            raise ValueError(f"side_fraction must be None or lie in [0, 1], got {side_fraction}")
        self.side_fraction = side_fraction
        if not 0.0 <= alpha <= 1.0 or not 0.0 <= beta <= 1.0:
            raise ValueError(f"alpha and beta must lie in [0, 1], got alpha={alpha}, beta={beta}")
        self.buffer_size = max(buffer_size // n_envs, 1)
        self.optimize_memory_usage = False
        self.handle_timeout_termination = handle_timeout_termination
        self.n_steps, self.gamma = int(n_steps), float(gamma)
        self.prioritized, self.alpha, self.beta0, self.beta_final = prioritized, alpha, beta, beta_final
        self.beta, self.priority_eps = beta, priority_eps
        self.codec = ObsCodec(observation_space) if compress else None
        lead = (self.buffer_size, n_envs)
        self.observations = self._alloc(lead)
        self.next_observations = self._alloc(lead)
        self.actions = np.zeros(lead, dtype=np.int64)
        self.rewards = np.zeros(lead, dtype=np.float32)
        self.dones = np.zeros(lead, dtype=np.float32)
        self.timeouts = np.zeros(lead, dtype=np.float32)
        if prioritized:
            self.tree = SumTree(self.buffer_size * n_envs)
            self.max_priority = 1.0
        side = side_store_size if side_store_size is not None else max(self.buffer_size // 4, 1)
        self.side_size = int(side)
        self.side_obs = self._alloc((self.side_size,))
        self.side_actions = np.zeros(self.side_size, dtype=np.int64)
        self.side_rewards = np.zeros(self.side_size, dtype=np.float32)
        self.side_pos, self.side_full = 0, False

    # ------------------------------------------------------------------------- storage
    def _alloc(self, lead: tuple[int, ...]):
        if self.codec is not None:
            return self.codec.empty(lead)
        return np.zeros((*lead, *self.obs_shape), dtype=self.observation_space.dtype)

    def _put(self, store, idx, obs: np.ndarray) -> None:
        if self.codec is None:
            store[idx] = obs
        else:
            for k, v in self.codec.encode(obs).items():
                store[k][idx] = v

    def _take(self, store, idx) -> np.ndarray:
        if self.codec is None:
            return store[idx]
        return self.codec.decode({k: v[idx] for k, v in store.items()})

    def nbytes_per_transition(self) -> float:
        """Bytes of storage per stored transition (main ring), obs and next_obs included."""
        arrays = [self.actions, self.rewards, self.dones, self.timeouts]
        for store in (self.observations, self.next_observations):
            arrays += list(store.values()) if isinstance(store, dict) else [store]
        return sum(a.nbytes for a in arrays) / (self.buffer_size * self.n_envs)

    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:
        obs = np.asarray(obs).reshape((self.n_envs, *self.obs_shape))
        next_obs = np.asarray(next_obs).reshape((self.n_envs, *self.obs_shape))
        self._put(self.observations, self.pos, obs)
        self._put(self.next_observations, self.pos, next_obs)
        self.actions[self.pos] = np.asarray(action).reshape(self.n_envs)
        self.rewards[self.pos] = np.asarray(reward).reshape(self.n_envs)
        self.dones[self.pos] = np.asarray(done).reshape(self.n_envs)
        if self.handle_timeout_termination:
            self.timeouts[self.pos] = np.array([info.get("TimeLimit.truncated", False) for info in infos])
        if self.prioritized:
            slots = self.pos * self.n_envs + np.arange(self.n_envs)
            self.tree.set(slots, np.full(self.n_envs, self.max_priority**self.alpha))
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    def add_illegal(self, obs: np.ndarray, action: int, reward: float) -> None:
        """Store (obs, illegal action, reward, next_obs = obs, done = 1) in the side store."""
        self._put(self.side_obs, self.side_pos, np.asarray(obs).reshape(self.obs_shape))
        self.side_actions[self.side_pos] = int(action)
        self.side_rewards[self.side_pos] = float(reward)
        self.side_pos += 1
        if self.side_pos == self.side_size:
            self.side_full, self.side_pos = True, 0

    def side_count(self) -> int:
        return self.side_size if self.side_full else self.side_pos

    def reset(self) -> None:
        super().reset()
        self.side_pos, self.side_full = 0, False

    def set_progress(self, progress: float) -> None:
        """Anneal beta linearly from ``beta`` to ``beta_final`` as progress goes 0 -> 1."""
        self.beta = self.beta0 + (self.beta_final - self.beta0) * float(np.clip(progress, 0.0, 1.0))

    # ------------------------------------------------------------------------- sampling
    def sample(self, batch_size: int, env: VecNormalize | None = None) -> Samples:
        n_main = self.size() * self.n_envs
        n_side = self.side_count()
        if n_main == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        share = n_side / (n_side + n_main) if self.side_fraction is None else self.side_fraction
        k_side = np.random.binomial(batch_size, share) if n_side else 0
        k_main = batch_size - k_side
        slots, weights = self._draw(k_main)
        main = self._get_samples_at(slots // self.n_envs, slots % self.n_envs, env)
        parts = [main + (weights,)]
        if k_side:
            parts.append(self._side_samples(np.random.randint(0, n_side, size=k_side), env))
        cat = [np.concatenate([p[i] for p in parts]) for i in range(7)]
        indices = np.concatenate([slots, np.full(k_side, -1, dtype=np.int64)])
        t = self.to_torch
        return Samples(t(cat[0]), t(cat[1][:, None]), t(cat[2]), t(cat[3][:, None]), t(cat[4][:, None]),
                       t(cat[5][:, None]), t(cat[6][:, None]), indices)

    def _draw(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Flat slots (k,) and importance weights (k,)."""
        n_main = self.size() * self.n_envs
        if k == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float32)
        if not self.prioritized:
            upper = self.buffer_size if self.full else self.pos
            rows = np.random.randint(0, upper, size=k)
            return rows * self.n_envs + np.random.randint(0, self.n_envs, size=k), np.ones(k, dtype=np.float32)
        total = self.tree.total
        # Stratified: one draw in each of k equal slices of the total mass (kept below the
        # total, so rounding never walks into an empty leaf).
        mass = np.minimum((np.arange(k) + np.random.random(k)) * (total / k), np.nextafter(total, 0.0))
        slots = self.tree.find(mass)
        p = self.tree.get(slots) / total
        w = (n_main * p) ** (-self.beta)
        return slots, (w / w.max()).astype(np.float32)

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        """Set each sampled slot's priority to |td error| + eps (side samples, index -1, skipped)."""
        if not self.prioritized:
            return
        keep = indices >= 0
        pr = np.abs(np.asarray(td_errors, dtype=np.float64)[keep]) + self.priority_eps
        if len(pr):
            self.tree.set(indices[keep], pr**self.alpha)
            self.max_priority = max(self.max_priority, float(pr.max()))

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None):
        env_inds = np.random.randint(0, self.n_envs, size=len(batch_inds))
        obs, act, nxt, done, ret, disc = self._get_samples_at(batch_inds, env_inds, env)
        t = self.to_torch
        return Samples(t(obs), t(act[:, None]), t(nxt), t(done[:, None]), t(ret[:, None]), t(disc[:, None]))

    def _get_samples_at(self, rows: np.ndarray, envs: np.ndarray, env: VecNormalize | None):
        """n-step transitions starting at (rows, envs): obs, action, next_obs, done, return, discount."""
        n = self.n_steps
        newest = (self.pos - 1) % self.buffer_size
        offs = np.arange(n)[None, :]
        idx = (rows[:, None] + offs) % self.buffer_size  # (B, n)
        e = envs[:, None]
        done = self.dones[idx, e] > 0.5
        timeout = self.timeouts[idx, e] > 0.5
        # A look-ahead stops at a done, a timeout, or the newest transition (past it lies old data).
        stop = done | timeout | (idx == newest)
        stop[:, -1] = True
        last = stop.argmax(axis=1)  # (B,) offset of the last step used
        used = offs <= last[:, None]  # (B, n)
        rewards = self._normalize_reward(self.rewards[idx, e], env)
        ret = (rewards * (self.gamma**offs) * used).sum(axis=1).astype(np.float32)
        end = idx[np.arange(len(rows)), last]
        final_done = (self.dones[end, envs] * (1.0 - self.timeouts[end, envs])).astype(np.float32)
        disc = (self.gamma ** (last + 1)).astype(np.float32)
        obs = self._normalize_obs(self._take(self.observations, (rows, envs)), env)
        nxt = self._normalize_obs(self._take(self.next_observations, (end, envs)), env)
        return obs, self.actions[rows, envs], nxt, final_done, ret, disc

    def _side_samples(self, idx: np.ndarray, env: VecNormalize | None):
        obs = self._normalize_obs(self._take(self.side_obs, idx), env)
        k = len(idx)
        rewards = self._normalize_reward(self.side_rewards[idx], env).astype(np.float32)
        return (obs, self.side_actions[idx], obs, np.ones(k, np.float32), rewards,
                np.full(k, self.gamma, np.float32), np.ones(k, np.float32))
