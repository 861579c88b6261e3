"""The shipped SHAC policy: its recorded bar is the bar of its recorded runs, a subset of those runs
is reproduced from the shipped file, and on that subset it holds every distance.

``checkpoints/shac_quick/bar_eval.json`` holds the 168-run ``bar`` suite written by
``stabletracker ship`` (unseen shapes 8, B, D x speeds x 4 perspectives, 30 s, at d = 1.5, 3 and
4.5 m). The full bar is in MODEL_CARD.md; here 18 runs at walking speed (1 m/s from the front and
from behind, every shape and distance) are flown again from the shipped file.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stabletracker.algorithms.common.policy import LearnedPolicy
from stabletracker.evaluation.bar import check_bar
from stabletracker.evaluation.rollout import RunSpec, evaluate

SHIPPED = Path(__file__).resolve().parents[1] / "checkpoints" / "shac_quick"
DISTANCES_M = (1.5, 3.0, 4.5)


def _key(r: dict) -> tuple:
    return r["trajectory"], r["speed"], r["distance"], r["perspective_deg"]


@pytest.fixture(scope="module")
def recorded() -> dict:
    return json.loads((SHIPPED / "bar_eval.json").read_text())


@pytest.fixture(scope="module")
def subset() -> list[dict]:
    specs = [RunSpec(t, 1.0, d, p, 30.0) for t in ("8", "B", "D") for d in DISTANCES_M for p in (0.0, 180.0)]
    return evaluate(LearnedPolicy.load(SHIPPED / "policy.pt"), specs, seed=0).summary()


def test_the_recorded_bar_is_the_bar_of_the_recorded_runs_and_passes(recorded: dict) -> None:
    runs = recorded["runs"]
    assert len(runs) == 168 and {r["distance"] for r in runs} == set(DISTANCES_M)
    assert check_bar(runs, centring=True) == recorded["bar"]
    assert recorded["bar"]["pass"]
    # The tightest margins, named: slow |e_V| at 3 m (centring limit 0.05) and |e_d| at 1.5/4.5 m.
    checks = recorded["bar"]["checks"]
    assert checks["centred: slow (<=1.5 m/s) mean |e_V|"]["value"] <= 0.05
    assert checks["d 1.5 m: slow (<=1.5 m/s) mean |e_d| (m)"]["value"] <= 0.3
    assert checks["d 4.5 m: slow (<=1.5 m/s) mean |e_d| (m)"]["value"] <= 0.3


def test_recorded_runs_are_reproduced_from_the_shipped_file(subset: list[dict], recorded: dict) -> None:
    # Each subset run was also one of the 168 batched runs of bar_eval.json. The batch composition
    # changes the observation-noise draws (one generator per batch), so the numbers agree to the
    # noise level, not bit for bit: 0.02 in image units, 0.05 m, no lost time either way.
    ref = {_key(r): r for r in recorded["runs"]}
    for r in subset:
        want = ref[_key(r)]
        for k, tol in (("e_H", 0.02), ("e_V", 0.02), ("e_d", 0.05)):
            assert r["mae"][k] == pytest.approx(want["mae"][k], abs=tol), (r, want)
        assert r["lost_fraction"] == want["lost_fraction"] == 0.0, (r, want)


@pytest.mark.parametrize("distance_m", DISTANCES_M)
def test_holds_every_distance_at_walking_speed(subset: list[dict], distance_m: float) -> None:
    # The distance part of the bar on this subset (the limits of evaluation/bar.py): the range
    # within 0.3 m of d on average, image errors inside the central 10 %, never lost; at 3 m the
    # vertical error inside the centring limit 0.05.
    runs = [r for r in subset if r["distance"] == distance_m]
    mean = lambda k: sum(r["mae"][k] for r in runs) / len(runs)  # noqa: E731
    assert len(runs) == 6 and all(r["lost_fraction"] == 0.0 for r in runs), runs
    assert mean("e_d") <= 0.3 and mean("e_H") <= 0.10 and mean("e_V") <= 0.10, runs
    if distance_m == 3.0:
        assert mean("e_V") <= 0.05, runs
