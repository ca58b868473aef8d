"""Collision-free exploration (the paper's §III), as a mixin over SB3's off-policy loop.

At each env step the ε-greedy proposal is made as usual. If it is illegal, the transition
(obs, proposal, collision reward, obs, done = 1) goes to the replay buffer's side store, so the
agent learns what a collision is worth, and a legal action is taken instead: a random legal one
with probability ε, the masked argmax otherwise. The trajectory goes on. Illegal actions are
never executed.
"""

from __future__ import annotations

import os
import pathlib
from collections import deque
from contextlib import nullcontext

import numpy as np
import torch as th

from ..buffers import PointCloudReplayBuffer
from ..checks import check_algorithm_kwargs, check_bool, check_number
from ..io import atomic_write
from ..masks import env_masks, validate_masks

# The episode statistics logged by default (SearchCoverageEnv's info keys; absent keys are skipped).
EPISODE_INFO_KEYS = ("targets_found", "floor_found", "n_points")


def _env_options(env) -> dict | None:
    """The first env's ``observation_options`` (SearchCoverageEnv's), or None for other envs."""
    if env is None:
        return None
    try:
        opts = env.get_attr("observation_options", [0])[0]
    except AttributeError:
        return None
    return dict(opts) if isinstance(opts, dict) else None


def _rows(obs, idx):
    """Rows ``idx`` of a batch of observations (per key for a Dict observation)."""
    return {k: v[idx] for k, v in obs.items()} if isinstance(obs, dict) else obs[idx]


