"""Replay for the point-cloud agents, composed of parts that each do one job.

- :class:`ObsStore`: the observations, plain or packed by :class:`ObsCodec` (int16
  coordinates and scalars, a uint8 class code per row: about a sixth of float32; the bytes are
  in ``docs/results.md``). The codec reads the layout from :mod:`search_coverage_envs.contract`, so it follows
  the env's optional channels.
- :func:`n_step_returns`: n-step returns computed at sampling time, cut at a done, a timeout
  and the write head.
- :class:`PrioritizedSampler`: proportional prioritized replay (Schaul et al. 2016) on a
  :class:`SumTree`, with stratified draws and the β schedule.
- :class:`SideStore`: the illegal transitions, (obs, illegal action, collision reward, obs,
  done = 1). They never enter the main ring, so they cannot cut an n-step return: a real
  transition's look-ahead would otherwise hit the injected done.

:class:`PointCloudReplayBuffer` puts them together behind SB3's ``ReplayBuffer`` interface. It
also keeps the next observation's action mask with every transition (bit-packed, one byte for
up to 8 actions), read from ``info["action_mask"]``, so that TD targets can bootstrap from
legal actions only. Batches are :class:`Samples`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from search_coverage_envs.contract import ACTION_MASK_KEY, ObsLayout

from .checks import check_bool, check_number

_Q = 32767.0
GAIN_LABELS = (None, "reward", "peek")


@dataclass
class Samples:
    """SB3's ReplayBufferSamples fields, plus what n-step, PER and masked targets need.

    :param discounts: (B, 1) gamma ** (steps until the bootstrap)
    :param weights: (B, 1) importance weights, all ones without PER
    :param indices: (B,) flat slots of the main ring, -1 for side-store samples
    :param next_action_masks: (B, A) bool, the legal actions at ``next_observations``
    :param gains: (B, A) the one-step reward of each action at ``observations``, NaN where no
        label is known (only with the buffer's ``gain_labels``)
    :param neighbours, next_neighbours: (B, S, K) the first embedding block's neighbour rows of
        ``observations`` / ``next_observations``, kept by the buffer (only with its
        ``neighbour_fn``, and with no side-store sample in the batch)
    """

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None = None
    weights: th.Tensor | None = None
    indices: np.ndarray | None = None
    next_action_masks: th.Tensor | None = None
    gains: th.Tensor | None = None
    neighbours: th.Tensor | None = None
    next_neighbours: th.Tensor | None = None


# ----------------------------------------------------------------------------- observations
class ObsCodec:
    """Packing of a point-cloud observation (N, C) of the :class:`search_coverage_envs.contract.ObsLayout`.

    xyz and the continuous channels go to int16 (exact to 1/32767), the one-hot class and the
    validity to one uint8 code per row (0 = padding, 1 + the one-hot index otherwise).
    """

    def __init__(self, observation_space: spaces.Box) -> None:
        shape = observation_space.shape
        try:
            self.layout = ObsLayout.of_space(observation_space)
        except ValueError as err:
            raise ValueError(
                f"compress=True needs the SearchCoverage layout (N, C) of search_coverage_envs.contract, got observation shape "
                f"{shape} ({err}); pass compress=False for other observations"
            ) from None
        self.rows, self.n_channels = shape
        lay = self.layout
        self._agent = list(lay.agent_scalars)
        self._row = list(lay.row_scalars)
        self._onehot = lay.onehot
        self._eye = np.eye(self._onehot.stop - self._onehot.start, dtype=np.float32)

    def empty(self, lead: tuple[int, ...]) -> dict[str, np.ndarray]:
        out = {
            "xyz": np.zeros((*lead, self.rows, 3), dtype=np.int16),
            "code": np.zeros((*lead, self.rows), dtype=np.uint8),
            "agent": np.zeros((*lead, len(self._agent)), dtype=np.int16),
        }
        if self._row:
            out["row"] = np.zeros((*lead, self.rows, len(self._row)), dtype=np.int16)
        return out

    def encode(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """(..., N, C) float -> packed arrays."""
        lay = self.layout
        valid = obs[..., lay.valid] > 0.5
        code = np.where(valid, 1 + obs[..., self._onehot].argmax(-1), 0).astype(np.uint8)
        out = {
            "xyz": _quantise(obs[..., lay.xyz]),
            "code": code,
            "agent": _quantise(obs[..., 0, self._agent]),
        }
        if self._row:
            out["row"] = _quantise(obs[..., self._row])
        return out

    def decode(self, packed: dict[str, np.ndarray], out: np.ndarray | None = None) -> np.ndarray:
        """Packed arrays -> (..., N, C) float32 (into ``out`` when given)."""
        lay = self.layout
        code = packed["code"]
        if out is None:
            out = np.zeros((*code.shape, self.n_channels), dtype=np.float32)
        else:
            out[...] = 0.0
        valid = code > 0
        out[..., lay.xyz] = packed["xyz"].astype(np.float32) / _Q
        out[..., 0, self._agent] = packed["agent"].astype(np.float32) / _Q
        if self._row:
            out[..., self._row] = packed["row"].astype(np.float32) / _Q
        out[..., self._onehot] = self._eye[np.maximum(code.astype(np.int64) - 1, 0)] * valid[..., None]
        out[..., lay.valid] = valid
        return out


def _quantise(x: np.ndarray) -> np.ndarray:
    return np.round(np.clip(x, -1, 1) * _Q).astype(np.int16)


def is_point_cloud_space(space: spaces.Space) -> bool:
    """Whether ``space`` is one of the contract's point-cloud observations (float32 Box in
    [-1, 1] of shape (N, C) with a layout's channel count): what the codec packs."""
    if not isinstance(space, spaces.Box) or space.dtype != np.float32 or len(space.shape) != 2:
        return False
    try:
        ObsLayout.of_space(space)
    except ValueError:
        return False
    return bool(np.all(space.low == -1.0) and np.all(space.high == 1.0))


class ObsStore:
    """Observations at slots of a ring with leading shape ``lead``: packed, plain, or (for a
    ``Dict`` space) one plain array per key."""

    def __init__(self, observation_space: spaces.Space, lead: tuple[int, ...], compress: bool) -> None:
        self.space = observation_space
        self.codec = ObsCodec(observation_space) if compress else None
        if self.codec is not None:
            self.data: Any = self.codec.empty(lead)
        elif isinstance(observation_space, spaces.Dict):
            self.data = {k: np.zeros((*lead, *sub.shape), dtype=sub.dtype) for k, sub in observation_space.spaces.items()}
        else:
            self.data = np.zeros((*lead, *observation_space.shape), dtype=observation_space.dtype)

    def reshape(self, obs, lead: tuple[int, ...]):
        """``obs`` with the leading shape ``lead`` (per key for a Dict space)."""
        if isinstance(self.space, spaces.Dict):
            return {k: np.asarray(obs[k]).reshape((*lead, *sub.shape)) for k, sub in self.space.spaces.items()}
        return np.asarray(obs).reshape((*lead, *self.space.shape))

    def put(self, idx, obs) -> None:
        if self.codec is not None:
            for k, v in self.codec.encode(obs).items():
                self.data[k][idx] = v
        elif isinstance(self.data, dict):
            for k, v in self.data.items():
                v[idx] = obs[k]
        else:
            self.data[idx] = obs

    def take(self, idx):
        if self.codec is not None:
            return self.codec.decode({k: v[idx] for k, v in self.data.items()})
        if isinstance(self.data, dict):
            return {k: v[idx] for k, v in self.data.items()}
        return self.data[idx]

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.data.values()) if isinstance(self.data, dict) else self.data.nbytes


