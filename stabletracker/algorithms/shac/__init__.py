"""SHAC (short-horizon actor-critic through the differentiable simulator)."""

from stabletracker.algorithms.shac.config import PRESETS, SHACConfig, preset, replace_nested
from stabletracker.algorithms.shac.returns import td_lambda_targets
from stabletracker.algorithms.shac.trainer import SHAC

__all__ = ["PRESETS", "SHAC", "SHACConfig", "preset", "replace_nested", "td_lambda_targets"]
