"""``stabletracker flylog``: the summary (and a plot) of a ``fly --log`` file (stabletracker/deploy/log.py)."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    f = sub.add_parser("flylog", help="summarise (and plot) a flight log written by `fly --log`")
    f.add_argument("log", help="the JSON-lines flight log")
    f.add_argument("--plot", help="also write actions, thrust and latency over time to this PNG")
    f.add_argument("--force", action="store_true", help="replace the --plot file if it exists")
    f.set_defaults(func=run, output_files={"plot": "--plot"})


def run(args: argparse.Namespace) -> int:
    from stabletracker.deploy.log import plot_log, summarize_log

    s = summarize_log(args.log)
    print(f"{s['cycles']} cycles over {s['duration_s']:.2f} s (vehicle time)")
    if s["cycles"]:
        print(f"loop latency p50 {s['latency_p50_ms']:.2f} ms, p99 {s['latency_p99_ms']:.2f} ms")
    for name, (p50, p99) in s["stages"].items():
        print(f"  {name}: p50 {p50:.3f} ms, p99 {p99:.3f} ms")
    for line in s["events"]:
        print(f"event: {line}")
    if args.plot:
        plot_log(args.log, args.plot)
        print(f"wrote {args.plot}")
    return 0
