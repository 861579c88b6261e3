"""The robustness bar: the bar's d = 3 m grid flown under what real flight brings, one row per condition.

``eval --suite robust --bar`` (the unseen shapes 8, B, D; d = 3 m; the 4 perspectives; 0.5-3 m/s;
72 runs of 30 s per condition) and ``--suite robust_validation`` (the same grid on the held-out
loops of ``validation_bar``, never 8/B/D: for choosing recipes). Each condition is an ordinary
evaluation with ``--perturb`` keys (evaluation/perturb.py) and a ``--sensor`` spec, so a row is
exactly what ``stabletracker eval --perturb K=V --sensor S`` gives on those runs.

Checks per condition (the issue's bar): never lost at <= 2 m/s; mean lost fraction at 3 m/s
<= 2 % (<= 5 % for the combined worst case); at <= 1.5 m/s mean |e_H| and |e_V| <= 0.10; over
all speeds mean |e_d| <= 0.5 m.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stabletracker.evaluation.bar import (
    FAST_MPS,
    IMAGE_SLOW_MAX,
    LOST_FAST_MAX,
    NEVER_LOST_MPS,
    RANGE_ALL_MAX_M,
    SLOW_MPS,
)
from stabletracker.evaluation.compare import evaluate_policies
from stabletracker.evaluation.spec import RunSpec

COMBINED_LOST_FAST_MAX = 0.05
_TOL = 1e-9


@dataclass(frozen=True)
class Condition:
    """One row of the robustness bar: ``eval --perturb`` items and a ``--sensor`` spec."""

    name: str
    perturb: tuple[str, ...] = ()
    sensor: str = "ideal"
    lost_fast_max: float = LOST_FAST_MAX


ROBUST_CONDITIONS = (
    Condition("nominal"),
    Condition("delay 1 step (30 ms)", ("command_delay_steps=1",)),
    Condition("delay 2 steps (60 ms)", ("command_delay_steps=2",)),
    Condition("motor lag 60 ms", ("motor_time_constant_s=0.06",)),
    Condition("thrust x0.8", ("thrust_scale=0.8",)),
    Condition("mass x1.2", ("mass_scale=1.2",)),
    Condition("wind 3 m/s + gusts 1.5 m/s", ("wind_mps=3", "gust_mps=1.5")),
    Condition("realistic sensor", (), "realistic"),
    Condition(
        "combined: delay 2 + motor 60 ms + thrust x0.85 + realistic sensor",
        ("command_delay_steps=2", "motor_time_constant_s=0.06", "thrust_scale=0.85"),
        "realistic",
        COMBINED_LOST_FAST_MAX,
    ),
)


def _mean(values: list[float]) -> float:
    return sum(values) / len(values) if values else float("nan")


def condition_checks(runs: list[dict[str, Any]], lost_fast_max: float) -> dict[str, Any]:
    """The robustness bar's checks (module docstring) on one condition's ``runs`` (eval JSON)."""
    slow = [r for r in runs if r["speed"] <= SLOW_MPS + _TOL]
    upto2 = [r for r in runs if r["speed"] <= NEVER_LOST_MPS + _TOL]
    fast = [r for r in runs if abs(r["speed"] - FAST_MPS) < _TOL]
    values = {
        "slow (<=1.5 m/s) mean |e_H|": (_mean([r["mae"]["e_H"] for r in slow]), IMAGE_SLOW_MAX),
        "slow (<=1.5 m/s) mean |e_V|": (_mean([r["mae"]["e_V"] for r in slow]), IMAGE_SLOW_MAX),
        "all speeds mean |e_d| (m)": (_mean([r["mae"]["e_d"] for r in runs]), RANGE_ALL_MAX_M),
        "max lost fraction at <=2.0 m/s": (max((r["lost_fraction"] for r in upto2), default=0.0), 0.0),
        "mean lost fraction at 3.0 m/s": (_mean([r["lost_fraction"] for r in fast]), lost_fast_max),
    }
    checks = {k: {"value": v, "limit": lim, "pass": bool(v <= lim)} for k, (v, lim) in values.items()}
    return {"checks": checks, "pass": all(c["pass"] for c in checks.values())}


def evaluate_robust(
    names: list[str], specs: list[RunSpec], suite: str = "robust", seed: int = 0, progress: bool = False,
    allow_airframe_change: bool = False, out_dir: Path | None = None,
    conditions: tuple[Condition, ...] = ROBUST_CONDITIONS, airframe: str | None = None,
) -> dict[str, Any]:  # fmt: skip
    """Every policy in ``names`` on ``specs`` under each condition. Returns ``{"suite", "seed",
    "conditions": [{"name", "perturbation", "sensor", "policies": [{"label", "policy", "runs",
    "bar"}]}]}``; with ``out_dir`` each condition's eval.json lands in ``out_dir/<k>_<name>/``;
    ``airframe``: flown on another airframe than the policies' (see evaluate_policies)."""
    doc: dict[str, Any] = {"suite": suite, "seed": seed, **({"airframe": airframe} if airframe else {}),
                           "conditions": []}
    for k, cond in enumerate(conditions):
        if progress:
            print(f"condition {k + 1}/{len(conditions)}: {cond.name}", file=sys.stderr)
        sub = None if out_dir is None else Path(out_dir) / f"{k}_{_slug(cond.name)}"
        ev = evaluate_policies(names, specs, suite=suite, seed=seed, out_dir=sub, progress=progress,
                               allow_airframe_change=allow_airframe_change, sensor=cond.sensor,
                               perturb=list(cond.perturb), airframe=airframe)  # fmt: skip
        doc["conditions"].append({
            "name": cond.name, "perturbation": ev["perturbation"], "sensor": ev["sensor"],
            "policies": [{"label": e["label"], "policy": e["policy"], "runs": e["runs"],
                          "bar": condition_checks(e["runs"], cond.lost_fast_max)} for e in ev["policies"]],
        })  # fmt: skip
    doc["pass"] = {
        label: all(c["policies"][i]["bar"]["pass"] for c in doc["conditions"])
        for i, label in enumerate(p["label"] for p in doc["conditions"][0]["policies"])
    }
    return doc


def _slug(name: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in name.split(":")[0]).strip("_")


def robust_table(doc: dict[str, Any], label: str) -> list[str]:
    """Markdown rows (header first) of one policy's robustness bar: a row per condition."""
    head = ["| condition | slow \\|e_H\\| | slow \\|e_V\\| | \\|e_d\\| m | lost <=2 m/s (max) | lost 3 m/s | bar |",
            "|---|---|---|---|---|---|---|"]  # fmt: skip
    rows = []
    for cond in doc["conditions"]:
        entry = next(p for p in cond["policies"] if p["label"] == label)
        v = [c["value"] for c in entry["bar"]["checks"].values()]
        mark = "PASS" if entry["bar"]["pass"] else "FAIL"
        rows.append(f"| {cond['name']} | {v[0]:.3f} | {v[1]:.3f} | {v[2]:.2f} | {100 * v[3]:.1f} % | "
                    f"{100 * v[4]:.1f} % | {mark} |")  # fmt: skip
    return head + rows
