"""The vertical trim: measure a trained policy's steady vertical offset on held-out loops and
remove it, as a pilot trims an aircraft.

Why (docs/training.md, "The vertical trim"): where in height a SHAC policy settles is pinned only
weakly by the reward, and differs from seed to seed (sweeps of 10 seeds: slow mean |e_V| at d = 3 m
0.026-0.056, limit 0.05); pinning it harder in training lost the target in fast turns. Because the
observation holds only relative positions and velocities, the closed loop does not change when
everything is shifted in height: lowering the target the policy *observes* by h lowers its whole
flight by exactly h (measured: the drone-target height difference moved by the shift to 1 mm;
tests/evaluation/test_trim.py checks it to 3 mm).
So the offset can be measured once and taken out in the policy's input.

What :func:`trim_policy` does: fly the policy on the ``trim`` suite (suites.py: slow targets on
four held-out loops, never 8/B/D nor validation_bar's, at several desired distances d); after
:data:`SETTLE_S` take the mean, over the frames with the target in view, of the target's "down"
coordinate in the camera frame, in m: how far the target sits below the optical axis at that d.
The trim lowers the observed target by that much (:meth:`GaussianActor.set_trim`, interpolated in
d between the calibration distances) while the target is slow, fading out with its speed
(:data:`FADE_MPS`). One pass leaves a residual of 0.1-4 mm (docs/training.md); calibrating a
trimmed policy again adds what is left.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from stabletracker.algorithms.common.checkpoint import copy_atomic, load_checkpoint, save_atomic
from stabletracker.algorithms.common.policy import LearnedPolicy, trim_record
from stabletracker.atomic import write_atomic
from stabletracker.errors import StableTrackerError
from stabletracker.evaluation.output import results_json
from stabletracker.evaluation.policies import task_config_for
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.suites import TRIM_DISTANCES_M, trim_specs
from stabletracker.task import OBS_DESIRED_DISTANCE

SETTLE_S = 5.0  # the start transient (a level start at d, facing the target) is over by then
# The trim is whole for targets up to 1.5 m/s (the speeds it is measured at, and those of the
# bar's centring check) and fades out by 2.5 m/s: applied at every speed, it also moved the
# flight in fast turns, where it was never measured, and lost more there (docs/training.md).
FADE_MPS = (1.5, 2.5)
UNTRIMMED = "policy_untrimmed.pt"  # what trim_run keeps of the trainer's policy.pt


def calibration_distances(policy: LearnedPolicy) -> tuple[float, ...]:
    """Where the trim is measured: across the trained range of d for a policy that observes d,
    else at the one distance it was trained for."""
    if policy.obs_keys["obs_distance"]:
        return TRIM_DISTANCES_M
    return (float(policy.task.get("distance_m", 3.0)),)


def measure_offsets(policy: LearnedPolicy, seed: int = 0) -> dict[str, Any]:
    """Fly ``policy`` (with whatever trim it has) on the trim runs; per calibration distance the
    mean camera-frame "down" offset of the target (m, > 0: the drone is too high), the mean signed
    and absolute e_V, over the frames after :data:`SETTLE_S` with the target in view, and the lost
    fraction of those frames. Where the target is never in view (a policy early in training) the
    offset and signed e_V are None: there is nothing to measure."""
    distances = calibration_distances(policy)
    specs = trim_specs(distances)
    result = evaluate(policy, specs, task_config_for(["policy"], [policy]), seed=seed)
    first = int(round(SETTLE_S / result.dt_s))
    at_d = np.array([s.distance_m for s in specs])
    rows = []
    for d in distances:
        lost = result.lost[at_d == d, first:]
        seen = ~lost
        e_v = result.e_v[at_d == d, first:]
        rows.append({
            "distance_m": d,
            "down_m": float(result.target_cam[at_d == d, first:, 1][seen].mean()) if seen.any() else None,
            "signed_e_v": float(e_v[seen].mean()) if seen.any() else None,
            "signed_e_d_m": float(result.e_d[at_d == d, first:][seen].mean()) if seen.any() else None,
            "abs_e_v": float(np.abs(e_v).mean()),
            "lost_fraction": float(lost.mean()),
        })  # fmt: skip
    return {"runs": len(specs), "settle_s": SETTLE_S, "seed": seed, "distances": rows}


def _trims_in_force(policy: LearnedPolicy, distances: tuple[float, ...]) -> tuple[list[float], list[float]]:
    """The policy's present vertical and range trims (m) at each of ``distances`` (zeros where
    it has none)."""
    actor = policy.actor
    zeros = [0.0] * len(distances)
    if not actor.trim_shift_m.numel():
        return zeros, zeros
    obs = torch.zeros(len(distances), actor.norm.mean.shape[0])
    if obs.shape[1] > OBS_DESIRED_DISTANCE:
        obs[:, OBS_DESIRED_DISTANCE] = torch.tensor(distances)
    return actor.trim_shift(obs).tolist(), actor.trim_range(obs).tolist()


def _trained_range(policy: LearnedPolicy, src: str | Path, range_trim: bool) -> Any:
    """The range of d the policy was trained over, or None; a range trim asked for a policy that
    cannot take one is an error (only a policy that observes d, trained over a range of it, can
    be asked for another d), before anything is flown or written."""
    trained_d = policy.task.get("distance_range_m") if policy.obs_keys["obs_distance"] else None
    if range_trim and trained_d is None:
        raise StableTrackerError(f"trim --range: {src} does not observe the desired distance over a trained range "
                                 "of it (task.obs_distance and distance_range_m); only its vertical trim applies")
    return trained_d


def trim_policy(src: str | Path, dst: str | Path, seed: int = 0, range_trim: bool = False) -> dict[str, Any]:
    """Calibrate the trim of the policy file ``src`` and write the trimmed file to ``dst`` (may be
    ``src``; written atomically). Returns the record: the offsets measured before, the trim, the
    wall time. Distances where the target was never in view are left out of the trim (it holds
    the nearest measured point there); with none measured the policy is written as it was and the
    record's trim is None.

    ``range_trim`` (a policy that observes d, trained over a range of it): also the range trim,
    d + r observed where the policy settles short of d by r (``signed_e_d_m``; d + r kept within
    the trained range of d). The closed loop does not shift exactly with the asked-for d as it
    does with height (a policy answers a change of d by 0.7-0.8 of it, docs/robustness.md), so
    the calibration runs twice, the second pass measuring and correcting what the first left
    (``after``)."""
    t0 = time.perf_counter()
    data = {k: v for k, v in load_checkpoint(src, expect_kind="policy").items() if k != "format_version"}
    policy = LearnedPolicy.load(src)
    trained_d = _trained_range(policy, src, range_trim)
    record: dict[str, Any] = {"trim": None}
    for n in range(2 if range_trim else 1):
        offsets = measure_offsets(policy, seed)
        record["before" if n == 0 else "after"] = offsets
        measured = [r for r in offsets["distances"] if r["down_m"] is not None]
        if not measured:
            break
        distances = tuple(r["distance_m"] for r in measured)
        shift_now, range_now = _trims_in_force(policy, distances)
        shift = [s + r["down_m"] for s, r in zip(shift_now, measured, strict=True)]
        ranges = None
        if range_trim:
            lo, hi = float(trained_d[0]), float(trained_d[1])
            ranges = [min(max(q - r["signed_e_d_m"], lo - r["distance_m"]), hi - r["distance_m"])
                      for q, r in zip(range_now, measured, strict=True)]  # fmt: skip
        policy.actor.set_trim(list(distances), shift, list(FADE_MPS), ranges)  # checks them before anything is written
        data["trim"] = record["trim"] = trim_record(policy.actor)
    record["wall_time_s"] = time.perf_counter() - t0
    save_atomic(data, dst)
    return record


def trim_run(run_dir: str | Path, seed: int = 0, range_trim: bool = False) -> dict[str, Any]:
    """Trim a run's final policy in place: the trainer's ``policy.pt`` is kept as
    ``policy_untrimmed.pt``, the trimmed policy replaces ``policy.pt``, and ``trim.json`` records
    the calibration. A ``policy.pt`` that is trimmed already is refined (the copy stays)."""
    run_dir = Path(run_dir)
    policy = run_dir / "policy.pt"
    if not policy.is_file():
        raise StableTrackerError(f"trim: no policy.pt in {run_dir} (train the run first)")
    _trained_range(LearnedPolicy.load(policy), policy, range_trim)  # refused before the copy below
    if "trim" not in load_checkpoint(policy, expect_kind="policy"):  # the trainer's own (a resume rewrites it)
        copy_atomic(policy, run_dir / UNTRIMMED)
    record = trim_policy(policy, policy, seed, range_trim)
    write_atomic(run_dir / "trim.json", lambda tmp: tmp.write_text(results_json(record)))
    return record


def print_record(record: dict[str, Any], file=None) -> None:
    """The calibration as a small table: per d the offset removed and the trim now in force; with
    a range trim also the signed range error measured before and after the first pass and the
    range trim in force (to ``file``, default standard error)."""
    file = file or sys.stderr
    t = record["trim"]
    trim = dict(zip(t["distance_m"], t["shift_m"], strict=True)) if t else {}
    ranges = dict(zip(t["distance_m"], t["range_m"], strict=True)) if t and "range_m" in t else {}
    after = {r["distance_m"]: r for r in record.get("after", {}).get("distances", [])}
    print(f"trim ({record['before']['runs']} runs, {record['wall_time_s']:.1f} s): d m | offset down m | "
          "slow e_V signed / abs | trim m" + (" | e_d m before / after pass 1 | range trim m" if ranges else ""),
          file=file)  # fmt: skip
    for r in record["before"]["distances"]:
        d = r["distance_m"]
        if r["down_m"] is None:
            print(f"  {d:4.1f} | target never in view: not measured", file=file)
            continue
        line = f"  {d:4.1f} | {r['down_m']:+.3f} | {r['signed_e_v']:+.4f} / {r['abs_e_v']:.4f} | {trim[d]:+.3f}"
        if d in ranges:
            residual = after.get(d, {}).get("signed_e_d_m")
            line += f" | {r['signed_e_d_m']:+.3f} / " + (f"{residual:+.3f}" if residual is not None else "-")
            line += f" | {ranges[d]:+.3f}"
        print(line, file=file)
    if not trim:
        print("  no trim: the target was never in view (the policy is unchanged)", file=file)


__all__ = ["FADE_MPS", "SETTLE_S", "UNTRIMMED", "calibration_distances", "measure_offsets", "print_record",
           "trim_policy", "trim_run"]  # fmt: skip
