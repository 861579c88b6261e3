"""``stabletracker demo``: the README's main job, every shipped policy against the planner and the follower."""

from __future__ import annotations

import argparse

from stabletracker.cli._common import evaluate_and_report, suite_args


def add_parser(sub) -> None:
    d = sub.add_parser("demo", help="the README's main job: shipped policies vs baselines, figures, report")
    suite_args(d, default_suites=["quick", "accel"], default_out="runs/demo")
    d.add_argument("--policies", nargs="+", help="override the policies (default: shipped + planner + follower)")
    d.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """The README's main job: every shipped policy, the planner and the follower on the quick suite
    and the acceleration test, with the paper's figures and a claims report in runs/demo/."""
    from pathlib import Path

    from stabletracker.report.model_card import shipped_policies

    shipped, missing = shipped_policies()
    names = args.policies or [str(p) for p in shipped] + ["planner", "follower"]
    print(
        "StableTracker demo: shapes 8, B, D (never seen in training) and the 0.5 -> 4 -> 0.5 m/s "
        f"acceleration test; policies: {', '.join(names)}\n"
    )
    if missing and not args.policies:
        print(f"(not shipped, skipped: {', '.join(missing)}; train with `stabletracker train --algo ...`)")
    evaluate_and_report(names, args.suite, Path(args.out), shipped, args)
    return 0