class MaskedMixin:
    """Needs ``self._q_values(obs_tensor) -> (B, A)``; used with DQN-like algorithms."""

    accepts_action_masks = True  # predict(..., action_masks=): see sb3_pointcloud.masks.supports_masks

    def _init_masked(self, collision_reward=None, episode_info_keys=EPISODE_INFO_KEYS) -> None:
        if collision_reward is not None and not callable(collision_reward):
            if not isinstance(collision_reward, (int, float)) or isinstance(collision_reward, bool) \
                    or not np.isfinite(collision_reward):
                raise ValueError(f"collision_reward must be None, a finite number or a callable, got {collision_reward!r}")
        self.collision_reward = collision_reward
        self.episode_info_keys = tuple(episode_info_keys or ())
        # The env's observation options, saved with the model as plain JSON (model_files reads them).
        self.env_options = _env_options(self.env)
        self._n_proposals = 0
        self._n_illegal = 0
        self._episode_stats = {k: deque(maxlen=100) for k in self.episode_info_keys}

    def _collision_reward(self, env_index: int, action: int) -> float:
        """What an illegal proposal is worth: the constructor's number or callable(env, action), else
        the env's own ``peek(action)`` where it has one (SearchCoverageEnv), else 0."""
        if callable(self.collision_reward):
            return float(self.collision_reward(self.env.envs[env_index] if hasattr(self.env, "envs") else self.env,
                                               action))
        if self.collision_reward is not None:
            return float(self.collision_reward)
        if getattr(self, "_env_has_peek", None) is None:
            self._env_has_peek = bool(self.env.has_attr("peek"))
        if not self._env_has_peek:
            return 0.0
        return float(self.env.env_method("peek", action, indices=[env_index])[0])

    # ------------------------------------------------------------------------- masks
    def _env_masks(self) -> np.ndarray:
        try:
            raw = env_masks(self.env)
        except AttributeError:
            raise TypeError(f"{type(self).__name__} needs an env with action_masks() (sb3-contrib's convention): wrap it "
                            "in sb3_pointcloud.CollisionFreeWrapper or sb3_contrib's ActionMasker") from None
        return raw  # (n_envs, A) bool, checked by env_masks as the env returned it

    def _q_numpy(self, observation) -> np.ndarray:
        """Q-values (B, A) of a batch of observations, as float32 numpy, for acting."""
        obs_t, _ = self.policy.obs_to_tensor(self._as_space_dtype(observation))
        with th.inference_mode():
            return self._q_values(obs_t).float().cpu().numpy()

    def _as_space_dtype(self, observation):
        """The observation in its Box's dtype, as SB3 stores it (a float64 or float16 array from a
        user would otherwise reach the extractor in another dtype); NaN is refused."""
        space = self.observation_space
        if isinstance(observation, dict) or not hasattr(space, "dtype") or not np.issubdtype(space.dtype, np.floating):
            return observation
        arr = np.asarray(observation)
        if not np.issubdtype(arr.dtype, np.number) and arr.dtype != bool:
            raise ValueError(f"observation must be numeric, got dtype {arr.dtype}")
        arr = arr.astype(space.dtype, copy=False)
        if np.isnan(arr).any():
            raise ValueError("observation contains NaN")
        return arr

    @staticmethod
    def _argmax_legal(q: np.ndarray, masks: np.ndarray) -> np.ndarray:
        return np.where(np.asarray(masks, dtype=bool).reshape(q.shape), q, -np.inf).argmax(axis=1)

    def masked_argmax(self, observation: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """The best legal action of each observation (masks (B, A), True = legal)."""
        return self._argmax_legal(self._q_numpy(observation), masks)

    @staticmethod
    def _random_legal(masks: np.ndarray) -> np.ndarray:
        u = np.random.random(masks.shape) * masks  # illegal entries score 0, legal ones (0, 1)
        return (u + masks * 1e-12).argmax(axis=1)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False, action_masks=None):
        """ε-greedy (unless deterministic); with ``action_masks`` (B, A), only legal actions."""
        if action_masks is None:
            return super().predict(observation, state, episode_start, deterministic)
        self.policy.set_training_mode(False)
        vectorized = self.policy.is_vectorized_observation(observation)
        n_rows = len(observation) if vectorized else 1
        masks = validate_masks(action_masks, int(self.action_space.n), n_rows)
        actions = self.masked_argmax(observation, masks)
        if not deterministic:
            explore = np.random.random(len(masks)) < self.exploration_rate
            actions = np.where(explore, self._random_legal(masks), actions)
        return (actions if vectorized else actions[0]), state

    # ------------------------------------------------------------------------- rollout
    def _sample_action(self, learning_starts: int, action_noise=None, n_envs: int = 1):
        if not isinstance(self.replay_buffer, PointCloudReplayBuffer):
            raise TypeError(
                f"{type(self).__name__} needs PointCloudReplayBuffer (it keeps the illegal transitions apart), "
                f"got {type(self.replay_buffer).__name__}"
            )
        masks = self._env_masks()
        eps = 1.0 if self.num_timesteps < learning_starts else self.exploration_rate
        explore = np.random.random(n_envs) < eps
        proposal = self._explore_proposal(n_envs)
        q = None  # one forward per step at most: the greedy proposal and the masked re-argmax share it
        if not explore.all():
            self.policy.set_training_mode(False)
            q = self._q_numpy(self._last_obs)  # (n_envs, A)
            proposal = np.where(explore, proposal, q.argmax(axis=1))
        illegal = ~masks[np.arange(n_envs), proposal]
        self._n_proposals += n_envs
        self._n_illegal += int(illegal.sum())
        actions = proposal.copy()
        if illegal.any():
            bad = np.flatnonzero(illegal)
            # SB3 keeps _last_original_obs current only under VecNormalize; otherwise it lags a
            # step behind, and _last_obs is the unnormalised observation.
            original = self._last_original_obs if self._vec_normalize_env is not None else self._last_obs
            for i in bad:
                reward = self._collision_reward(int(i), int(proposal[i]))
                self.replay_buffer.add_illegal(_rows(original, i), int(proposal[i]), reward)
            rand = np.random.random(len(bad)) < eps
            replacement = self._random_legal(masks[bad])
            if not rand.all():  # some take the masked argmax: it needs the Q-values
                if q is None:
                    self.policy.set_training_mode(False)
                    q_bad = self._q_numpy(_rows(self._last_obs, bad))
                else:
                    q_bad = q[bad]
                replacement = np.where(rand, replacement, self._argmax_legal(q_bad, masks[bad]))
            actions[bad] = replacement
        return actions, actions

    def _explore_proposal(self, n_envs: int) -> np.ndarray:
        """The action an exploratory step proposes in each env: uniform over all actions (an illegal
        one goes to the side store and is replaced by a random legal one)."""
        return np.random.randint(self.action_space.n, size=n_envs)

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:
        for done, info in zip(dones, infos):
            if done:
                for k in self.episode_info_keys:
                    if k in info:
                        self._episode_stats[k].append(info[k])
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def _log_masked(self) -> None:
        if self._n_proposals:
            self.logger.record("rollout/illegal_proposal_rate", self._n_illegal / self._n_proposals)
        self.logger.record("rollout/side_store_size", self.replay_buffer.side_count())
        for k, values in self._episode_stats.items():
            if values:
                self.logger.record(f"rollout/ep_{k}_mean", float(np.mean(values)))


