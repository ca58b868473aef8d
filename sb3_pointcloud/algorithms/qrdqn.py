"""MaskedQRDQN: sb3-contrib's QR-DQN with the dueling quantile head, masks, n-step, PER."""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from sb3_contrib import QRDQN

from ..policies import DuelingQRDQNPolicy
from .masked import MaskedAlgorithm


def quantile_huber_per_sample(current: th.Tensor, target: th.Tensor, kappa: float = 1.0) -> th.Tensor:
    """QR-DQN's quantile Huber loss, one value per sample.

    Summed over the current quantiles and averaged over the target ones, as sb3-contrib's
    ``quantile_huber_loss(..., sum_over_quantiles=True)`` does before its batch mean.

    :param current: (B, N) current quantiles; ``target``: (B, N') target quantiles
    :return: (B,)
    """
    if current.dim() != 2 or target.dim() != 2 or current.shape[0] != target.shape[0]:
        raise ValueError(f"current and target must be (B, N) and (B, N'), got {tuple(current.shape)}, "
                         f"{tuple(target.shape)}")
    n = current.shape[1]
    tau = (th.arange(n, device=current.device, dtype=th.float32) + 0.5) / n  # (N,)
    delta = target[:, None, :] - current[:, :, None]  # (B, N, N')
    abs_d = delta.abs()
    huber = th.where(abs_d > kappa, abs_d - 0.5 * kappa, 0.5 * delta**2 / kappa)  # (B, N, N')
    loss = (tau[None, :, None] - (delta.detach() < 0).float()).abs() * huber  # (B, N, N')
    return loss.sum(dim=1).mean(dim=1)  # (B,)


class MaskedQRDQN(MaskedAlgorithm, QRDQN):
    """QR-DQN with collision-free exploration (see :mod:`.masked`).

    :param n_steps: n-step returns (3)
    :param prioritized: prioritized replay (off)
    :param double_q: choose the next action with the online net (off, as in QR-DQN)
    Everything else is sb3-contrib's QRDQN.
    """

    policy_aliases: ClassVar[dict[str, Any]] = {**QRDQN.policy_aliases, "PointCloudPolicy": DuelingQRDQNPolicy}
    default_double_q = False
    _policy_family = "it needs a QRDQNPolicy (quantiles)"

    @classmethod
    def _accepts_policy(cls, policy_class: type) -> bool:
        from sb3_contrib.qrdqn.policies import QRDQNPolicy

        return issubclass(policy_class, QRDQNPolicy)

    def _q_values(self, obs: th.Tensor) -> th.Tensor:
        return self.policy.quantile_net(obs).mean(dim=1)  # (B, A)

    def _per_sample_loss(self, data) -> th.Tensor:
        b = data.actions.shape[0]
        with th.no_grad(), self._shared_neighbours():
            next_quant = self.quantile_net_target(data.next_observations)  # (B, N, A)
            chooser = self.quantile_net(data.next_observations) if self.double_q else next_quant
            next_a = self._legal_next(chooser.mean(dim=1), data).argmax(dim=1)  # (B,)
            next_quant = next_quant[th.arange(b, device=next_a.device), :, next_a]  # (B, N)
            target = data.rewards + (1 - data.dones) * data.discounts * next_quant  # (B, N)
        current = self.quantile_net(data.observations)  # (B, N, A)
        current = current[th.arange(b, device=current.device), :, data.actions.view(-1).long()]  # (B, N)
        return quantile_huber_per_sample(current, target)
