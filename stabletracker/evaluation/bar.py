"""The acceptance bar for a shipped tracking policy, checked on evaluation runs (the ``bar`` suite).

On the unseen shapes 8, B, D from several perspectives. At the paper's d = 3 m (issue 3):
* speeds <= 1.5 m/s: mean |e_H| <= 0.10 and mean |e_V| <= 0.10 (the paper's "central 10 %");
* all speeds: mean |e_H|, |e_V| <= 0.15 and mean |e_d| <= 0.5 m;
* never lost at <= 2.0 m/s; lost <= 2 % of the time at 3.0 m/s.
At every other distance in the runs (the recipe issue: 1.5 and 4.5 m):
* speeds <= 1.5 m/s: mean |e_d| <= 0.3 m, mean |e_H| <= 0.10, mean |e_V| <= 0.10;
* never lost at <= 2.0 m/s.
With ``centring=True`` (the distance-conditioned recipe): slow mean |e_V| <= 0.05 at d = 3 m.
Ours, at every distance, where the runs record it (``motion``, evaluation/output.py): speeds
<= 1.5 m/s: mean speed relative to the target <= 1.5 m/s. A tracker that orbits the target keeps
it centred at the right range and passes every other check (docs/evaluation.md, "Orbits").
Means are over all runs in each group (each run's mean over its duration). Runs without a
``distance`` key count as d = 3 m (eval documents before distances were recorded).
"""

from __future__ import annotations

from typing import Any

NOMINAL_DISTANCE_M = 3.0
SLOW_MPS, NEVER_LOST_MPS, FAST_MPS = 1.5, 2.0, 3.0
IMAGE_SLOW_MAX, IMAGE_ALL_MAX = 0.10, 0.15
RANGE_ALL_MAX_M, LOST_FAST_MAX = 0.5, 0.02
RANGE_SLOW_OTHER_D_MAX_M = 0.3
CENTRED_E_V_MAX = 0.05
# Slow runs' mean speed relative to the target, per distance: following policies 0.36-1.27 m/s,
# orbiting ones 1.41-6.0 m/s (one orbiter's 1.41 at 4.5 m under the line): a spread, so the line
# is a judgement (docs/evaluation.md, "Orbits").
REL_SPEED_SLOW_MAX_MPS = 1.5
_TOL = 1e-9


def _mean(values: list[float]) -> float:
    return sum(values) / len(values) if values else float("nan")


def _distance(run: dict[str, Any]) -> float:
    return float(run.get("distance", NOMINAL_DISTANCE_M))


def check_bar(runs: list[dict[str, Any]], centring: bool = False) -> dict[str, Any]:
    """``runs``: the ``runs`` list of the eval JSON. Returns checks with values and limits."""
    checks: dict[str, dict[str, Any]] = {}

    def add(name: str, value: float, limit: float, present: bool) -> None:
        if present:
            checks[name] = {"value": value, "limit": limit, "pass": bool(value <= limit)}

    def mae(group: list[dict[str, Any]], key: str) -> float:
        return _mean([r["mae"][key] for r in group])

    for d in sorted({_distance(r) for r in runs}):
        at_d = [r for r in runs if abs(_distance(r) - d) < _TOL]
        slow = [r for r in at_d if r["speed"] <= SLOW_MPS + _TOL]
        upto2 = [r for r in at_d if r["speed"] <= NEVER_LOST_MPS + _TOL]
        fast = [r for r in at_d if abs(r["speed"] - FAST_MPS) < _TOL]
        # Names at d = 3 m are those of the original bar, so older records still compare.
        tag = "" if abs(d - NOMINAL_DISTANCE_M) < _TOL else f"d {d:g} m: "
        add(f"{tag}slow (<=1.5 m/s) mean |e_H|", mae(slow, "e_H"), IMAGE_SLOW_MAX, bool(slow))
        add(f"{tag}slow (<=1.5 m/s) mean |e_V|", mae(slow, "e_V"), IMAGE_SLOW_MAX, bool(slow))
        if tag:
            add(f"{tag}slow (<=1.5 m/s) mean |e_d| (m)", mae(slow, "e_d"), RANGE_SLOW_OTHER_D_MAX_M, bool(slow))
        else:
            add("all speeds mean |e_H|", mae(at_d, "e_H"), IMAGE_ALL_MAX, bool(at_d))
            add("all speeds mean |e_V|", mae(at_d, "e_V"), IMAGE_ALL_MAX, bool(at_d))
            add("all speeds mean |e_d| (m)", mae(at_d, "e_d"), RANGE_ALL_MAX_M, bool(at_d))
            add("mean lost fraction at 3.0 m/s", _mean([r["lost_fraction"] for r in fast]), LOST_FAST_MAX, bool(fast))
            if centring:
                add("centred: slow (<=1.5 m/s) mean |e_V|", mae(slow, "e_V"), CENTRED_E_V_MAX, bool(slow))
        moving = [r["motion"]["rel_speed_mps"] for r in slow if "motion" in r]
        add(f"{tag}no orbit: slow (<=1.5 m/s) mean speed relative to the target (m/s)", _mean(moving),
            REL_SPEED_SLOW_MAX_MPS, bool(slow) and len(moving) == len(slow))  # fmt: skip
        add(
            f"{tag}max lost fraction at <=2.0 m/s",
            max((r["lost_fraction"] for r in upto2), default=0.0),
            0.0,
            bool(upto2),
        )
    return {"checks": checks, "pass": all(c["pass"] for c in checks.values())}
