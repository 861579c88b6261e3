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
        if all(tag in vals for tag in LIMITS) and all(vals[t] <= lim for t, lim in LIMITS.items()):
            sps = vals.get("charts/agent_steps_per_s", float("nan"))
            return step, step / sps, vals
    return None


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__)
        return 2
    for run in map(Path, argv):
        path = run / "metrics.csv"
        if not path.is_file():
            print(f"error: {path} not found", file=sys.stderr)
            return 2
        hit = first_pass(path)
        if hit is None:
            print(f"{run}: test-mode bar never met")
            continue
        step, wall_s, vals = hit
        figures = ", ".join(f"{t.split('/')[1]} {vals[t]:.3f}" for t in LIMITS)
        print(f"{run}: test-mode bar first met at {step:,} agent-steps, ~{wall_s / 60:.1f} min ({figures})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
