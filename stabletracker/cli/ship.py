"""``stabletracker ship``: a run's policy with its model card and measured bar (report/model_card.py)."""

from __future__ import annotations

import argparse

from stabletracker.cli._args import run_seconds


def add_parser(sub) -> None:
    sh = sub.add_parser("ship", help="package a run's policy with a model card and its measured bar")
    sh.add_argument("run_dir")
    sh.add_argument("--out", required=True, help="e.g. checkpoints/shac_quick; must be empty or new unless --force")
    sh.add_argument("--force", action="store_true", help="replace a --out folder that holds files, whole (nothing "
                    "of the old one stays)")  # fmt: skip
    sh.add_argument("--policy", help="policy file to ship (default RUN_DIR/policy.pt; e.g. RUN_DIR/best_policy.pt "
                    "from `stabletracker select`)")  # fmt: skip
    sh.add_argument("--duration", type=run_seconds, default=30.0, help="length of each bar run, s (default 30)")
    sh.add_argument("--sweep", help="sweep.json of the recipe's seeds: its per-seed table goes into the card")
    sh.add_argument("--why", help="one line for the card: how this policy was chosen among the seeds (a rule on "
                    "held-out suites, never on 8/B/D)")  # fmt: skip
    sh.add_argument("--notes", help="a markdown file of further measurements for the card (e.g. every seed under "
                    "the robustness conditions), added as a section of its own")  # fmt: skip
    sh.add_argument("--shared-machine", action="store_true", help="the training (and the sweep's trials) shared the "
                    "machine with other work: the card gives none of their wall times")  # fmt: skip
    sh.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Copy a run's policy into a shippable folder with a model card and its measured bar."""
    from pathlib import Path

    from stabletracker.errors import StableTrackerError
    from stabletracker.report.model_card import ship_policy

    notes = None
    if args.notes:  # read before the bar runs: a bad path costs nothing
        try:
            notes = Path(args.notes).read_text(encoding="utf-8")
        except OSError as exc:
            raise StableTrackerError(f"--notes {args.notes}: cannot read it ({exc.strerror})") from None
        except UnicodeDecodeError:
            raise StableTrackerError(f"--notes {args.notes}: not UTF-8 text") from None
    _, card = ship_policy(Path(args.run_dir), Path(args.out), Path(args.policy) if args.policy else None,
                          args.duration, Path(args.sweep) if args.sweep else None, args.why, args.force,
                          timed_alone=not args.shared_machine, notes=notes)  # fmt: skip
    print(card)
    return 0
