"""RotorPy evaluation over 1 and 2 processes (issue: the second simulator at scale).

``python benchmarks/rotorpy_scaling.py [--runs N] [--duration S] [--workers 1 2]`` evaluates the
shipped quick policy on the first N runs of the bar suite in RotorPy, once per worker count, and
prints each wall time, the speed-up over one process and this machine's dense matmul GFLOP/s
(machines differ ~10x). A figure only when nothing else runs on the machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from stabletracker.bench import matmul_gflops
from stabletracker.evaluation.compare import evaluate_policies
from stabletracker.evaluation.suites import suite_specs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=168, help="runs of the bar suite (default: all 168)")
    ap.add_argument("--duration", type=float, default=30.0, help="seconds per run (default 30)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--policy", default="checkpoints/shac_quick")
    args = ap.parse_args()
    specs = [dataclasses.replace(s, duration_s=args.duration) for s in suite_specs("bar")[: args.runs]]
    print(f"matmul: {matmul_gflops():.0f} GFLOP/s; {len(specs)} bar runs of {args.duration:g} s in RotorPy", flush=True)
    base = None
    for k in args.workers:
        t0 = time.perf_counter()
        evaluate_policies([args.policy], specs, suite="bar", sim="rotorpy", workers=k)
        wall = time.perf_counter() - t0
        base = base or wall
        print(f"workers {k}: {wall:.1f} s wall, speed-up {base / wall:.2f}x over {args.workers[0]}", flush=True)


if __name__ == "__main__":
    main()
