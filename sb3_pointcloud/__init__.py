"""The agent side: point-cloud extractor, dueling heads and SB3 policies (torch + SB3).

It knows the env only through gymnasium's API (and, later, ``action_masks()`` / ``peek``).
"""

from .algorithms import MaskedDQN, MaskedQRDQN, Rainbow
from .arch import PAPER_ARCHS, ArchSpec
from .buffers import PointCloudReplayBuffer
from .extractor import PointCloudExtractor
from .policies import C51Policy, DuelingDQNPolicy, DuelingQRDQNPolicy
from .wrappers import CollisionFreeWrapper

__all__ = [
    "MaskedDQN", "MaskedQRDQN", "Rainbow", "PointCloudReplayBuffer", "CollisionFreeWrapper", "ArchSpec", "PAPER_ARCHS",
    "PointCloudExtractor", "DuelingDQNPolicy", "DuelingQRDQNPolicy", "C51Policy",
]
