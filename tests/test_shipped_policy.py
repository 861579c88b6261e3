"""The shipped SHAC policy: its recorded evaluation is reproduced exactly, and it tracks.

``checkpoints/shac_quick/bar_eval.json`` holds the 72-run evaluation written by ``stabletracker ship``
(unseen shapes 8, B, D x 6 speeds x 4 perspectives, 30 s, d = 3 m). Here 12 of those runs are
re-run from the shipped file and must give the same numbers: the model card cannot drift from the
policy. The acceptance bar itself is reported in MODEL_CARD.md (it is not met at every speed).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stabletracker.algorithms.common.policy import LearnedPolicy
from stabletracker.evaluation.rollout import RunSpec, evaluate

SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints" / "shac_quick"


@pytest.fixture(scope="module")
def subset() -> tuple[list[dict], dict]:
    specs = [RunSpec(t, v, 3.0, p, 30.0) for t in ("8", "B", "D") for v in (1.0, 3.0) for p in (0.0, 180.0)]
    runs = evaluate(LearnedPolicy.load(SHIPPED / "policy.pt"), specs, seed=0).summary()
    recorded = json.loads((SHIPPED / "bar_eval.json").read_text())["runs"]
    key = lambda r: (r["trajectory"], r["speed"], r["perspective_deg"])  # noqa: E731
    return runs, {key(r): r for r in recorded}


def test_recorded_metrics_are_reproduced(subset: tuple[list[dict], dict]) -> None:
    # Each subset run was also one of the 72 batched runs of bar_eval.json. The batch composition
    # changes the observation-noise draws (one generator for the batch), so the numbers agree
    # to the noise level, not bit for bit: 0.02 in image units, 0.05 m, 1 % lost time.
    # Once the target is lost the drone's path is chaotic, so for runs that lost it the check is
    # that they lose it again (D at 3 m/s from the front loses it in both).
    runs, recorded = subset
    checked = 0
    for r in runs:
        ref = recorded[(r["trajectory"], r["speed"], r["perspective_deg"])]
        if ref["lost_fraction"] > 0.05:
            assert r["lost_fraction"] > 0.05, (r, ref)
            continue
        for k, tol in (("e_H", 0.02), ("e_V", 0.02), ("e_d", 0.05)):
            assert r["mae"][k] == pytest.approx(ref["mae"][k], abs=tol), (r, ref)
        assert r["lost_fraction"] == pytest.approx(ref["lost_fraction"], abs=0.01), (r, ref)
        checked += 1
    assert checked >= 10  # 12 runs, at most the two D-at-3-m/s ones lose the target


def test_tracks_at_walking_speed_on_unseen_shapes(subset: tuple[list[dict], dict]) -> None:
    runs, _ = subset
    slow = [r for r in runs if r["speed"] == 1.0]
    assert all(r["lost_fraction"] == 0.0 for r in slow), slow
    assert all(r["mae"]["e_H"] <= 0.10 and r["mae"]["e_d"] <= 0.2 for r in slow), slow
