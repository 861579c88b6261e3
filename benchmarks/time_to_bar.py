"""Env steps and wall time until a training run's test-mode metrics first meet the bar.

``python benchmarks/time_to_bar.py RUN_DIR [RUN_DIR ...]`` reads each run's ``metrics.csv`` (SHAC,
PPO and SAC log the same ``eval/*`` tags) and prints, per run, the first test-mode evaluation at
which mean |e_H| <= 0.10, mean |e_V| <= 0.10, mean |e_d| <= 0.5 m and the lost fraction <= 2 %.

Test mode flies the deterministic policy on 16 held-out random loops (drawn like the run's
training loops, e.g. 0.5-5 m/s at the quick preset; never the 8/B/D shapes) for ``test_steps``
control steps, so this is a proxy of the acceptance bar, which is measured on 8/B/D by
``stabletracker eval --bar`` (or ``stabletracker ship``) on one policy; SHAC runs keep a snapshot
per checkpoint (``snapshots/``) that can be checked the same way. Wall time is step / the run's
cumulative agent-steps/s at that point (exact for a run that was not resumed).

``--snapshots`` re-runs test mode on each of a SHAC run's snapshots with the current code instead
of reading the logged numbers (runs logged before 2026-12-14 23:10 UTC flew test mode from the
training task's starts, banked up to 90 deg at the quick preset, which adds the recovery
transients; test mode now always starts level, like the bar).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

LIMITS = {"eval/abs_e_h": 0.10, "eval/abs_e_v": 0.10, "eval/abs_e_d": 0.5, "eval/lost_fraction": 0.02}


def first_pass(metrics_csv: Path) -> tuple[int, float, dict[str, float]] | None:
    rows: dict[int, dict[str, float]] = {}
    with open(metrics_csv, newline="") as f:
        for row in csv.DictReader(f):
            rows.setdefault(int(row["step"]), {})[row["tag"]] = float(row["value"])
    for step in sorted(rows):
        vals = rows[step]
        if _passes(vals):
            sps = vals.get("charts/agent_steps_per_s", float("nan"))
            return step, step / sps, vals
    return None


def _passes(vals: dict[str, float]) -> bool:
    return all(tag in vals for tag in LIMITS) and all(vals[t] <= lim for t, lim in LIMITS.items())


def first_pass_snapshots(run: Path) -> tuple[int, float, dict[str, float]] | None:
    """Test mode re-run on each snapshot of ``run`` in training order; the first that passes."""
    import torch
    import yaml

    from stabletracker.algorithms.common.policy import LearnedPolicy
    from stabletracker.algorithms.runner import test_mode
    from stabletracker.config import from_dict
    from stabletracker.evaluation.select import list_snapshots
    from stabletracker.task import TaskConfig

    steps = int(yaml.safe_load((run / "config.yaml").read_text()).get("test_steps", 300))
    sps: dict[int, float] = {}
    with open(run / "metrics.csv", newline="") as f:
        for row in csv.DictReader(f):
            if row["tag"] == "charts/agent_steps_per_s":
                sps[int(row["step"])] = float(row["value"])
    for snap in list_snapshots(run):
        policy = LearnedPolicy.load(snap)
        vals = test_mode(policy.actor, from_dict(TaskConfig, policy.task), steps, torch.device("cpu"))
        step = int(snap.stem.split("_")[-1])
        print(f"  {snap.name}: " + ", ".join(f"{t.split('/')[1]} {vals[t]:.3f}" for t in LIMITS), flush=True)
        if _passes(vals):
            near = min(sps, key=lambda k: abs(k - step)) if sps else None
            return step, step / sps[near] if near is not None else float("nan"), vals
    return None


def main(argv: list[str]) -> int:
    snapshots = "--snapshots" in argv
    argv = [a for a in argv if a != "--snapshots"]
    if not argv:
        print(__doc__)
        return 2
    for run in map(Path, argv):
        path = run / "metrics.csv"
        if not path.is_file():
            print(f"error: {path} not found", file=sys.stderr)
            return 2
        hit = first_pass_snapshots(run) if snapshots else first_pass(path)
        if hit is None:
            print(f"{run}: test-mode bar never met")
            continue
        step, wall_s, vals = hit
        figures = ", ".join(f"{t.split('/')[1]} {vals[t]:.3f}" for t in LIMITS)
        print(f"{run}: test-mode bar first met at {step:,} agent-steps, ~{wall_s / 60:.1f} min ({figures})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
