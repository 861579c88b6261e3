"""``stabletracker select``: a run's best snapshot on the held-out selection suites (evaluation/select.py)."""

from __future__ import annotations

import argparse

from stabletracker.cli._args import run_seconds, seed
from stabletracker.cli._common import select_and_print
from stabletracker.errors import StableTrackerError


def add_parser(sub) -> None:
    se = sub.add_parser(
        "select", help="choose a run's best snapshot on the validation and recovery suites (never 8/B/D)"
    )
    se.add_argument("run_dir")
    se.add_argument("--seed", type=seed, default=0)
    se.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    se.add_argument("--max-runs", type=int, help="only the first N runs of the suite (smoke tests)")
    se.add_argument("--duration", type=run_seconds, help="cut every run to this many seconds (smoke tests)")
    se.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate a run's snapshots on the selection suites (validation, recovery); copy the best to best_policy.pt."""
    from pathlib import Path

    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise StableTrackerError(f"run folder not found: {run_dir}")
    if args.threads:  # one thread each lets two selections share a 2-core machine
        import torch

        torch.set_num_threads(args.threads)
    select_and_print(run_dir, args.seed, args.max_runs, args.duration)
    return 0
