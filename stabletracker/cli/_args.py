"""argparse types for the numbers several commands take: a run length and a seed, checked against
their ranges when parsed (one line, exit 2, before any work)."""

from __future__ import annotations

import argparse

# What a run's length may be (eval/select/ship/sweep --duration, sim-vehicle --duration-s): below
# 1 s (33 control steps) no metric has a window to average over, above an hour the run's arrays
# would not fit in memory.
MIN_RUN_S, MAX_RUN_S = 1.0, 3600.0


def run_seconds(text: str) -> float:
    """argparse type of a run length in s: a finite number in [MIN_RUN_S, MAX_RUN_S]."""
    from stabletracker.config import parse_finite_float

    try:
        value = parse_finite_float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a finite number of seconds") from None
    if not MIN_RUN_S <= value <= MAX_RUN_S:
        raise argparse.ArgumentTypeError(f"{value:g} s is outside {MIN_RUN_S:g}..{MAX_RUN_S:g} s")
    return value


def seed(text: str) -> int:
    """argparse type of a seed: a whole number in 0..2**63-1 (training.check_seed)."""
    from stabletracker.errors import ConfigError
    from stabletracker.training import check_seed

    try:
        value = int(text)
        check_seed(value, f"seed {value}")
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return value


# Processes or threads one machine may run for a command (eval --workers, sweep --jobs and
# --threads); more is a typo, not a machine.
MAX_PROCESSES = 256


def processes(text: str) -> int:
    """argparse type of a process count: a whole number in 1..MAX_PROCESSES."""
    if not text.strip().isdigit() or not 1 <= int(text) <= MAX_PROCESSES:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number in 1..{MAX_PROCESSES}")
    return int(text)
