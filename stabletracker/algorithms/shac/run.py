"""One SHAC training run from a preset, YAML and key=value overrides: what ``stabletracker train``
and ``stabletracker sweep`` both call, so the two can never train differently.

A resumed run keeps the resolved config saved in its ``config.yaml``; overrides given with a
resume may change only ``RESUME_KEYS`` (:mod:`~stabletracker.algorithms.run_folder`) (the same rule as for PPO and SAC).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from stabletracker.algorithms.run_folder import RunFolder
from stabletracker.algorithms.runner import train
from stabletracker.algorithms.shac.config import SHACConfig, preset, replace_nested
from stabletracker.algorithms.shac.trainer import SHAC


def resolve_config(preset_name: str, overrides: dict[str, Any] | None = None) -> SHACConfig:
    """The preset with nested ``overrides`` applied (strict keys)."""
    cfg = preset(preset_name)
    return replace_nested(cfg, overrides) if overrides else cfg


def resumed(run_dir: Path, overrides: dict[str, Any] | None = None) -> tuple[SHACConfig, int, str]:
    """(config, seed, first command) of the SHAC run in ``run_dir``, with the overrides a resume
    allows (:data:`~stabletracker.algorithms.run_folder.RESUME_KEYS`)."""
    return RunFolder(run_dir).resumed_config(SHACConfig, overrides)


def train_shac(
    cfg: SHACConfig,
    run_dir: Path,
    seed: int,
    command: str,
    device: str = "cpu",
    resume: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Train (or resume) SHAC in ``run_dir``; returns the run's summary (``summary.json``)."""
    RunFolder(run_dir).check(resume)
    algo = SHAC(cfg, seed=seed, device=device)
    return train(algo, cfg, run_dir, seed, command, resume=resume, progress=progress)


__all__ = ["resolve_config", "resumed", "train_shac"]