class WeightedTrainMixin:
    """A ``train()`` that weights each sample's loss (PER) and feeds priorities back.

    Subclasses give ``_per_sample_loss(data) -> (B,)``. With uniform replay the weights are 1
    and this is the plain mean. A subclass with an auxiliary loss overrides ``_losses(data) ->
    ((B,) TD loss, dict of scalar extra losses)``: the extras are added unweighted and logged as
    ``train/<name>``; only the TD loss sets the priorities.
    """

    def _losses(self, data) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        return self._per_sample_loss(data), {}

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        self.replay_buffer.set_progress(1.0 - self._current_progress_remaining)
        losses, extra_logs = [], {}
        for _ in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            with self._shared_neighbours():  # the batch's neighbours: kept by the buffer, or found once
                give = getattr(self.policy, "give_neighbours", None)
                if give is not None:
                    give(data)
                per_sample, extras = self._losses(data)  # (B,), {name: scalar}
            loss = (data.weights.view(-1) * per_sample).mean()
            losses.append(float(loss.detach()))
            for name, extra in extras.items():
                loss = loss + extra
                extra_logs.setdefault(name, []).append(float(extra.detach()))
            self.policy.optimizer.zero_grad()
            loss.backward()
            if self.max_grad_norm is not None:
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            self.replay_buffer.update_priorities(data.indices, per_sample.detach().cpu().numpy())
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", float(np.mean(losses)))
        for name, values in extra_logs.items():
            self.logger.record(f"train/{name}", float(np.mean(values)))
        if self.replay_buffer.prioritized:
            self.logger.record("train/per_beta", self.replay_buffer.beta)
        self._log_masked()


