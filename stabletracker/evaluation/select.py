"""Choose a training snapshot on held-out suites, never on the test shapes.

A SHAC run writes ``snapshots/policy_<steps>.pt`` at every checkpoint. :func:`select_snapshot`
evaluates each on one or more suites (default :data:`SELECTION_SUITES`: ``validation``, held-out
random loops, and ``recovery``, the same loops from banked starts) and picks the one whose lost
fraction, averaged over the suites with equal weight, is lowest; ties (equal to 0.01 %) go to the
lower mean |e_H| + |e_V| over the suites. The choice is copied to ``best_policy.pt`` and recorded
in ``selection.json``. The criterion is fixed here, before any result is seen, so that it cannot
be bent towards one.

Why two suites: the validation loops alone never provoked the flip that lost the target on D;
the recovery suite does (the policy shipped before it lost every 75-degree start), and a policy
that cannot recover from a bank is one overshoot away from losing the target.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from stabletracker.algorithms.common.checkpoint import copy_atomic
from stabletracker.errors import ConfigError
from stabletracker.evaluation.compare import evaluate_policies
from stabletracker.evaluation.output import results_json
from stabletracker.evaluation.spec import RunSpec
from stabletracker.evaluation.suites import suite_runs

SELECTION_SUITES = ("validation", "recovery")
CRITERION = (
    "lowest lost fraction averaged over the suites (equal weight); ties (0.01 %) to the lowest mean |e_H| + |e_V|"
)


def _score(row: dict[str, Any]) -> tuple[float, float]:
    return round(row["lost_fraction"], 4), row["abs_e_h"] + row["abs_e_v"]


def list_snapshots(run_dir: str | Path) -> list[Path]:
    """The run's snapshot files in training order; ConfigError if there are none."""
    folder = Path(run_dir) / "snapshots"
    snaps = sorted(folder.glob("policy_*.pt"))
    if not snaps:
        raise ConfigError(f"no snapshots in {folder} (SHAC runs write one at every checkpoint)")
    return snaps


def score_policy(policy: str, suites: dict[str, list[RunSpec]], seed: int = 0) -> dict[str, Any]:
    """One policy's selection row: per suite its lost fraction, mean |e_H|, |e_V|, |e_d| and lost
    fraction per speed; overall the means of those over the suites (``lost_fraction`` is the
    score)."""
    per_suite = {}
    for name, specs in suites.items():
        agg = evaluate_policies([policy], specs, suite=name, seed=seed)["policies"][0]["aggregate"]
        overall = agg["overall"]
        per_suite[name] = {
            "runs": len(specs),
            "lost_fraction": overall["lost_fraction"],
            "abs_e_h": overall["mae"]["e_H"],
            "abs_e_v": overall["mae"]["e_V"],
            "abs_e_d": overall["mae"]["e_d"],
            "lost_by_speed": {v: g["lost_fraction"] for v, g in agg["per_speed"].items()},
        }
    mean = lambda k: sum(s[k] for s in per_suite.values()) / len(per_suite)  # noqa: E731
    return {
        "lost_fraction": mean("lost_fraction"),
        "abs_e_h": mean("abs_e_h"),
        "abs_e_v": mean("abs_e_v"),
        "abs_e_d": mean("abs_e_d"),
        "suites": per_suite,
    }


def select_snapshot(
    run_dir: str | Path, suites: dict[str, list[RunSpec]], seed: int = 0, progress: bool = True
) -> dict[str, Any]:
    """Evaluate every snapshot of ``run_dir`` on ``suites`` (name -> runs); write
    ``best_policy.pt`` and ``selection.json`` there; return the selection record."""
    if not suites:
        raise ConfigError("selection needs at least one suite")
    run = Path(run_dir)
    snaps = list_snapshots(run)
    rows = []
    for k, snap in enumerate(snaps):
        steps = int(snap.stem.split("_")[-1])
        row = {"snapshot": snap.name, "global_steps": steps, **score_policy(str(snap), suites, seed)}
        rows.append(row)
        if progress:
            parts = ", ".join(f"{n} {100 * s['lost_fraction']:5.2f} %" for n, s in row["suites"].items())
            print(
                f"[{k + 1}/{len(snaps)}] {row['global_steps']:>11,} steps: lost {100 * row['lost_fraction']:5.2f} % "
                f"({parts}), |e_H| {row['abs_e_h']:.3f}, |e_V| {row['abs_e_v']:.3f}",
                file=sys.stderr,
                flush=True,
            )
    best = min(rows, key=_score)
    record = {
        "suites": list(suites),
        "seed": seed,
        "runs": sum(len(s) for s in suites.values()),
        "criterion": CRITERION,
        "best": best,
        "snapshots": rows,
    }
    text = results_json(record)  # a non-finite figure fails before best_policy.pt is written
    copy_atomic(run / "snapshots" / best["snapshot"], run / "best_policy.pt")
    (run / "selection.json").write_text(text)
    return record


def select_best(
    run_dir: str | Path, seed: int = 0, max_runs: int | None = None, duration_s: float | None = None
) -> dict[str, Any]:
    """:func:`select_snapshot` on :data:`SELECTION_SUITES` (``max_runs`` / ``duration_s`` cut them,
    for smoke tests); fails before the first evaluation when the run has no snapshots."""
    list_snapshots(run_dir)  # fail before the first evaluation
    # Always the held-out suites: choosing on a suite with 8/B/D would tune on the test shapes.
    suites = {name: suite_runs(name, max_runs, duration_s) for name in SELECTION_SUITES}
    sizes = " and ".join(f"{name} ({len(s)} runs x {s[0].duration_s:g} s)" for name, s in suites.items())
    print(f"selecting on {sizes} per snapshot", file=sys.stderr)
    return select_snapshot(run_dir, suites, seed=seed)
