"""``stabletracker trim``: calibrate a trained policy's vertical trim on held-out loops (evaluation/trim.py)."""

from __future__ import annotations

import argparse

from stabletracker.cli._args import seed


def add_parser(sub) -> None:
    tr = sub.add_parser(
        "trim", help="measure a policy's steady vertical offset on held-out slow loops and trim it out (never 8/B/D)"
    )
    tr.add_argument("policy", help="a run folder (its policy.pt is trimmed in place) or a policy file")
    tr.add_argument("--output", help="where a policy file's trimmed copy goes (default: NAME_trimmed.pt beside it)")
    tr.add_argument("--seed", type=seed, default=0, help="observation-noise seed of the calibration runs")
    tr.add_argument("--range", action="store_true", dest="range_trim",
                    help="also the range trim: ask for d + r where the policy settles r short of d (twice as long)")
    tr.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    tr.add_argument("--force", action="store_true", help="replace the --output file if it exists")
    tr.set_defaults(func=run, output_files={"output": "--output"})


def run(args: argparse.Namespace) -> int:
    """Trim a run's policy.pt in place (keeping policy_untrimmed.pt), or write a trimmed copy of a policy file."""
    from pathlib import Path

    from stabletracker.errors import StableTrackerError
    from stabletracker.evaluation.trim import print_record, trim_policy, trim_run
    from stabletracker.runtime import configure_process

    configure_process(args.threads)
    src = Path(args.policy)
    if src.is_dir():
        if args.output:
            raise StableTrackerError("--output is for a policy file; a run folder's policy.pt is trimmed in place")
        record = trim_run(src, args.seed, args.range_trim)
        written = src / "policy.pt"
    elif src.is_file():
        written = Path(args.output) if args.output else src.with_name(f"{src.stem}_trimmed.pt")
        record = trim_policy(src, written, args.seed, args.range_trim)
    else:
        raise StableTrackerError(f"policy not found: {src}")
    print_record(record)
    print(f"wrote {written}")
    return 0
