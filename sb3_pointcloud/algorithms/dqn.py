"""MaskedDQN: double DQN with the dueling point-cloud head, masks, n-step and optional PER."""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
import torch.nn.functional as F
from stable_baselines3 import DQN

from ..policies import DuelingDQNPolicy
from .masked import MaskedAlgorithm


class MaskedDQN(MaskedAlgorithm, DQN):
    """DQN with collision-free exploration (see :mod:`.masked`).

    :param n_steps: n-step returns (3)
    :param prioritized: prioritized replay (off); alpha/beta through ``replay_buffer_kwargs``
    :param double_q: pick the next action with the online net, value it with the target net
    Everything else is SB3's DQN.
    """

    policy_aliases: ClassVar[dict[str, Any]] = {**DQN.policy_aliases, "PointCloudPolicy": DuelingDQNPolicy}
    default_double_q = True
    _policy_family = "it needs a DQNPolicy with one Q-value per action, not C51's or QR-DQN's"

    @classmethod
    def _accepts_policy(cls, policy_class: type) -> bool:
        from stable_baselines3.dqn.policies import DQNPolicy

        from ..policies import C51Policy

        return issubclass(policy_class, DQNPolicy) and not issubclass(policy_class, C51Policy)

    def _q_values(self, obs: th.Tensor) -> th.Tensor:
        return self.policy.q_net(obs)

    def _per_sample_loss(self, data) -> th.Tensor:
        with th.no_grad(), self._shared_neighbours():
            next_q = self.q_net_target(data.next_observations)  # (B, A)
            chooser = self.q_net(data.next_observations) if self.double_q else next_q
            next_a = self._legal_next(chooser, data).argmax(dim=1, keepdim=True)  # (B, 1)
            target = data.rewards + (1 - data.dones) * data.discounts * next_q.gather(1, next_a)  # (B, 1)
        q = self.q_net(data.observations).gather(1, data.actions.long())  # (B, 1)
        return F.smooth_l1_loss(q, target, reduction="none").view(-1)
