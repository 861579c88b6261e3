"""Wall time of the planning baseline on the paper's evaluation grid.

``python benchmarks/planner_grid.py`` runs all 216 runs (trajectories 8, B, D x speeds 0.5..3.0
m/s x perspectives 0/90/180/270 deg x distances 1.5/3.0/4.5 m, 30 s each) as one batch, as
``stabletracker eval --policy planner`` does, and prints the wall time, simulated seconds per wall
second, the replanning latency and L-BFGS iterations, the solver failures and the tracking errors.
``--subset N`` runs N runs spread evenly over the grid (and prints a linear extrapolation of the
full grid's time: agents x duration, an upper bound as long as a batch costs at most its size);
``--duration S`` shortens every run.
"""

from __future__ import annotations

import argparse
import datetime
import os
import time

import numpy as np
import torch

from stabletracker.baselines.planner import LbfgsConfig, PlannerConfig, PlannerPolicy
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec

TRAJECTORIES = ("8", "B", "D")
SPEEDS_MPS = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
PERSPECTIVES_DEG = (0, 90, 180, 270)
DISTANCES_M = (1.5, 3.0, 4.5)


def grid(duration_s: float) -> list[RunSpec]:
    """The 216 runs of the paper grid, in the order the evaluation uses."""
    return [RunSpec(t, v, d, p, duration_s) for t in TRAJECTORIES for v in SPEEDS_MPS
            for p in PERSPECTIVES_DEG for d in DISTANCES_M]


def subset(specs: list[RunSpec], n: int) -> list[RunSpec]:
    """``n`` runs spread evenly over the grid (every trajectory, speed and distance gets some)."""
    if n >= len(specs):
        return specs
    idx = np.unique(np.linspace(0, len(specs) - 1, n).round().astype(int))
    return [specs[i] for i in idx]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subset", type=int, default=0, help="run only N runs spread over the grid (0: all 216)")
    ap.add_argument("--duration", type=float, default=30.0, help="seconds simulated per run")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--max-iterations", type=int, default=None, help="L-BFGS iteration cap (default: config's)")
    ap.add_argument("--per-run", action="store_true", help="print every run's errors and iterations")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    full = grid(args.duration)
    specs = subset(full, args.subset) if args.subset else full
    cfg = PlannerConfig()
    if args.max_iterations is not None:
        cfg = PlannerConfig(lbfgs=LbfgsConfig(max_iterations=args.max_iterations))
    policy = PlannerPolicy(cfg)
    print(f"{datetime.datetime.now().isoformat(timespec='seconds')}  load average {os.getloadavg()[0]:.2f}  "
          f"{len(specs)} runs x {args.duration:g} s, {args.threads} thread(s)")
    tic = time.perf_counter()
    res = evaluate(policy, specs, seed=0)
    wall = time.perf_counter() - tic
    st = policy.stats()
    sim = len(specs) * args.duration
    print(f"wall {wall:.1f} s   sim {sim / wall:.2f} agent-s/s ({args.duration / wall:.3f} batch-s/s)")
    if len(specs) < len(full) or args.duration < 30.0:
        est = wall * (len(full) / len(specs)) * (30.0 / args.duration)
        print(f"full grid (216 x 30 s) extrapolated linearly: {est / 60:.1f} min")
    lat, its = st["latency_ms"], st["iterations"]
    print(f"replans {st['replans']}  latency ms median {lat['median']:.1f}  p99 {lat['p99']:.1f}  max {lat['max']:.1f}")
    print(f"iterations per solve median {its['median']:.0f}  p99 {its['p99']:.0f}  max {its['max']:.0f}  "
          f"evaluations per replan {st['evaluations_per_replan']:.1f}")
    print(f"failures {st['failures']}  stalled {st['stalled']}")
    summary = res.summary()
    e_d = np.array([r["mae"]["e_d"] for r in summary])
    e_v = np.array([r["mae"]["e_V"] for r in summary])
    lost = np.array([r["lost_fraction"] for r in summary])
    print(f"tracking: mean |e_d| {e_d.mean():.4f} m  mean |e_V| {e_v.mean():.4f}  mean lost {lost.mean():.4f}")
    if args.per_run:
        for spec, r, pr in zip(specs, summary, st["per_run"], strict=True):
            print(f"  {spec.trajectory} v={spec.speed_mps:.1f} d={spec.distance_m:.1f} p={spec.perspective_deg:3.0f}"
                  f"  e_d {r['mae']['e_d']:.4f}  e_V {r['mae']['e_V']:.4f}  lost {r['lost_fraction']:.3f}"
                  f"  it med {pr['iterations_median']:.0f} max {pr['iterations_max']:.0f}"
                  f"  ms med {pr['latency_ms']['median']:.0f} p99 {pr['latency_ms']['p99']:.0f}"
                  f"  nc {pr['not_converged']}  nf {pr['non_finite']}")


if __name__ == "__main__":
    main()