def _cat(parts: list):
    """Concatenate arrays, or dicts of arrays key by key."""
    if isinstance(parts[0], dict):
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return np.concatenate(parts)


# ----------------------------------------------------------------------------- n-step
def n_step_returns(rewards: np.ndarray, dones: np.ndarray, timeouts: np.ndarray, rows: np.ndarray,
                   envs: np.ndarray, newest: int, n: int, gamma: float, reward_fn=None):
    """n-step returns of the transitions starting at (rows, envs) of a ring (T, n_envs).

    A look-ahead stops at a done, a timeout, or the ring's ``newest`` row (past it lies old
    data). A timeout is not a terminal: its transition bootstraps.

    :return: the row of the bootstrap transition (B,), the return (B,), whether the end is a
        true terminal (B,) and the discount gamma ** steps (B,)
    """
    size = rewards.shape[0]
    offs = np.arange(n)[None, :]
    idx = (rows[:, None] + offs) % size  # (B, n)
    e = envs[:, None]
    stop = (dones[idx, e] > 0.5) | (timeouts[idx, e] > 0.5) | (idx == newest)
    stop[:, -1] = True
    last = stop.argmax(axis=1)  # (B,) offset of the last step used
    used = offs <= last[:, None]  # (B, n)
    r = rewards[idx, e] if reward_fn is None else reward_fn(rewards[idx, e])
    ret = (r * (gamma**offs) * used).sum(axis=1).astype(np.float32)
    end = idx[np.arange(len(rows)), last]
    final_done = (dones[end, envs] * (1.0 - timeouts[end, envs])).astype(np.float32)
    return end, ret, final_done, (gamma ** (last + 1)).astype(np.float32)


