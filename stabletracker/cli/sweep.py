"""``stabletracker sweep``: one SHAC recipe under several seeds (and a grid), with the per-seed bar table."""

from __future__ import annotations

import argparse
import sys

from stabletracker.cli._args import MAX_PROCESSES, run_seconds
from stabletracker.cli._common import command_line
from stabletracker.errors import StableTrackerError


def add_parser(sub) -> None:
    sw = sub.add_parser("sweep", help="train a SHAC recipe under several seeds; per-seed bar table")
    sw.add_argument("--preset", default="quick", help="quick | robust | paper | tiny")
    sw.add_argument("--seeds", default="0-9", help="seeds, e.g. 0-9 or 0,3,5, each once, at most 1000, "
                    "in 0..2**63-1 (default 0-9)")  # fmt: skip
    sw.add_argument("--out", required=True, help="sweep folder: one run folder per trial, sweep.json, SWEEP.md")
    sw.add_argument("--config", help="YAML file of config overrides for every trial (strict keys)")
    sw.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                    help="an override axis; repeat for a grid (every combination x every seed)")
    sw.add_argument("--jobs", type=int, default=1, help="trainings at once with --engine local (default 1)")
    sw.add_argument("--threads", type=int, default=0,
                    help="torch threads per training (default: 2 with --jobs 1, else 1)")
    sw.add_argument("--engine", choices=("local", "ray"), default="local",
                    help="local: process pool on this machine; ray: Ray tasks (pip install 'stabletracker[sweep]')")
    sw.add_argument("--address", help="Ray cluster address (e.g. auto); default: a local Ray instance")
    sw.add_argument("--snapshots", action="store_true",
                    help="also check every snapshot: first passing agent-steps and wall time (time to bar)")
    sw.add_argument("--duration", type=run_seconds, help="cut every bar run to this many seconds (smoke tests)")
    sw.add_argument("overrides", nargs="*", help="key=value overrides for every trial")
    sw.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from stabletracker.config import apply_overrides, load_yaml
    from stabletracker.sweep import parse_seeds, run_sweep

    if not (1 <= args.jobs <= MAX_PROCESSES and 0 <= args.threads <= MAX_PROCESSES):
        raise StableTrackerError(f"--jobs must be in 1..{MAX_PROCESSES} and --threads in 0..{MAX_PROCESSES}, "
                                 f"got {args.jobs} and {args.threads}")  # fmt: skip
    threads = args.threads or (2 if args.jobs == 1 else 1)
    overrides = apply_overrides(load_yaml(args.config) if args.config else {}, args.overrides)
    doc = run_sweep(args.preset, parse_seeds(args.seeds), Path(args.out), overrides, args.grid, args.jobs,
                    threads, args.engine, args.address, args.snapshots, command_line(sys.argv[1:]),
                    args.duration)  # fmt: skip
    print((Path(args.out) / "SWEEP.md").read_text())
    print(f"{doc['passed']}/{len(doc['trials'])} trials pass the bar; wrote {args.out}/sweep.json and SWEEP.md")
    return 0
