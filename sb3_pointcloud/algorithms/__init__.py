"""Masked off-policy algorithms: collision-free exploration on SB3's machinery."""

from .dqn import MaskedDQN
from .qrdqn import MaskedQRDQN
from .rainbow import Rainbow, categorical_projection

__all__ = ["MaskedDQN", "MaskedQRDQN", "Rainbow", "categorical_projection"]
