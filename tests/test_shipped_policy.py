"""The shipped SHAC policy: its recorded bar is the bar of its recorded runs, a subset of those runs
is reproduced from the shipped file, and on that subset it holds every distance.

``checkpoints/shac_quick/bar_eval.json`` holds the 168-run ``bar`` suite written by
``stabletracker ship`` (unseen shapes 8, B, D x 4 perspectives, 30 s: 0.5-3 m/s at d = 3 m,
0.5-2 m/s at d = 1.5 and 4.5 m; deterministic policy, seed 0). The full bar is in MODEL_CARD.md,
and its figures are re-derived here from the recorded runs; 18 runs at walking speed (1 m/s from
the front and from behind, every shape and distance) are flown again from the shipped file.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stabletracker.algorithms.common.policy import LearnedPolicy
from stabletracker.evaluation.bar import check_bar
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec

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
    # Each subset run was also one of the 168 batched runs of bar_eval.json. The observation noise
    # is keyed by (seed, run), so the subset sees the same noise as the full batch; what differs is
    # float32 round-off (CPU matrix kernels sum in another order for another batch size), which
    # the stable closed loop keeps small: measured <= 3e-8 in image units and 3.4e-7 m over the
    # 30 s. Bounds 1e-4 and 1e-3 m: ~1000x that, ~200x below the noise-level gap of an actually
    # different run; no lost time either way.
    ref = {_key(r): r for r in recorded["runs"]}
    for r in subset:
        want = ref[_key(r)]
        for k, tol in (("e_H", 1e-4), ("e_V", 1e-4), ("e_d", 1e-3)):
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


def _card() -> str:
    return (SHIPPED / "MODEL_CARD.md").read_text()


def test_centred_bar_and_its_e_v_figures_from_the_recorded_runs(recorded: dict) -> None:
    # The e_V figures re-derived from the 168 runs by hand (each group's mean of the runs' mean
    # |e_V|) must be check_bar's values with centring=True and the figures the model card prints.
    runs = recorded["runs"]
    bar = check_bar(runs, centring=True)
    checks = bar["checks"]
    assert bar["pass"] and len(checks) == 16  # 8 at 3 m (with centring) + 4 at each of 1.5 and 4.5 m

    def mean_ev(d: float, max_speed: float) -> float:
        group = [r["mae"]["e_V"] for r in runs if r["distance"] == d and r["speed"] <= max_speed]
        assert len(group) == 12 * (6 if max_speed > 3 else 3)  # 3 shapes x 4 perspectives per speed
        return sum(group) / len(group)

    by_hand = {
        "slow (<=1.5 m/s) mean |e_V|": mean_ev(3.0, 1.5),
        "centred: slow (<=1.5 m/s) mean |e_V|": mean_ev(3.0, 1.5),
        "all speeds mean |e_V|": mean_ev(3.0, 10.0),
        "d 1.5 m: slow (<=1.5 m/s) mean |e_V|": mean_ev(1.5, 1.5),
        "d 4.5 m: slow (<=1.5 m/s) mean |e_V|": mean_ev(4.5, 1.5),
    }
    card = _card()
    for name, value in by_hand.items():
        assert checks[name]["value"] == pytest.approx(value, rel=1e-12), name
        assert f"- [x] {name}: {value:.4f} (limit {checks[name]['limit']})" in card, name
    # The centring limit is 0.05 and the shipped policy is inside it; the paper's limits 0.10/0.15.
    assert checks["centred: slow (<=1.5 m/s) mean |e_V|"]["limit"] == 0.05
    assert by_hand["centred: slow (<=1.5 m/s) mean |e_V|"] <= 0.05
    assert checks["all speeds mean |e_V|"]["limit"] == 0.15 and by_hand["all speeds mean |e_V|"] <= 0.15
    # Every check line of the card is check_bar's, value and verdict.
    for name, c in checks.items():
        assert f"- [{'x' if c['pass'] else ' '}] {name}: {c['value']:.4f} (limit {c['limit']})" in card, name
    assert "## Acceptance bar: PASS" in card


@pytest.mark.parametrize("distance_m", DISTANCES_M)
def test_model_card_speed_tables_are_the_means_of_the_recorded_runs(recorded: dict, distance_m: float) -> None:
    # The card's per-speed table at each d: mean |e_H|, |e_V|, |e_d| over the 12 runs of that
    # speed (3 shapes x 4 perspectives), to 3 decimals, and the lost percentage.
    card = _card()
    head = f"## Unseen shapes 8, B, D at d = {distance_m:g} m, 4 perspectives, 30 s"
    assert head in card
    rows = {}
    for line in card.split(head, 1)[1].split("\n## ", 1)[0].splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 8 and cells[0].replace(".", "").isdigit():
            rows[float(cells[0])] = cells
    speeds = sorted({r["speed"] for r in recorded["runs"] if r["distance"] == distance_m})
    assert sorted(rows) == speeds and len(speeds) == (6 if distance_m == 3.0 else 4)
    for v in speeds:
        group = [r for r in recorded["runs"] if r["distance"] == distance_m and r["speed"] == v]
        assert len(group) == 12
        for col, key in ((1, "e_H"), (2, "e_V"), (3, "e_d")):
            assert rows[v][col] == f"{sum(r['mae'][key] for r in group) / 12:.3f}", (v, key)
        assert rows[v][7] == f"{100 * sum(r['lost_fraction'] for r in group) / 12:.2f} %", v


def test_the_shipped_policy_carries_the_trim_its_record_names() -> None:
    # The quick recipe trims its final policy (evaluation/trim.py); the card's trim.json is that calibration.
    from stabletracker.algorithms.common.checkpoint import load_checkpoint

    data = load_checkpoint(SHIPPED / "policy.pt", expect_kind="policy")
    record = json.loads((SHIPPED / "trim.json").read_text())
    assert data["trim"] == record["trim"] and data["trim"]["fade_mps"] == [1.5, 2.5]
    actor = LearnedPolicy.load(SHIPPED / "policy.pt").actor
    assert actor.trim_shift_m.tolist() == pytest.approx(record["trim"]["shift_m"])
    # The card names the trim in force, point by point.
    trim = record["trim"]
    points = ", ".join(f"{s:+.3f} m at {d:g} m" for d, s in zip(trim["distance_m"], trim["shift_m"], strict=True))
    assert f"the observed target is lowered by {points}, whole up to 1.5 m/s" in _card()
