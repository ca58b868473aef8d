"""Rainbow as the paper ran it: C51 + dueling + double Q + n-step + PER + spectral norm.

Each component has a switch for ablations: ``double_q``, ``n_steps`` (1 = off),
``prioritized``, and ``policy_kwargs={"dueling": False, "spectral_norm": False}``. The defaults
are Hessel et al. 2018's, as the paper used them; the shipped CPU preset
(``zoo_configs/rainbow.yml``) changes a few of them and adds the gain head below.

Illegal transitions of the side store stay out of the batches by default (``side_fraction=0``):
their targets are a point mass at the collision reward, and under C51's cross-entropy a few per
batch outweigh the rest (docs/results.md, "Tried, not adopted"). The masks keep collisions out
at run time, so nothing has to be learnt about them for the masked policy.

The gain head (``aux_gain_coef`` > 0) is an auxiliary loss on the same features as the Q head:
``aux_gain_coef * mean (head(s)_a - log(1 + g_a))^2`` over the labelled actions. Labels are the
env's ``peek(a)`` for all six actions at every rollout step (``aux_gain_labels="peek"``,
simulator-only, training only; 0 for an illegal action), or, for an env without ``peek``, the
reward of the action taken (``"reward"``). The deployed policy acts on Q alone and sees only
its observation either way.

Time limits as terminals: ``replay_buffer_kwargs={"handle_timeout_termination": False}``, right
when the time left is in the observation (``time_feature=True``; Pardo et al. 2018).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3 import DQN

from ..checks import check_choice, check_number
from ..policies import C51CnnPolicy, C51MlpPolicy, C51MultiInputPolicy, C51Policy
from .masked import MaskedAlgorithm

GAIN_LABEL_SOURCES = ("peek", "reward")


def categorical_projection(next_probs: th.Tensor, rewards: th.Tensor, dones: th.Tensor, discounts: th.Tensor,
                           support: th.Tensor) -> th.Tensor:
    """Project r + (1 - done) * discount * z onto the fixed support (C51), vectorized.

    :param next_probs: (B, Z) target distribution at the next state
    :param rewards, dones, discounts: (B, 1)
    :param support: (Z,) atoms from v_min to v_max
    :return: (B, Z) projected distribution
    """
    if next_probs.dim() != 2 or next_probs.shape[1] != support.shape[0]:
        raise ValueError(f"next_probs must be (B, Z={support.shape[0]}), got {tuple(next_probs.shape)}")
    z = support.shape[0]
    v_min, v_max = float(support[0]), float(support[-1])
    dz = (v_max - v_min) / (z - 1)
    tz = (rewards + (1 - dones) * discounts * support[None, :]).clamp(v_min, v_max)  # (B, Z)
    b = (tz - v_min) / dz  # (B, Z) fractional atom index
    lo, hi = b.floor().long(), b.ceil().long()
    # Where b lands exactly on an atom, lo == hi and the whole mass goes there.
    w_lo = hi.float() - b + (lo == hi).float()
    w_hi = b - lo.float()
    m = th.zeros_like(next_probs)
    m.scatter_add_(1, lo, next_probs * w_lo)
    m.scatter_add_(1, hi, next_probs * w_hi)
    return m



class Rainbow(MaskedAlgorithm, DQN):
    """The paper's agent, with collision-free exploration (see :mod:`.masked`).

    :param policy: a categorical policy (``"PointCloudPolicy"``, ``"MlpPolicy"``, ``"CnnPolicy"``,
        ``"MultiInputPolicy"`` or a :class:`~sb3_pointcloud.policies.C51Policy` subclass)
    :param env: the environment; its ``action_masks()`` keep exploration collision-free
    :param learning_rate: Adam's step size (Hessel et al.: 6.25e-5)
    :param buffer_size: the replay's capacity in transitions
    :param learning_starts: env steps of uniform exploration before the first update
    :param batch_size: transitions per update
    :param gamma: the discount
    :param train_freq: env steps between updates
    :param target_update_interval: env steps between target-network copies
    :param exploration_initial_eps: epsilon at the start of the schedule
    :param exploration_final_eps: epsilon at its end (``exploration_fraction`` of the run)
    :param max_grad_norm: gradient clipping
    :param n_steps: the n of n-step returns (1: one-step TD)
    :param prioritized: proportional prioritized replay (PER); False samples uniformly
    :param double_q: choose the bootstrap action with the online net (double Q-learning)
    :param policy_kwargs: the policy's arguments (``n_atoms``, ``v_min``, ``v_max``, ``net_arch``,
        ``features_extractor_kwargs``, ...)
    :param aux_gain_coef: the gain head's loss weight; 0 is plain TD (no head)
    :param aux_gain_labels: ``"peek"`` (the env's ``peek`` for every action, simulator-only) or
        ``"reward"`` (the taken action's reward, any env)
    :param kwargs: the rest of SB3's DQN arguments, ``n_envs``-free; ``collision_reward`` and
        ``episode_info_keys`` of the masked mixin
    """

    policy_aliases: ClassVar[dict[str, Any]] = {
        "PointCloudPolicy": C51Policy, "MlpPolicy": C51MlpPolicy, "CnnPolicy": C51CnnPolicy,
        "MultiInputPolicy": C51MultiInputPolicy,
    }
    default_side_fraction = 0.0
    _policy_family = "it needs a categorical policy such as C51Policy"

    @classmethod
    def _accepts_policy(cls, policy_class: type) -> bool:
        return issubclass(policy_class, C51Policy)

    def __init__(self, policy, env, learning_rate=6.25e-5, buffer_size: int = 1_000_000,
                 learning_starts: int = 15_000, batch_size: int = 32, gamma: float = 0.99, train_freq=1,
                 target_update_interval: int = 8_000, exploration_initial_eps: float = 1.0,
                 exploration_final_eps: float = 0.0, max_grad_norm: float = 10.0, n_steps: int = 3,
                 prioritized: bool = True, double_q: bool = True, policy_kwargs: dict | None = None,
                 aux_gain_coef: float = 0.0, aux_gain_labels: str = "peek", **kwargs) -> None:
        policy_kwargs = dict(policy_kwargs or {})
        policy_kwargs.setdefault("optimizer_kwargs", {"eps": 1.5e-4})
        self.aux_gain_coef = float(check_number("aux_gain_coef", aux_gain_coef, 0.0))
        self.aux_gain_labels = check_choice("aux_gain_labels", aux_gain_labels, GAIN_LABEL_SOURCES)
        if self.aux_gain_coef > 0:
            policy_kwargs["aux_gain"] = True
            # The buffer stores six labels a step (peek) or the taken action's one (reward).
            kwargs["replay_buffer_kwargs"] = {**(kwargs.get("replay_buffer_kwargs") or {}),
                                              "gain_labels": aux_gain_labels}
        super().__init__(policy, env, learning_rate=learning_rate, buffer_size=buffer_size,
                         learning_starts=learning_starts, batch_size=batch_size, gamma=gamma, train_freq=train_freq,
                         target_update_interval=target_update_interval,
                         exploration_initial_eps=exploration_initial_eps, exploration_final_eps=exploration_final_eps,
                         max_grad_norm=max_grad_norm, n_steps=n_steps, prioritized=prioritized, double_q=double_q,
                         policy_kwargs=policy_kwargs, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if not hasattr(self.q_net, "logits"):
            raise ValueError(f"Rainbow needs a categorical policy such as C51Policy, got {type(self.policy).__name__}")

    def _q_values(self, obs: th.Tensor) -> th.Tensor:
        return self.policy.q_net(obs)

    @property
    def has_gain_head(self) -> bool:
        return getattr(self.q_net, "gain_head", None) is not None

    def predict_gains(self, observation) -> np.ndarray:
        """The gain head's prediction of the points each action would bring, (B, A) float32
        (B = 1 for one observation): expm1 of the head, whose target is log(1 + gain). It reads
        only the observation; a test-time rule may act on it (evaluation.GainFirst)."""
        if not self.has_gain_head:
            raise ValueError("this model has no gain head: train it with aux_gain_coef > 0")
        self.policy.set_training_mode(False)
        obs_t, _ = self.policy.obs_to_tensor(self._as_space_dtype(observation))
        with th.inference_mode():
            _, head = self.q_net.logits_and_gains(obs_t)
        return np.expm1(head.float().cpu().numpy())

    @property
    def _uses_peek(self) -> bool:
        """Whether rollout steps ask the env's ``peek`` for the gain head's labels."""
        return self.aux_gain_coef > 0 and self.aux_gain_labels == "peek"

    def _sample_action(self, learning_starts: int, action_noise=None, n_envs: int = 1):
        if self._uses_peek:
            self.replay_buffer.stage_gains(self._peek_gains())
        return super()._sample_action(learning_starts, action_noise, n_envs)

    def _peek_gains(self) -> np.ndarray:
        """(n_envs, A): the reward each action would bring now (the env's ``peek``), 0 where illegal."""
        if not self.env.has_attr("peek"):
            raise TypeError(f"aux_gain_labels={self.aux_gain_labels!r} needs an env with peek(action) "
                            "(SearchCoverageEnv); use aux_gain_labels='reward' for others")
        gains = np.stack([self.env.env_method("peek", a) for a in range(int(self.action_space.n))], axis=1)
        return np.where(self._env_masks(), gains, 0.0).astype(np.float32)

    def _losses(self, data) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        if self.aux_gain_coef <= 0 or data.gains is None:
            return self._per_sample_loss(data), {}
        # The target first: its training-mode forward of the online net steps spectral norm's
        # power iteration in place, which must come before the forward that backpropagates.
        target_probs = self._target_probs(data)
        logits, pred = self.q_net.logits_and_gains(data.observations)  # (B, A, Z), (B, A)
        known = ~th.isnan(data.gains)
        target = th.log1p(data.gains.nan_to_num(0.0).clamp(min=0.0))
        aux = (((pred.float() - target) ** 2) * known).sum() / known.sum().clamp(min=1)
        return self._cross_entropy(target_probs, logits, data), {"aux_gain_loss": self.aux_gain_coef * aux}

    def _per_sample_loss(self, data) -> th.Tensor:
        target_probs = self._target_probs(data)
        return self._cross_entropy(target_probs, self.q_net.logits(data.observations), data)

    def _target_probs(self, data) -> th.Tensor:
        """The projected target distribution (B, Z) of the taken actions: the target net's
        distribution at the bootstrap state for the chosen next action, shifted by the n-step return."""
        b = data.actions.shape[0]
        support = self.q_net.support
        with th.no_grad(), self._shared_neighbours():
            next_probs = self.q_net_target.logits(data.next_observations).float().softmax(-1)  # (B, A, Z)
            if self.double_q:
                next_q = self.q_net(data.next_observations)  # (B, A)
            else:
                next_q = (next_probs * support).sum(-1)
            next_a = self._legal_next(next_q, data).argmax(dim=1)  # (B,) expected Q masked, not logits
            chosen = next_probs[th.arange(b, device=next_a.device), next_a]
        return categorical_projection(chosen, data.rewards, data.dones, data.discounts, support)

    @staticmethod
    def _cross_entropy(target_probs: th.Tensor, logits: th.Tensor, data) -> th.Tensor:
        """(B,) cross-entropy of the taken actions' predicted distributions, also the PER priority."""
        logits = logits.float()  # (B, A, Z)
        b = logits.shape[0]
        log_p = logits[th.arange(b, device=logits.device), data.actions.view(-1).long()].log_softmax(-1)  # (B, Z)
        return -(target_probs * log_p).sum(-1)
