"""The paper's claims (the paper's Sec. IV-V; docs/sources.md) as small pure rules on measured numbers.

Each rule takes plain numbers (measured by :mod:`stabletracker.report.evidence`) and returns a
:class:`Verdict` whose ``detail`` states the numbers it was based on. The rule itself is in the
docstring. Missing inputs give "not testable with these inputs".
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.stats import rankdata

HOLDS, FAILS, PARTLY, UNTESTABLE = "holds", "does not hold", "partly", "not testable with these inputs"


class Verdict(NamedTuple):
    claim: str  # "C1" ...
    title: str
    verdict: str
    detail: str


def f3(x: float) -> str:
    """Number with 3 decimals (large values grouped, NaN as "n/a")."""
    if x is None or not math.isfinite(x):
        return "n/a"
    return f"{x:,.0f}" if abs(x) >= 1e4 else f"{x:.3f}"


TITLES = {
    "C1": "ours keeps the target in the central 10 % of the image",
    "C2": "the planner has a vertical bias of about 0.5 and >= 2x worse short-term stability",
    "C3": "PPO fails at 3 m/s on trajectory D (e_V > 1)",
    "C4": "errors grow with speed",
    "C5": "curvature matters more than speed",
    "C6": "3.0 m is the best tracking distance",
    "C7": "ours keeps tracking through the sudden 0.5 -> 4.0 -> 0.5 m/s test",
    "C8": "coordinated descent when the target brakes, ascent when it accelerates",
}


def untestable(claim: str, why: str) -> Verdict:
    return Verdict(claim, TITLES[claim], UNTESTABLE, why)


def c1_central(mae_by_speed: dict[float, tuple[float, float]]) -> Verdict:
    """C1: ours' mean |e_H| <= 0.10 and mean |e_V| <= 0.10 in every speed group -> holds; only in the
    groups at speeds <= 1.5 m/s -> partly; otherwise does not hold.

    ``mae_by_speed[speed] = (mean |e_H|, mean |e_V|)``.
    """
    if not mae_by_speed:
        return untestable("C1", "no per-speed results for ours")
    ok = {s: h <= 0.10 and v <= 0.10 for s, (h, v) in mae_by_speed.items()}
    slow = [s for s in ok if s <= 1.5 + 1e-9]
    if all(ok.values()):
        verdict = HOLDS
    elif slow and all(ok[s] for s in slow):
        verdict = PARTLY
    else:
        verdict = FAILS
    nums = "; ".join(f"{s:g} m/s: |e_H| {f3(h)}, |e_V| {f3(v)}" for s, (h, v) in sorted(mae_by_speed.items()))
    return Verdict("C1", TITLES["C1"], verdict, f"threshold 0.10 on both; {nums}")


def c2_planner(
    planner_mean_ev: float, ours_mean_ev: float, planner_std_hv: tuple[float, float], ours_std_hv: tuple[float, float]
) -> Verdict:
    """C2, two parts. Bias: the planner's mean signed e_V (visible frames, d = 3 m) lies in
    [0.3, 0.7] and ours' |mean e_V| is smaller. Stability: the planner's mean 0.5 s window std is
    >= 2x ours on both e_H and e_V. Both parts -> holds, one -> partly, none -> does not hold.
    """
    bias = 0.3 <= planner_mean_ev <= 0.7 and abs(ours_mean_ev) < abs(planner_mean_ev)
    ratios = [p / o if o > 0 else math.inf for p, o in zip(planner_std_hv, ours_std_hv, strict=True)]
    stab = all(r >= 2.0 for r in ratios)
    verdict = HOLDS if bias and stab else PARTLY if bias or stab else FAILS
    detail = (
        f"bias part {'holds' if bias else 'does not hold'}: planner mean e_V {f3(planner_mean_ev)} "
        f"(band [0.3, 0.7]; positive = target below centre), ours {f3(ours_mean_ev)}; "
        f"stability part {'holds' if stab else 'does not hold'}: window std e_H planner {f3(planner_std_hv[0])} "
        f"vs ours {f3(ours_std_hv[0])} (x{f3(ratios[0])}), e_V {f3(planner_std_hv[1])} vs {f3(ours_std_hv[1])} "
        f"(x{f3(ratios[1])}), need x2 on both"
    )
    return Verdict("C2", TITLES["C2"], verdict, detail)


def fails_at(mae_ev: float, lost_fraction: float) -> bool:
    """A policy "fails" a run group: mean |e_V| > 0.9 or the target lost more than half the time."""
    return mae_ev > 0.9 or lost_fraction > 0.5


def c3_ppo_fails(ppo: tuple[float, float], ours: tuple[float, float] | None) -> Verdict:
    """C3: on D at 3.0 m/s (d = 3 m) PPO fails (:func:`fails_at`) and ours does not -> holds; both
    fail -> partly; PPO does not fail -> does not hold. Our e_V is clipped at 1 (lost frames count as
    |e| = 1), so the paper's "e_V > 1" maps to the target at the image edge or lost.

    Each argument is (mean |e_V|, lost fraction).
    """
    ppo_fails = fails_at(*ppo)
    ours_fails = fails_at(*ours) if ours is not None else False
    verdict = FAILS if not ppo_fails else PARTLY if ours_fails else HOLDS
    detail = f"PPO mean |e_V| {f3(ppo[0])}, lost {f3(100 * ppo[1])} %"
    if ours is not None:
        detail += f"; ours mean |e_V| {f3(ours[0])}, lost {f3(100 * ours[1])} %"
    detail += "; fail = mean |e_V| > 0.9 or lost > 50 % (e_V is bounded at 1: lost frames count as 1)"
    return Verdict("C3", TITLES["C3"], verdict, detail)


def spearman(x: list[float], y: list[float]) -> float:
    """Rank correlation (ties get average ranks); NaN if either side is constant."""
    rx, ry = rankdata(x), rankdata(y)
    if np.std(rx) == 0 or np.std(ry) == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


def c4_speed_trend(value_by_speed: dict[float, float]) -> Verdict:
    """C4: ours' mean (|e_H| + |e_V|) per speed: the value at the highest speed exceeds the value at
    the lowest and the Spearman rank correlation with speed is >= 0.8 -> holds; one of the two ->
    partly; neither -> does not hold. Needs at least three speeds.
    """
    if len(value_by_speed) < 3:
        return untestable("C4", f"needs >= 3 speeds for ours, have {len(value_by_speed)}")
    speeds = sorted(value_by_speed)
    vals = [value_by_speed[s] for s in speeds]
    rho = spearman(speeds, vals)
    grows = vals[-1] > vals[0]
    monotone = math.isfinite(rho) and rho >= 0.8
    verdict = HOLDS if grows and monotone else PARTLY if grows or monotone else FAILS
    nums = ", ".join(f"{s:g}: {f3(v)}" for s, v in zip(speeds, vals, strict=True))
    detail = f"mean |e_H|+|e_V| by speed [m/s] {nums}; Spearman {f3(rho)} (need >= 0.8)"
    return Verdict("C4", TITLES["C4"], verdict, detail)


def c5_curvature(value: dict[tuple[str, float], float]) -> Verdict:
    """C5: on ours' stability s = std(e_H) + std(e_V) per (trajectory, speed), the mean over speeds of
    the range across trajectories (the curvature effect) exceeds the mean over trajectories of the
    range across speeds (the speed effect) -> holds, else does not hold. Needs >= 2 trajectories and
    >= 2 speeds on the full grid.
    """
    trajs = sorted({k[0] for k in value})
    speeds = sorted({k[1] for k in value})
    if len(trajs) < 2 or len(speeds) < 2:
        return untestable("C5", f"needs >= 2 trajectories and >= 2 speeds, have {len(trajs)} and {len(speeds)}")
    grid = np.array([[value.get((t, s), np.nan) for s in speeds] for t in trajs])
    across_traj = float(np.nanmean(np.nanmax(grid, 0) - np.nanmin(grid, 0)))
    across_speed = float(np.nanmean(np.nanmax(grid, 1) - np.nanmin(grid, 1)))
    verdict = HOLDS if across_traj > across_speed else FAILS
    detail = (
        f"stability s = std e_H + std e_V (0.5 s window); mean range across trajectories {', '.join(trajs)} at "
        f"fixed speed {f3(across_traj)} vs mean range across speeds {speeds[0]:g}-{speeds[-1]:g} m/s at fixed "
        f"trajectory {f3(across_speed)}"
    )
    return Verdict("C5", TITLES["C5"], verdict, detail)


def c6_best_distance(
    value_by_distance: dict[float, float], ed_by_distance: dict[float, float] | None = None
) -> Verdict:
    """C6: ours' mean (|e_H| + |e_V|) at d = 3.0 m is the lowest of all distances -> holds; lower
    than some but not all -> partly; lower than none -> does not hold. Needs 3.0 m and another.

    With ``ed_by_distance`` (ours' mean |e_d| per distance): if at every d != 3 m the mean |e_d|
    is at least half of |d - 3|, the policy does not fly the distance asked for (our policies are
    trained at 3 m and do not observe d), so the comparison only varies the start distance and a
    "holds" becomes "partly", with the numbers.
    """
    if 3.0 not in value_by_distance or len(value_by_distance) < 2:
        return untestable("C6", f"needs d = 3.0 m and another distance, have {sorted(value_by_distance)}")
    v3 = value_by_distance[3.0]
    others = [v for d, v in value_by_distance.items() if d != 3.0]
    beats = sum(v3 < v for v in others)
    verdict = HOLDS if beats == len(others) else PARTLY if beats else FAILS
    nums = ", ".join(f"{d:g} m: {f3(v)}" for d, v in sorted(value_by_distance.items()))
    detail = f"mean |e_H|+|e_V| by distance {nums}"
    if ed_by_distance:
        off = {d: e for d, e in ed_by_distance.items() if d != 3.0}
        if off and all(e >= 0.5 * abs(d - 3.0) for d, e in off.items()):
            verdict = PARTLY if verdict == HOLDS else verdict
            eds = ", ".join(f"{d:g} m: {f3(e)}" for d, e in sorted(ed_by_distance.items()))
            detail += (f"; but ours does not fly the asked distance (mean |e_d| {eds}): trained at 3 m "
                       "without d in its observation, it keeps ~3 m, so only the start distance varied")
    return Verdict("C6", TITLES["C6"], verdict, detail)


def c7_accel(lost_fraction: float, max_eh: float, max_ev: float, max_ed_m: float, limit_m: float = 1.0) -> Verdict:
    """C7: never lost during the accel run and max |e_d| < ``limit_m`` (1.0 m) -> holds; one of the
    two -> partly; neither -> does not hold. max |e_H|, |e_V| (ramps + 2 s) are reported.
    """
    never_lost = lost_fraction == 0.0
    close = max_ed_m < limit_m
    verdict = HOLDS if never_lost and close else PARTLY if never_lost or close else FAILS
    detail = (
        f"lost {f3(100 * lost_fraction)} % of the run; max |e_H| {f3(max_eh)}, max |e_V| {f3(max_ev)} during the "
        f"ramps (+2 s); max |e_d| {f3(max_ed_m)} m over the run (limit {limit_m:g} m)"
    )
    return Verdict("C7", TITLES["C7"], verdict, detail)


def c8_coordinated(
    dh_accel_m: float, dh_brake_m: float, pitch_accel_deg: float, pitch_brake_deg: float, eps_m: float = 0.02
) -> Verdict:
    """C8: height above the target changes by more than ``eps_m`` (0.02 m) upwards while the target
    accelerates and downwards while it brakes -> holds; only one of the two, or both changes in
    opposite senses but reversed -> partly; otherwise does not hold. The dh values are the signed
    extreme change of (drone z - target z) within 1.5 s from the ramp start; pitch values likewise
    for the nose elevation (reported, not judged).
    """
    up = dh_accel_m > eps_m
    down = dh_brake_m < -eps_m
    reversed_ = dh_accel_m < -eps_m and dh_brake_m > eps_m
    verdict = HOLDS if up and down else PARTLY if up or down or reversed_ else FAILS
    detail = (
        f"height change accelerating {f3(dh_accel_m)} m, braking {f3(dh_brake_m)} m (need > +{eps_m:g} / < -{eps_m:g});"
        f" nose-up change accelerating {f3(pitch_accel_deg)} deg, braking {f3(pitch_brake_deg)} deg"
    )
    return Verdict("C8", TITLES["C8"], verdict, detail)
