"""Numbers the figures, tables and claims share: grouped run statistics, ramps, attitude.

Everything is plain numpy on the loaded inputs (:mod:`stabletracker.report.load`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from stabletracker.report.load import METRICS, EvalInput, PolicyResult

GRID_SUITES = ("paper", "quick", "custom")  # suites with the trajectory x speed x ... grid
RUN_FIELD = {
    "speed": "speed",
    "trajectory": "trajectory",
    "distance": "distance",
    "perspective": "perspective_deg",
    "start_tilt": "start_tilt_deg",
}
# Fields that eval files written before they existed lack, with the value those runs had.
RUN_FIELD_DEFAULT = {"start_tilt_deg": 0.0}


def run_field(run: dict[str, Any], key: str) -> Any:
    """A run's value of grouping key ``key`` (see :data:`RUN_FIELD`)."""
    name = RUN_FIELD[key]
    return run[name] if name in run or name not in RUN_FIELD_DEFAULT else RUN_FIELD_DEFAULT[name]


@dataclass(frozen=True)
class Entry:
    """A policy as shown in a figure or claim: display label, its data and the eval it came from."""

    label: str
    result: PolicyResult
    source: EvalInput


def gather(
    evals: Iterable[EvalInput],
    suites: tuple[str, ...],
    need_series: bool = False,
    keep: Callable[[PolicyResult], bool] | None = None,
) -> list[Entry]:
    """Policies of every eval of the given suites, in input order. A label seen before gets the
    folder name appended, so several eval folders (e.g. one per policy) merge into one figure.
    ``keep`` filters policies before labelling."""
    out: list[Entry] = []
    seen: set[str] = set()
    for ev in evals:
        if ev.suite not in suites:
            continue
        for p in ev.policies:
            if (need_series and p.series is None) or (keep is not None and not keep(p)):
                continue
            label = p.label if p.label not in seen else f"{p.label} ({ev.path.name})"
            seen.add(label)
            out.append(Entry(label, p, ev))
    return out


def ours(entries: list[Entry]) -> Entry | None:
    """The first policy whose label starts with "shac" (ours), else None."""
    return next((e for e in entries if e.result.is_ours), None)


def by_label(entries: list[Entry], name: str) -> Entry | None:
    return next((e for e in entries if e.result.label.lower() == name), None)


def distances_vary(runs: list[dict[str, Any]]) -> bool:
    return len({round(float(r["distance"]), 6) for r in runs}) > 1


def filter_runs(runs: list[dict[str, Any]], **conds: Any) -> list[dict[str, Any]]:
    """Runs whose fields equal every condition (keys of :data:`RUN_FIELD`; floats to 1e-6)."""
    out = []
    for r in runs:
        ok = True
        for key, want in conds.items():
            have = run_field(r, key)
            ok &= have == want if isinstance(want, str) else abs(float(have) - float(want)) < 1e-6
        if ok:
            out.append(r)
    return out


def speed_runs(runs: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], bool]:
    """Runs for per-speed comparisons: only d = 3.0 m if distances vary (returns the flag)."""
    if distances_vary(runs):
        return filter_runs(runs, distance=3.0), True
    return runs, False


def mean_stat(runs: list[dict[str, Any]], part: str, metric: str) -> float:
    """Mean over runs of ``run[part][metric]`` (part "mae"/"std") or of ``lost_fraction``."""
    if not runs:
        return float("nan")
    if part == "lost_fraction":
        return float(np.mean([r["lost_fraction"] for r in runs]))
    return float(np.mean([r[part][metric] for r in runs]))


def group(runs: list[dict[str, Any]], key: str) -> dict[Any, list[dict[str, Any]]]:
    """Runs grouped by one field (sorted keys; numbers as floats)."""
    out: dict[Any, list[dict[str, Any]]] = {}
    for r in runs:
        v = run_field(r, key)
        out.setdefault(v if isinstance(v, str) else round(float(v), 6), []).append(r)
    return dict(sorted(out.items(), key=lambda kv: (isinstance(kv[0], str), kv[0])))


def group_table(runs: list[dict[str, Any]], key: str) -> dict[Any, dict[str, float]]:
    """Per group: mae/std of each metric (keys "mae e_H", "std e_d", ...), lost_fraction, runs."""
    table = {}
    for k, rs in group(runs, key).items():
        row = {f"{part} {m}": mean_stat(rs, part, m) for part in ("mae", "std") for m in METRICS}
        row["lost_fraction"] = mean_stat(rs, "lost_fraction", "")
        row["runs"] = float(len(rs))
        table[k] = row
    return table


def pitch_up_deg(quat_wxyz: np.ndarray) -> np.ndarray:
    """Nose elevation in deg (positive = nose up) from (..., 4) quaternions body FLU -> world ENU.

    The body x axis in world is the first column of R; its z component is 2 (x z - w y).
    """
    w, x, y, z = np.moveaxis(quat_wxyz, -1, 0)
    return np.degrees(np.arcsin(np.clip(2.0 * (x * z - w * y), -1.0, 1.0)))


@dataclass(frozen=True)
class Ramp:
    """A speed change of the target: sample indices of its start and end, direction +1/-1."""

    start: int
    end: int
    sign: int


def find_ramps(speed_mps: np.ndarray, frac: float = 0.1) -> list[Ramp]:
    """Accelerations/brakings of a (T,) target speed profile between its low and high levels.

    A ramp starts where the speed last left the band within ``frac`` of the range around the
    old level and ends where it first enters the band around the new level.
    """
    lo, hi = float(speed_mps.min()), float(speed_mps.max())
    span = hi - lo
    if span < 1e-6:
        return []
    level = np.where(speed_mps <= lo + frac * span, -1, np.where(speed_mps >= hi - frac * span, 1, 0))
    ramps, last_idx, last_lvl = [], None, 0
    for i, lvl in enumerate(level):
        if lvl == 0:
            continue
        if last_lvl and lvl != last_lvl:
            ramps.append(Ramp(int(last_idx), i, int(lvl)))
        last_idx, last_lvl = i, lvl
    return ramps


def window(t_s: np.ndarray, start: int, length_s: float) -> slice:
    """Samples from index ``start`` over ``length_s`` seconds."""
    stop = int(np.searchsorted(t_s, t_s[start] + length_s, side="right"))
    return slice(start, max(stop, start + 1))


def signed_extreme(x: np.ndarray) -> float:
    """The value of largest magnitude, with its sign."""
    return float(x[np.argmax(np.abs(x))]) if len(x) else float("nan")


def runs_named(evals: Iterable[EvalInput], trajectory: str) -> list[tuple[Entry, int]]:
    """(entry, first series index) of every policy with a series run on ``trajectory``
    (e.g. "accel", "maneuver"), from any suite."""
    from stabletracker.report.load import SUITES

    def has(p: PolicyResult) -> bool:
        return bool((p.series.trajectory == trajectory).any())

    entries = gather(evals, SUITES, need_series=True, keep=has)
    return [(e, int(np.flatnonzero(e.result.series.trajectory == trajectory)[0])) for e in entries]
