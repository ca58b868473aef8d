"""Masked off-policy algorithms: collision-free exploration on SB3's machinery."""

from .dqn import MaskedDQN
from .qrdqn import MaskedQRDQN
from .rainbow import Rainbow, categorical_projection
from .registry import ALGORITHMS, algorithm_for_policy

__all__ = ["ALGORITHMS", "MaskedDQN", "MaskedQRDQN", "Rainbow", "algorithm_for_policy", "categorical_projection"]