class MaskedAlgorithm(MaskedMixin, WeightedTrainMixin):
    """The shared constructor: our replay buffer, its n-step / PER settings, double Q.

    :param n_steps: n-step returns (3)
    :param prioritized: prioritized replay; alpha / beta go in ``replay_buffer_kwargs``
    :param double_q: choose the next action with the online net (None: the class default)
    :param masked_targets: the TD target chooses its next action among the legal ones only
        (the mask stored with each transition); False: over all actions, for ablations
    :param collision_reward: the reward stored for an illegal proposal: a number, a callable
        ``f(env, action) -> float`` (``env``: that env of a DummyVecEnv; the VecEnv itself for
        other VecEnvs, whose envs live in other processes), or None (default): the env's
        ``peek(action)`` where it has one, else 0
    :param episode_info_keys: info keys logged as ``rollout/ep_<key>_mean`` at episode ends
    The rest goes to the SB3 algorithm. ``replay_buffer_kwargs`` may set ``side_fraction``;
    without it, the class default ``default_side_fraction`` applies (None: proportional).
    """

    default_double_q = True
    default_side_fraction: float | None = None
    _policy_family = "a Q-value policy"

    @classmethod
    def _accepts_policy(cls, policy_class: type) -> bool:
        return True

    def __init__(self, policy, env, *args, n_steps: int = 3, prioritized: bool = False, double_q: bool | None = None,
                 masked_targets: bool = True, replay_buffer_kwargs: dict | None = None, gamma: float = 0.99,
                 collision_reward=None, episode_info_keys=EPISODE_INFO_KEYS, **kwargs) -> None:
        check_number("n_steps", n_steps, 1, integer=True)
        check_bool("prioritized", prioritized)
        check_bool("masked_targets", masked_targets)
        if double_q is not None:
            check_bool("double_q", double_q)
        check_algorithm_kwargs({"gamma": gamma, **kwargs})
        self.double_q = self.default_double_q if double_q is None else double_q
        self.masked_targets = masked_targets
        self.prioritized = prioritized
        if kwargs.pop("replay_buffer_class", None) not in (None, PointCloudReplayBuffer):
            raise ValueError(f"{type(self).__name__} uses PointCloudReplayBuffer (it keeps illegal transitions apart)")
        rb_kwargs = {"n_steps": n_steps, "gamma": gamma, "prioritized": prioritized,
                     "side_fraction": self.default_side_fraction, **(replay_buffer_kwargs or {})}
        super().__init__(policy, env, *args, gamma=gamma, replay_buffer_class=PointCloudReplayBuffer,
                         replay_buffer_kwargs=rb_kwargs, **kwargs)
        self._init_masked(collision_reward, episode_info_keys)

    def _setup_model(self) -> None:
        # The one hand-off with SB3 2.9's own n-step buffer: our buffer does the n-step returns,
        # so SB3 must see n_steps = 1 while it builds the model (else it would pick its
        # NStepReplayBuffer path and warn that n_steps is ignored); the model's n_steps is the
        # buffer's again right after. A load with n_steps=... or prioritized=... (the zoo's -i
        # passes the config's, and replaces replay_buffer_kwargs) reaches the buffer this way.
        n = int(getattr(self, "n_steps", 1))
        if n > 1:
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "n_steps": n}
        if hasattr(self, "prioritized"):
            self.replay_buffer_kwargs = {**self.replay_buffer_kwargs, "prioritized": bool(self.prioritized)}
        self.n_steps = 1
        policy = self.policy_class
        if isinstance(policy, type) and not self._accepts_policy(policy):
            raise ValueError(
                f"{type(self).__name__} cannot train a {policy.__name__} ({self._policy_family}); a model saved by another "
                "algorithm must be loaded with that algorithm's class (or --algo)"
            )
        super()._setup_model()
        self.n_steps = int(self.replay_buffer_kwargs.get("n_steps", 1))
        self._attach_neighbours()

    def _attach_neighbours(self) -> None:
        """The buffer keeps each observation's neighbours, found by the policy (a point-cloud one)."""
        fn = getattr(self.policy, "neighbour_fn", None)
        if isinstance(self.replay_buffer, PointCloudReplayBuffer) and fn is not None:
            self.replay_buffer.set_neighbour_fn(fn())

    def _shared_neighbours(self):
        """The policy's neighbour cache for the target computation (a no-op for SB3's own policies)."""
        share = getattr(self.policy, "shared_neighbours", None)
        return share() if share is not None else nullcontext()

    def _legal_next(self, next_q: th.Tensor, data) -> th.Tensor:
        """``next_q`` (B, A) with the illegal next actions at the lowest value, so an argmax
        picks a legal one (unless ``masked_targets`` is off). Mask expected Q, never logits."""
        masks = getattr(data, "next_action_masks", None)
        if not self.masked_targets or masks is None:
            return next_q
        masks = masks.to(next_q.device) | ~masks.any(dim=1, keepdim=True)  # a row with no legal action: all
        return next_q.masked_fill(~masks, th.finfo(next_q.dtype).min)

    def load_replay_buffer(self, path, truncate_last_traj: bool = True) -> None:
        """SB3's ``load_replay_buffer``, refusing a buffer that does not fit this model: another
        buffer class, observation layout, number of envs, or prioritized where this model is not
        (or the reverse). The error says what differs; the model keeps its own buffer."""
        previous = self.replay_buffer
        super().load_replay_buffer(path, truncate_last_traj)
        loaded = self.replay_buffer
        # The model's own buffer says what it trains with (a zoo load replaces replay_buffer_kwargs)
        want_per = previous.prioritized if isinstance(previous, PointCloudReplayBuffer) \
            else bool(self.replay_buffer_kwargs.get("prioritized", False))
        problems = []
        if not isinstance(loaded, PointCloudReplayBuffer):
            problems.append(f"it is a {type(loaded).__name__}, not a PointCloudReplayBuffer")
        else:
            if getattr(loaded.observation_space, "shape", None) != self.observation_space.shape:
                problems.append(f"its observations have shape {loaded.observation_space.shape}, the model's "
                                f"{self.observation_space.shape}")
            if loaded.n_envs != self.n_envs:
                problems.append(f"it holds {loaded.n_envs} envs, the model runs {self.n_envs}")
            if loaded.prioritized != want_per:
                problems.append(f"it is {'' if loaded.prioritized else 'not '}prioritized, the model's buffer "
                                f"is{'' if want_per else ' not'}")
        if problems:
            self.replay_buffer = previous
            raise ValueError(f"replay buffer {str(path)!r} does not fit this model: {'; '.join(problems)}")
        self._attach_neighbours()

    def save(self, path, exclude=None, include=None) -> None:
        """SB3's ``save``, written whole or not at all when ``path`` is a file path: into a
        temporary file beside it, fsynced, then renamed into place. A kill during the save leaves
        the old file (or none), never a truncated zip that looks like a finished run."""
        if not isinstance(path, (str, os.PathLike)):
            return super().save(path, exclude, include)
        target = pathlib.Path(path)
        if target.suffix == "":  # SB3's rule: a path without a suffix gets .zip
            target = target.with_name(target.name + ".zip")
        if target.is_dir():
            raise ValueError(f"cannot save the model to {str(target)!r}: it is a folder")
        save = super().save
        atomic_write(str(target), lambda fh: save(fh, exclude, include), binary=True)

    def _excluded_save_params(self) -> list[str]:
        # A callable collision reward may close over an env (and its open files): not saved.
        callable_reward = ["collision_reward"] if callable(getattr(self, "collision_reward", None)) else []
        # n_steps lives in replay_buffer_kwargs (our buffer does the returns; _setup_model reads it
        # back). Saved on its own, SB3's own classes (DQN.load) would take it for their n-step
        # buffer's and warn that it is ignored.
        return [*super()._excluded_save_params(), "_episode_stats", "_env_has_peek", "n_steps", *callable_reward]
