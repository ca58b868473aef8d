"""rl_zoo3 integration: :mod:`.registry` (our algorithms, samplers, shipped configs and presets)
and :mod:`.patches` (every change made to rl_zoo3, only inside ``patched_zoo()``). Importing
this package changes nothing in rl_zoo3."""

from .patches import PlayEnv, ZooPatchError, check_zoo, inference_classes, patched_zoo
from .registry import (
    CONFIG_NAMES,
    PAPER_ARCHS,
    SAMPLERS,
    ZOO_ALGOS,
    config_kwargs,
    config_path,
    config_section,
    config_sections,
    preset_config,
)

__all__ = ["CONFIG_NAMES", "PAPER_ARCHS", "SAMPLERS", "ZOO_ALGOS", "PlayEnv", "ZooPatchError", "check_zoo", "config_kwargs", "config_path",
           "config_section", "config_sections", "inference_classes", "patched_zoo", "preset_config"]
