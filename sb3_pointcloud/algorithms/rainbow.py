"""Rainbow as the paper ran it: C51 + dueling + double Q + n-step + PER + spectral norm.

Each component has a switch for ablations: ``double_q``, ``n_steps`` (1 = off),
``prioritized``, and ``policy_kwargs={"dueling": False, "spectral_norm": False}``. The defaults
are Hessel et al. 2018's, as the paper used them: Adam (lr 6.25e-5, eps 1.5e-4), n-step 3, PER
alpha 0.5 and beta 0.4 -> 1, gamma 0.99, batch 32, 51 atoms on [0, 415], a target update
every 8,000 steps. The ε schedule (1 -> 0 over 200k steps, learning from step 15k) lives in
the zoo configs.

One default differs from the masked DQNs: the illegal transitions of the side store are kept
out of the batches (``side_fraction=0``; pass ``replay_buffer_kwargs={"side_fraction": f}`` to
mix them in). Their targets are a point mass at the collision reward, and under C51's
cross-entropy a few per batch outweigh the rest: on the tiny test config the policy collapsed
to turning in place (the figures: docs/results.md, "Rainbow and the side store"). The masks
keep collisions out at run time, so nothing has to be learnt about them for the masked policy.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from stable_baselines3 import DQN

from ..policies import C51CnnPolicy, C51MlpPolicy, C51MultiInputPolicy, C51Policy
from .masked import MaskedAlgorithm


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
    """The paper's agent, with collision-free exploration (see :mod:`.masked`)."""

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
                 **kwargs) -> None:
        policy_kwargs = dict(policy_kwargs or {})
        policy_kwargs.setdefault("optimizer_kwargs", {"eps": 1.5e-4})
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

    def _per_sample_loss(self, data) -> th.Tensor:
        b = data.actions.shape[0]
        support = self.q_net.support
        with th.no_grad(), self._shared_neighbours():
            next_probs = self.q_net_target.logits(data.next_observations).float().softmax(-1)  # (B, A, Z)
            if self.double_q:
                next_q = self.q_net(data.next_observations)  # (B, A)
            else:
                next_q = (next_probs * support).sum(-1)
            next_a = self._legal_next(next_q, data).argmax(dim=1)  # (B,) expected Q masked, not logits
            m = categorical_projection(next_probs[th.arange(b, device=next_a.device), next_a], data.rewards, data.dones,
                                       data.discounts, support)  # (B, Z)
        logits = self.q_net.logits(data.observations).float()  # (B, A, Z)
        log_p = logits[th.arange(b, device=logits.device), data.actions.view(-1).long()].log_softmax(-1)  # (B, Z)
        return -(m * log_p).sum(-1)  # (B,) cross-entropy, also the PER priority
