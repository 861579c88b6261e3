"""Trajectory names: what ``--trajectory``, the suites and ``fly --target`` accept, resolved to a
one-scene target in one place."""

from __future__ import annotations

from pathlib import Path

from stabletracker.errors import ConfigError
from stabletracker.targets.agile import AGILE_PREFIX, heldout_agile_path
from stabletracker.targets.csv_path import load_csv_path
from stabletracker.targets.random_paths import TIGHT_PREFIX, VALIDATION_PREFIX, validation_loop
from stabletracker.targets.sampled import SampledTrajectory
from stabletracker.targets.scenarios import accel_decel, maneuver_sequence
from stabletracker.targets.shapes import SHAPE_NAMES, builtin_shape

SCENARIOS = {"accel": accel_decel, "maneuver": maneuver_sequence}


def _held_out_index(name: str, prefix: str) -> int | None:
    """K for a held-out loop name "<prefix>K" ("valK", "tightK"), else None."""
    digits = name[len(prefix) :]
    return int(digits) if name.startswith(prefix) and digits.isdigit() else None


def trajectory_by_name(name: str, speed_mps: float) -> SampledTrajectory:
    """One-scene target named ``name``: a built-in shape at ``speed_mps``, a scenario, a held-out
    loop or manoeuvre, or a recorded CSV path (flown as recorded; its speed comes from the file)."""
    if name in SHAPE_NAMES:
        return builtin_shape(name, speed_mps)
    if name in SCENARIOS:  # fixed speed profiles; the spec's speed is nominal
        return SCENARIOS[name]()
    for prefix in (VALIDATION_PREFIX, TIGHT_PREFIX):
        index = _held_out_index(name, prefix)
        if index is not None:
            return validation_loop(index, speed_mps, tight=prefix == TIGHT_PREFIX)
    agile = _held_out_index(name, AGILE_PREFIX)
    if agile is not None:  # drone-like manoeuvres, commanded speeds up to the spec's
        return heldout_agile_path(agile, speed_mps)
    if name.lower().endswith(".csv") or Path(name).exists():
        return load_csv_path(name)
    raise ConfigError(
        f"unknown trajectory '{name}' (built-in: {', '.join(SHAPE_NAMES + tuple(SCENARIOS))}, "
        f"{VALIDATION_PREFIX}0, {VALIDATION_PREFIX}1, ..., {TIGHT_PREFIX}0, ... (held-out random loops), "
        f"{AGILE_PREFIX}0, ... (held-out drone-like manoeuvres) "
        "or a .csv path)"
    )