# ----------------------------------------------------------------------------- PER
class SumTree:
    """Sums over a power-of-two tree of priorities, for proportional sampling in O(log n)."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.size = 1 << max(int(np.ceil(np.log2(max(capacity, 1)))), 0)
        self.tree = np.zeros(2 * self.size, dtype=np.float64)

    def set(self, idx: np.ndarray, values: np.ndarray) -> None:
        pos = np.asarray(idx, dtype=np.int64) + self.size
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


class PrioritizedSampler:
    """Slot i drawn with probability p_i^alpha / sum p^alpha; new slots get the largest priority
    so far; importance weights (N P(i))^-beta divided by the batch's largest, beta annealed.

    :param capacity: slots of the ring it samples
    :param alpha: the priority exponent
    :param beta: the importance-weight exponent at the start
    :param beta_final: the exponent at the end of training (annealed linearly)
    :param eps: added to each |TD error|
    """

    def __init__(self, capacity: int, alpha: float = 0.5, beta: float = 0.4, beta_final: float = 1.0,
                 eps: float = 1e-6) -> None:
        if not 0.0 <= alpha <= 1.0 or not 0.0 <= beta <= 1.0:
            raise ValueError(f"alpha and beta must lie in [0, 1], got alpha={alpha}, beta={beta}")
        self.tree = SumTree(capacity)
        self.alpha, self.beta0, self.beta_final, self.beta, self.eps = alpha, beta, beta_final, beta, eps
        self.max_priority = 1.0

    def add(self, slots: np.ndarray) -> None:
        self.tree.set(slots, np.full(len(slots), self.max_priority**self.alpha))

    def set_progress(self, progress: float) -> None:
        self.beta = self.beta0 + (self.beta_final - self.beta0) * float(np.clip(progress, 0.0, 1.0))

    def draw(self, k: int, n_filled: int) -> tuple[np.ndarray, np.ndarray]:
        """Flat slots (k,) and importance weights (k,)."""
        total = self.tree.total
        # Stratified: one draw in each of k equal slices of the mass (kept below the total, so
        # rounding never walks into an empty leaf).
        mass = np.minimum((np.arange(k) + np.random.random(k)) * (total / k), np.nextafter(total, 0.0))
        slots = self.tree.find(mass)
        w = (n_filled * self.tree.get(slots) / total) ** (-self.beta)
        return slots, (w / w.max()).astype(np.float32)

    def update(self, slots: np.ndarray, td_errors: np.ndarray) -> None:
        pr = np.abs(np.asarray(td_errors, dtype=np.float64)) + self.eps
        if len(pr):
            self.tree.set(slots, pr**self.alpha)
            self.max_priority = max(self.max_priority, float(pr.max()))


# ----------------------------------------------------------------------------- side store
class SideStore:
    """A ring of illegal transitions (obs, action, reward); next_obs = obs and done = 1."""

    def __init__(self, size: int, observation_space: spaces.Space, compress: bool) -> None:
        self.size = int(size)
        self.obs = ObsStore(observation_space, (self.size,), compress)
        self.actions = np.zeros(self.size, dtype=np.int64)
        self.rewards = np.zeros(self.size, dtype=np.float32)
        self.pos, self.full = 0, False

    def add(self, obs: np.ndarray, action: int, reward: float) -> None:
        self.obs.put(self.pos, obs)
        self.actions[self.pos], self.rewards[self.pos] = int(action), float(reward)
        self.pos += 1
        if self.pos == self.size:
            self.full, self.pos = True, 0

    def count(self) -> int:
        return self.size if self.full else self.pos

    def clear(self) -> None:
        self.pos, self.full = 0, False


# ----------------------------------------------------------------------------- the buffer
class PointCloudReplayBuffer(ReplayBuffer):
    """n-step + optional PER + compact storage + side store + next-action masks.

    :param n_steps: n of the n-step return (1 = plain TD)
    :param gamma: discount for the n-step return
    :param prioritized: use prioritized replay
    :param alpha: priority exponent; ``beta``, ``beta_final``: importance-weight exponent,
        annealed linearly with training progress
    :param compress: pack observations (needs the SearchCoverage layout of search_coverage_envs.contract);
        ``"auto"`` (default): pack exactly the contract's point-cloud layouts, store others plain
    :param side_store_size: capacity of the illegal-transition store (default: buffer_size // 4)
    :param side_fraction: expected share of side-store samples per batch; None (default):
        proportional to the counts, Binomial(B, n_side / (n_side + n_main)). Rainbow sets 0
        (see :mod:`sb3_pointcloud.algorithms.rainbow`)
    :param gain_labels: labels for an auxiliary gain head, sampled as ``Samples.gains``: None
        (default, no labels); ``"reward"``: the reward of the action taken (every transition has
        it; the other actions are NaN); ``"peek"``: the one-step reward of every action, staged by
        the algorithm with :meth:`stage_gains` before each ``add`` (simulator-only labels)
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
        compress: bool | str = "auto",
        side_store_size: int | None = None,
        side_fraction: float | None = None,
        gain_labels: str | None = None,
    ) -> None:
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device, n_envs=n_envs)
        if optimize_memory_usage:
            raise ValueError("optimize_memory_usage is not supported: compress=True already packs observations")
        if not isinstance(action_space, spaces.Discrete):
            raise ValueError(f"PointCloudReplayBuffer needs a Discrete action space, got {action_space}")
        check_number("n_steps", n_steps, 1, integer=True)
        check_number("buffer_size", buffer_size, 1, integer=True)
        check_number("gamma", gamma, 0.0, 1.0)
        check_bool("prioritized", prioritized)
        check_number("alpha", alpha, 0.0)
        check_number("beta", beta, 0.0, 1.0)
        check_number("beta_final", beta_final, 0.0, 1.0)
        check_number("priority_eps", priority_eps, 0.0, low_open=True)
        check_number("side_store_size", side_store_size, 1, integer=True, allow_none=True)
        check_bool("handle_timeout_termination", handle_timeout_termination)
        if side_fraction is not None and not 0.0 <= side_fraction <= 1.0:
            raise ValueError(f"side_fraction must be None or lie in [0, 1], got {side_fraction}")
        if gain_labels not in GAIN_LABELS:
            raise ValueError(f"gain_labels must be one of {GAIN_LABELS}, got {gain_labels!r}")
        self.side_fraction, self.gain_labels = side_fraction, gain_labels
        self.buffer_size = max(buffer_size // n_envs, 1)
        self.optimize_memory_usage = False
        self.handle_timeout_termination = handle_timeout_termination
        self.n_steps, self.gamma = int(n_steps), float(gamma)
        self.n_actions = int(action_space.n)
        if compress == "auto":
            compress = is_point_cloud_space(observation_space)
        elif not isinstance(compress, bool):
            raise ValueError(f"compress must be True, False or 'auto', got {compress!r}")
        self.compress = compress
        lead = (self.buffer_size, n_envs)
        self.observations = ObsStore(observation_space, lead, compress)
        self.next_observations = ObsStore(observation_space, lead, compress)
        self.actions = np.zeros(lead, dtype=np.int64)
        self.rewards = np.zeros(lead, dtype=np.float32)
        self.dones = np.zeros(lead, dtype=np.float32)
        self.timeouts = np.zeros(lead, dtype=np.float32)
        self.next_masks = np.zeros((*lead, (self.n_actions + 7) // 8), dtype=np.uint8)  # bit-packed
        self.prioritized = bool(prioritized)
        self.per = PrioritizedSampler(self.buffer_size * n_envs, alpha, beta, beta_final, priority_eps) \
            if prioritized else None
        side = side_store_size if side_store_size is not None else max(self.buffer_size // 4, 1)
        self.side = SideStore(side, observation_space, compress)
        # "peek" labels: (T, n_envs, A), NaN until staged; the next add() takes the staged row.
        self.gains = np.full((*lead, self.n_actions), np.nan, dtype=np.float32) if gain_labels == "peek" else None
        self._staged_gains: np.ndarray | None = None
        # The first block's neighbours of each stored observation (set_neighbour_fn): found the
        # first time it is sampled, in one batch, and kept for the ~8 more updates that sample it.
        self.neighbour_fn = None
        self.obs_neighbours = self.next_neighbours = self.obs_known = self.next_known = None

    def set_neighbour_fn(self, fn) -> None:
        """``fn(observations (n, N, C) float32) -> (n, S, K) int`` or None: the neighbour rows of
        observations (the policy's ``first_neighbours``), found for each stored observation when
        it is first sampled, kept with it, and sampled as ``Samples.neighbours`` /
        ``next_neighbours``. Not pickled: a loaded buffer gets it again from its model."""
        if fn is not None and not callable(fn):
            raise TypeError(f"neighbour_fn must be callable or None, got {type(fn).__name__}")
        self.neighbour_fn = fn

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["neighbour_fn"] = None  # a closure over the policy: the model sets it again
        return state

    def __setstate__(self, state: dict) -> None:
        # A buffer pickled before the neighbours were kept has none of them.
        state = {"neighbour_fn": None, "obs_neighbours": None, "next_neighbours": None, "obs_known": None,
                 "next_known": None, **state}
        self.__dict__.update(state)

    def _neighbours(self, which: str, rows: np.ndarray, envs: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """The kept neighbours of ``obs`` (the decoded rows at (rows, envs) of ``which``), those not
        yet known found now, in one call."""
        store, known = getattr(self, f"{which}_neighbours"), getattr(self, f"{which}_known")
        missing = np.flatnonzero(~known[rows, envs]) if known is not None else np.arange(len(rows))
        if len(missing):
            found = np.asarray(self.neighbour_fn(obs[missing]))
            if found.ndim != 3 or found.shape[0] != len(missing) or found.max(initial=0) > np.iinfo(np.int16).max:
                raise ValueError(f"neighbour_fn must return ({len(missing)}, S, K) rows below 32768, "
                                 f"got shape {found.shape}")
            if store is None or store.shape[2:] != found.shape[1:]:
                lead = (self.buffer_size, self.n_envs)
                store, known = np.zeros((*lead, *found.shape[1:]), dtype=np.int16), np.zeros(lead, dtype=bool)
                setattr(self, f"{which}_neighbours", store)
                setattr(self, f"{which}_known", known)
            store[rows[missing], envs[missing]] = found
            known[rows[missing], envs[missing]] = True
        return store[rows, envs]

    @property
    def beta(self) -> float | None:
        return self.per.beta if self.per is not None else None

    def nbytes_per_transition(self) -> float:
        """Bytes of storage per stored transition (main ring), obs, next_obs and mask included."""
        arrays = [self.actions, self.rewards, self.dones, self.timeouts, self.next_masks]
        arrays += [a for a in (self.obs_neighbours, self.next_neighbours, self.obs_known, self.next_known)
                   if a is not None]
        total = sum(a.nbytes for a in arrays) + self.observations.nbytes + self.next_observations.nbytes
        return total / (self.buffer_size * self.n_envs)

    # ------------------------------------------------------------------------- adding
    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:
        self.observations.put(self.pos, self.observations.reshape(obs, (self.n_envs,)))
        self.next_observations.put(self.pos, self.next_observations.reshape(next_obs, (self.n_envs,)))
        self.actions[self.pos] = np.asarray(action).reshape(self.n_envs)
        self.rewards[self.pos] = np.asarray(reward).reshape(self.n_envs)
        self.dones[self.pos] = np.asarray(done).reshape(self.n_envs)
        if self.handle_timeout_termination:
            self.timeouts[self.pos] = np.array([info.get("TimeLimit.truncated", False) for info in infos])
        # The info of a step belongs to the observation it returned (for a done, the terminal
        # one, which SB3 stores as next_obs); without a mask every action counts as legal.
        masks = np.ones((self.n_envs, self.n_actions), dtype=bool)
        for i, info in enumerate(infos):
            if ACTION_MASK_KEY in info:
                masks[i] = np.asarray(info[ACTION_MASK_KEY]).reshape(self.n_actions) > 0
        self.next_masks[self.pos] = np.packbits(masks, axis=-1)
        if self.gains is not None:
            staged = self._staged_gains
            self.gains[self.pos] = np.nan if staged is None else staged
            self._staged_gains = None
        for known in (self.obs_known, self.next_known):
            if known is not None:
                known[self.pos] = False  # new observations: their neighbours are found when sampled
        if self.per is not None:
            self.per.add(self.pos * self.n_envs + np.arange(self.n_envs))
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    def stage_gains(self, gains: np.ndarray) -> None:
        """The one-step reward of every action (n_envs, A) at the observation of the next ``add``."""
        gains = np.asarray(gains, dtype=np.float32)
        if gains.shape != (self.n_envs, self.n_actions):
            raise ValueError(f"gains must have shape ({self.n_envs}, {self.n_actions}), got {gains.shape}")
        self._staged_gains = gains

    def add_illegal(self, obs: np.ndarray, action: int, reward: float) -> None:
        """Store (obs, illegal action, reward, next_obs = obs, done = 1) in the side store."""
        self.side.add(self.side.obs.reshape(obs, ()), action, reward)

    def side_count(self) -> int:
        return self.side.count()

    def reset(self) -> None:
        super().reset()
        self.side.clear()
        for known in (self.obs_known, self.next_known):
            if known is not None:
                known[:] = False

    def set_progress(self, progress: float) -> None:
        """Anneal PER's beta linearly from ``beta`` to ``beta_final`` as progress goes 0 -> 1."""
        if self.per is not None:
            self.per.set_progress(progress)

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        """Set each sampled slot's priority to |td error| + eps (side samples, index -1, skipped)."""
        if self.per is None:
            return
        keep = indices >= 0
        self.per.update(indices[keep], np.asarray(td_errors)[keep])

    # ------------------------------------------------------------------------- sampling
    def sample(self, batch_size: int, env: VecNormalize | None = None) -> Samples:
        n_main = self.size() * self.n_envs
        n_side = self.side_count()
        if n_main == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        share = n_side / (n_side + n_main) if self.side_fraction is None else self.side_fraction
        k_side = np.random.binomial(batch_size, share) if n_side else 0
        slots, weights = self._draw(batch_size - k_side)
        parts = [self._main_samples(slots // self.n_envs, slots % self.n_envs, env, weights)]
        if k_side:
            parts.append(self._side_samples(np.random.randint(0, n_side, size=k_side), env))
        cat = {k: _cat([p[k] for p in parts]) for k in parts[0] if all(k in p for p in parts)}
        t = self._torch
        column = ("actions", "dones", "rewards", "discounts", "weights")
        gains = {"gains": t(cat["gains"])} if "gains" in cat else {}
        gains.update({k: th.as_tensor(cat[k], device=self.device).long() for k in ("neighbours", "next_neighbours")
                      if k in cat})
        return Samples(
            observations=t(cat["observations"]),
            next_observations=t(cat["next_observations"]),
            next_action_masks=th.as_tensor(cat["next_action_masks"], device=self.device),
            indices=np.concatenate([slots, np.full(k_side, -1, dtype=np.int64)]),
            **{k: t(cat[k][:, None]) for k in column},
            **gains,
        )

    def _draw(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Flat slots (k,) of the main ring and their importance weights (k,)."""
        if k == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float32)
        if self.per is None:
            rows = np.random.randint(0, self.buffer_size if self.full else self.pos, size=k)
            return rows * self.n_envs + np.random.randint(0, self.n_envs, size=k), np.ones(k, dtype=np.float32)
        return self.per.draw(k, self.size() * self.n_envs)

    def _torch(self, x):
        return {k: self.to_torch(v) for k, v in x.items()} if isinstance(x, dict) else self.to_torch(x)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> Samples:
        # SB3's entry point (uniform rows); ours draws the env index with the row in sample().
        env_inds = np.random.randint(0, self.n_envs, size=len(batch_inds))
        s = self._main_samples(batch_inds, env_inds, env, np.ones(len(batch_inds), np.float32))
        t = self._torch
        return Samples(observations=t(s["observations"]), actions=t(s["actions"][:, None]),
                       next_observations=t(s["next_observations"]), dones=t(s["dones"][:, None]),
                       rewards=t(s["rewards"][:, None]), discounts=t(s["discounts"][:, None]),
                       weights=t(s["weights"][:, None]),
                       next_action_masks=th.as_tensor(s["next_action_masks"], device=self.device),
                       gains=t(s["gains"]) if "gains" in s else None)

    def _main_samples(self, rows: np.ndarray, envs: np.ndarray, env: VecNormalize | None,
                      weights: np.ndarray) -> dict[str, np.ndarray]:
        """n-step transitions starting at (rows, envs), as numpy arrays by field."""
        end, ret, final_done, disc = n_step_returns(
            self.rewards, self.dones, self.timeouts, rows, envs, (self.pos - 1) % self.buffer_size, self.n_steps,
            self.gamma, reward_fn=None if env is None else (lambda r: self._normalize_reward(r, env)))
        masks = np.unpackbits(self.next_masks[end, envs], axis=-1, count=self.n_actions).astype(bool)
        out = {
            "observations": self._normalize_obs(self.observations.take((rows, envs)), env),
            "actions": self.actions[rows, envs],
            "next_observations": self._normalize_obs(self.next_observations.take((end, envs)), env),
            "dones": final_done,
            "rewards": ret,
            "discounts": disc,
            "weights": weights,
            "next_action_masks": masks,
        }
        # Normalised observations are not the stored ones: their neighbours are found anew.
        if self.neighbour_fn is not None and env is None:
            out["neighbours"] = self._neighbours("obs", rows, envs, out["observations"])
            out["next_neighbours"] = self._neighbours("next", end, envs, out["next_observations"])
        if self.gain_labels == "peek":
            out["gains"] = self.gains[rows, envs]
        elif self.gain_labels == "reward":
            actions = out["actions"]
            out["gains"] = np.full((len(rows), self.n_actions), np.nan, dtype=np.float32)
            out["gains"][np.arange(len(rows)), actions] = self.rewards[rows, envs]
        return out

    def _side_samples(self, idx: np.ndarray, env: VecNormalize | None) -> dict[str, np.ndarray]:
        obs = self._normalize_obs(self.side.obs.take(idx), env)
        k = len(idx)
        return {
            "observations": obs,
            "actions": self.side.actions[idx],
            "next_observations": obs,
            "dones": np.ones(k, np.float32),
            "rewards": self._normalize_reward(self.side.rewards[idx], env).astype(np.float32),
            "discounts": np.full(k, self.gamma, np.float32),
            "weights": np.ones(k, np.float32),
            "next_action_masks": np.ones((k, self.n_actions), dtype=bool),  # terminal: never used
            **({"gains": np.full((k, self.n_actions), np.nan, np.float32)} if self.gain_labels else {}),
        }
