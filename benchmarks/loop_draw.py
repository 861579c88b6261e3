"""Wall time of drawing a training run's random loops, with and without the held-out shape check's bound.

``python benchmarks/loop_draw.py [--scenes 128] [--repeats 5]`` draws the quick preset's
``--scenes`` loops (its path ranges, seed 0) ``--repeats`` times each way, alternating: as the
trainer does (``holdout_distance`` compares the full outlines only for the variants of B and D
whose lower bound is below the check's 0.15), and with every variant compared in full
(``exact_below=inf``: the comparisons the check made before 2026-12-25, plus the bound's own
cost). Both give the same loops (the script checks it); it prints the median of each, their
ratio and this machine's dense matmul GFLOP/s. A training draws its loops at every start and
every re-draw of its scenes. A figure only when nothing else runs on the machine.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import torch

import stabletracker.targets.random_paths as random_paths
from stabletracker.bench import matmul_gflops
from stabletracker.task.presets import quick_task


def draw(scenes: int, cfg: random_paths.RandomPathConfig):
    t0 = time.perf_counter()
    loops = random_paths.random_closed_splines(scenes, torch.Generator().manual_seed(0), cfg)
    return time.perf_counter() - t0, loops


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=128)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    cfg = quick_task().paths
    fast = random_paths.holdout_distance
    full = lambda xy, _exact_below: fast(xy, math.inf)  # noqa: E731
    times: dict[str, list[float]] = {"bound": [], "full": []}
    draw(4, cfg)  # the variants' tables and scipy's first calls
    for _ in range(args.repeats):
        for name, check in (("bound", fast), ("full", full)):
            random_paths.holdout_distance = check
            seconds, loops = draw(args.scenes, cfg)
            times[name].append(seconds)
            if name == "bound":
                reference = loops
            elif not torch.equal(loops.pos_w, reference.pos_w):
                raise SystemExit("error: the two checks drew different loops")
    random_paths.holdout_distance = fast
    bound, whole = statistics.median(times["bound"]), statistics.median(times["full"])
    print(f"{args.scenes} loops (quick preset's ranges, seed 0), median of {args.repeats}, "
          f"matmul {matmul_gflops():.0f} GFLOP/s")  # fmt: skip
    print(f"  bound (as trained): {bound:.2f} s   every variant in full: {whole:.2f} s   ratio {whole / bound:.2f}x")


if __name__ == "__main__":
    main()
