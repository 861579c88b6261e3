"""The acceptance bar for a shipped tracking policy (issue 3), checked on evaluation runs.

On the unseen shapes 8, B, D at d = 3 m from several perspectives:
* speeds <= 1.5 m/s: mean |e_H| <= 0.10 and mean |e_V| <= 0.10 (the paper's "central 10 %");
* all speeds: mean |e_H|, |e_V| <= 0.15 and mean |e_d| <= 0.5 m;
* never lost at <= 2.0 m/s; lost <= 2 % of the time at 3.0 m/s.
Means are over all runs in each speed group (each run's mean over its 30 s).
"""

from __future__ import annotations

from typing import Any


def _mean(values: list[float]) -> float:
    return sum(values) / len(values) if values else float("nan")


def check_bar(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """``runs``: the ``runs`` list of the eval JSON. Returns checks with values and limits."""
    slow = [r for r in runs if r["speed"] <= 1.5 + 1e-9]
    upto2 = [r for r in runs if r["speed"] <= 2.0 + 1e-9]
    fast = [r for r in runs if abs(r["speed"] - 3.0) < 1e-9]
    checks: dict[str, dict[str, Any]] = {}

    def add(name: str, value: float, limit: float, present: bool) -> None:
        if present:
            checks[name] = {"value": value, "limit": limit, "pass": bool(value <= limit)}

    add("slow (<=1.5 m/s) mean |e_H|", _mean([r["mae"]["e_H"] for r in slow]), 0.10, bool(slow))
    add("slow (<=1.5 m/s) mean |e_V|", _mean([r["mae"]["e_V"] for r in slow]), 0.10, bool(slow))
    add("all speeds mean |e_H|", _mean([r["mae"]["e_H"] for r in runs]), 0.15, bool(runs))
    add("all speeds mean |e_V|", _mean([r["mae"]["e_V"] for r in runs]), 0.15, bool(runs))
    add("all speeds mean |e_d| (m)", _mean([r["mae"]["e_d"] for r in runs]), 0.5, bool(runs))
    add(
        "max lost fraction at <=2.0 m/s",
        max((r["lost_fraction"] for r in upto2), default=0.0),
        0.0,
        bool(upto2),
    )
    add("mean lost fraction at 3.0 m/s", _mean([r["lost_fraction"] for r in fast]), 0.02, bool(fast))
    return {"checks": checks, "pass": all(c["pass"] for c in checks.values())}
