"""Measuring the numbers each claim rule of :mod:`stabletracker.report.claims` needs.

"Ours" is the first policy whose label starts with "shac"; grid claims (C1-C6) use the paper,
quick and custom suites, C7/C8 the first series holding an "accel" run.
"""

from __future__ import annotations

import numpy as np

from stabletracker.report import claims as C
from stabletracker.report.load import EvalInput
from stabletracker.report.stats import (
    GRID_SUITES,
    Entry,
    by_label,
    filter_runs,
    find_ramps,
    gather,
    group,
    mean_stat,
    ours,
    pitch_up_deg,
    runs_named,
    signed_extreme,
    speed_runs,
    window,
)

NO_OURS = "no policy labelled shac* in a paper/quick/custom eval input"


def _hv(runs: list[dict], part: str = "mae") -> float:
    return mean_stat(runs, part, "e_H") + mean_stat(runs, part, "e_V")


def _by_speed(entry: Entry) -> dict[float, list[dict]]:
    return group(speed_runs(entry.result.runs)[0], "speed")


def check_c1(grid: list[Entry]) -> C.Verdict:
    me = ours(grid)
    if me is None:
        return C.untestable("C1", NO_OURS)
    groups = _by_speed(me)
    return C.c1_central({s: (mean_stat(r, "mae", "e_H"), mean_stat(r, "mae", "e_V")) for s, r in groups.items()})


def _mean_visible_ev(entry: Entry) -> float:
    """Mean signed e_V over visible frames of the runs at d = 3.0 m (all runs if d is constant)."""
    s = entry.result.series
    idx = s.select(distance=3.0) if len(np.unique(s.distance_m)) > 1 else np.arange(s.B)
    ev, lost = s["e_v"][idx], s["lost"][idx]
    return float(ev[~lost].mean()) if (~lost).any() else float("nan")


def check_c2(grid: list[Entry]) -> C.Verdict:
    me, planner = ours(grid), by_label(grid, "planner")
    if me is None or planner is None:
        return C.untestable("C2", "needs ours (shac*) and 'planner' in one of the grid suites")
    if me.result.series is None or planner.result.series is None:
        return C.untestable("C2", "needs the time series (.npz) of ours and the planner for the signed e_V")
    runs_p, runs_o = speed_runs(planner.result.runs)[0], speed_runs(me.result.runs)[0]
    std_p = (mean_stat(runs_p, "std", "e_H"), mean_stat(runs_p, "std", "e_V"))
    std_o = (mean_stat(runs_o, "std", "e_H"), mean_stat(runs_o, "std", "e_V"))
    return C.c2_planner(_mean_visible_ev(planner), _mean_visible_ev(me), std_p, std_o)


def check_c3(grid: list[Entry]) -> C.Verdict:
    ppo = by_label(grid, "ppo") or next((e for e in grid if e.result.label.lower().startswith("ppo")), None)
    if ppo is None:
        return C.untestable("C3", "no policy labelled ppo in a grid suite")
    runs = filter_runs(ppo.result.runs, trajectory="D", speed=3.0, distance=3.0)
    if not runs:
        return C.untestable("C3", "PPO has no run on D at 3.0 m/s, d = 3.0 m")
    me = ours(grid)
    mine = filter_runs(me.result.runs, trajectory="D", speed=3.0, distance=3.0) if me else []
    pair = lambda rs: (mean_stat(rs, "mae", "e_V"), mean_stat(rs, "lost_fraction", ""))  # noqa: E731
    return C.c3_ppo_fails(pair(runs), pair(mine) if mine else None)


def check_c4(grid: list[Entry]) -> C.Verdict:
    me = ours(grid)
    if me is None:
        return C.untestable("C4", NO_OURS)
    return C.c4_speed_trend({s: _hv(r) for s, r in _by_speed(me).items()})


def check_c5(grid: list[Entry]) -> C.Verdict:
    me = ours(grid)
    if me is None:
        return C.untestable("C5", NO_OURS)
    table = {}
    for traj, runs in group(speed_runs(me.result.runs)[0], "trajectory").items():
        for s, rs in group(runs, "speed").items():
            table[(traj, s)] = _hv(rs, "std")
    return C.c5_curvature(table)


def check_c6(grid: list[Entry]) -> C.Verdict:
    me = ours(grid)
    if me is None:
        return C.untestable("C6", NO_OURS)
    by_d = group(me.result.runs, "distance")
    ed = {d: sum(r["mae"]["e_d"] for r in rs) / len(rs) for d, rs in by_d.items()}
    return C.c6_best_distance({d: _hv(r) for d, r in by_d.items()}, ed)


def _accel_run(evals: list[EvalInput]) -> tuple[Entry, int] | None:
    return next(((e, i) for e, i in runs_named(evals, "accel") if e.result.is_ours), None)


def check_c7_c8(evals: list[EvalInput]) -> list[C.Verdict]:
    found = _accel_run(evals)
    if found is None:
        why = "no series of ours (shac*) with an 'accel' run (accel suite)"
        return [C.untestable("C7", why), C.untestable("C8", why)]
    entry, i = found
    s = entry.result.series
    t = s.t_s
    ramps = find_ramps(np.linalg.norm(s["target_vel_w"][i], axis=-1))
    lost = s["lost"][i]
    max_ed = float(np.abs(s["e_d"][i]).max())
    if not ramps:
        why = "the accel run's target speed has no ramp"
        return [C.untestable("C7", why), C.untestable("C8", why)]
    wins = [slice(r.start, window(t, r.end, 2.0).stop) for r in ramps]
    max_eh = max(float(np.abs(s["e_h"][i][w]).max()) for w in wins)
    max_ev = max(float(np.abs(s["e_v"][i][w]).max()) for w in wins)
    c7 = C.c7_accel(float(lost.mean()), max_eh, max_ev, max_ed)
    h_rel = s["drone_pos_w"][i, :, 2] - s["target_pos_w"][i, :, 2]
    pitch = pitch_up_deg(s["drone_quat_wxyz"][i])

    def change(sign: int) -> tuple[float, float]:
        ramp = next((r for r in ramps if r.sign == sign), None)
        if ramp is None:
            return float("nan"), float("nan")
        w = window(t, ramp.start, 1.5)
        return signed_extreme(h_rel[w] - h_rel[ramp.start]), signed_extreme(pitch[w] - pitch[ramp.start])

    (dh_a, p_a), (dh_b, p_b) = change(+1), change(-1)
    if not (np.isfinite(dh_a) and np.isfinite(dh_b)):
        c8 = C.untestable("C8", "the accel run needs both an acceleration and a braking ramp")
    else:
        c8 = C.c8_coordinated(dh_a, dh_b, p_a, p_b)
    return [c7, c8]


def check_all(evals: list[EvalInput]) -> list[C.Verdict]:
    """Every claim C1..C8 with its verdict and the numbers it was based on."""
    grid = [e for e in gather(evals, GRID_SUITES) if e.result.runs]
    return [check_c1(grid), check_c2(grid), check_c3(grid), check_c4(grid), check_c5(grid), check_c6(grid),
            *check_c7_c8(evals)]  # fmt: skip
