"""The agent side: point-cloud extractor, dueling heads and SB3 policies (torch + SB3).

It knows the env only through gymnasium's API (and, later, ``action_masks()`` / ``peek``).
"""

from .arch import PAPER_ARCHS, ArchSpec
from .extractor import PointCloudExtractor
from .policies import C51Policy, DuelingDQNPolicy, DuelingQRDQNPolicy

__all__ = ["ArchSpec", "PAPER_ARCHS", "PointCloudExtractor", "DuelingDQNPolicy", "DuelingQRDQNPolicy", "C51Policy"]
