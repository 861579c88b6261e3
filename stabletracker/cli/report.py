"""``stabletracker report``: figures and report.md from eval outputs and training runs (stabletracker/report/)."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    rp = sub.add_parser("report", help="figures and report.md from eval outputs and training runs")
    rp.add_argument("inputs", nargs="+", help="eval --out folders and training run folders")
    rp.add_argument("--out", required=True, help="report folder")
    rp.add_argument("--gif", action="store_true", help="also an animated GIF of one run (top + camera view)")
    rp.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from stabletracker.report import build_report

    path = build_report([Path(p) for p in args.inputs], Path(args.out), gif=args.gif)
    print(f"report: {path}")
    return 0
