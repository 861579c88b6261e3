"""Choose a training snapshot on the validation suite, never on the test shapes.

A SHAC run writes ``snapshots/policy_<steps>.pt`` at every checkpoint. :func:`select_snapshot`
evaluates each on a suite (default ``validation``: held-out random loops) and picks the one
that loses the target least over the whole suite; ties (equal to 0.01 %) go to the lower mean
|e_H| + |e_V|. The choice is copied to ``best_policy.pt`` and recorded in ``selection.json``.
The criterion is fixed here, before any result is seen, so that it cannot be bent towards one.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from stabletracker.algorithms.common.checkpoint import copy_atomic
from stabletracker.errors import ConfigError
from stabletracker.evaluation.compare import evaluate_policies
from stabletracker.evaluation.rollout import RunSpec


def _score(row: dict[str, Any]) -> tuple[float, float]:
    return round(row["lost_fraction"], 4), row["abs_e_h"] + row["abs_e_v"]


def list_snapshots(run_dir: str | Path) -> list[Path]:
    """The run's snapshot files in training order; ConfigError if there are none."""
    folder = Path(run_dir) / "snapshots"
    snaps = sorted(folder.glob("policy_*.pt"))
    if not snaps:
        raise ConfigError(f"no snapshots in {folder} (SHAC runs write one at every checkpoint)")
    return snaps


def select_snapshot(
    run_dir: str | Path, specs: list[RunSpec], suite: str = "validation", seed: int = 0, progress: bool = True
) -> dict[str, Any]:
    """Evaluate every snapshot of ``run_dir`` on ``specs``; write ``best_policy.pt`` and
    ``selection.json`` there; return the selection record."""
    run = Path(run_dir)
    snaps = list_snapshots(run)
    rows = []
    for k, snap in enumerate(snaps):
        doc = evaluate_policies([str(snap)], specs, suite=suite, seed=seed)
        agg = doc["policies"][0]["aggregate"]
        overall = agg["overall"]
        row = {
            "snapshot": snap.name,
            "global_steps": int(snap.stem.split("_")[-1]),
            "lost_fraction": overall["lost_fraction"],
            "abs_e_h": overall["mae"]["e_H"],
            "abs_e_v": overall["mae"]["e_V"],
            "abs_e_d": overall["mae"]["e_d"],
            "lost_by_speed": {v: g["lost_fraction"] for v, g in agg["per_speed"].items()},
        }
        rows.append(row)
        if progress:
            print(
                f"[{k + 1}/{len(snaps)}] {row['global_steps']:>11,} steps: lost {100 * row['lost_fraction']:5.2f} %, "
                f"|e_H| {row['abs_e_h']:.3f}, |e_V| {row['abs_e_v']:.3f}, |e_d| {row['abs_e_d']:.3f} m",
                file=sys.stderr,
                flush=True,
            )
    best = min(rows, key=_score)
    copy_atomic(run / "snapshots" / best["snapshot"], run / "best_policy.pt")
    record = {
        "suite": suite,
        "seed": seed,
        "runs": len(specs),
        "criterion": "lowest lost fraction over the suite; ties (0.01 %) to the lowest mean |e_H| + |e_V|",
        "best": best,
        "snapshots": rows,
    }
    (run / "selection.json").write_text(json.dumps(record, indent=1))
    return record

