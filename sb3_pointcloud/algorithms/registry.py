"""The one registry of our algorithms: name -> class, and which algorithm a policy class belongs to.

The zoo's names (``--algo``), the evaluation's loader, the scripts and the tests read it; each
class says which policies it trains (``_accepts_policy``) and names the family in its errors.
"""

from __future__ import annotations

from .dqn import MaskedDQN
from .qrdqn import MaskedQRDQN
from .rainbow import Rainbow

ALGORITHMS: dict[str, type] = {"masked_dqn": MaskedDQN, "masked_qrdqn": MaskedQRDQN, "rainbow": Rainbow}


def algorithm_for_policy(policy_class) -> type:
    """The algorithm that trains ``policy_class`` (C51 -> Rainbow, quantile -> MaskedQRDQN, Q -> MaskedDQN)."""
    for cls in (Rainbow, MaskedQRDQN, MaskedDQN):  # most specific first: C51Policy is also a DQNPolicy
        if isinstance(policy_class, type) and cls._accepts_policy(policy_class):
            return cls
    raise ValueError(f"no algorithm of ours trains a {getattr(policy_class, '__name__', policy_class)!r}; "
                     f"ours: {', '.join(f'{n} ({c.__name__})' for n, c in ALGORITHMS.items())}")
