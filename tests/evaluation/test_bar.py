"""The acceptance-bar arithmetic on hand-made run summaries."""

from __future__ import annotations

import pytest

from stabletracker.evaluation.bar import check_bar

ORBIT = "no orbit: slow (<=1.5 m/s) mean speed relative to the target (m/s)"


def _run(speed: float, eh: float, ev: float, ed: float, lost: float) -> dict:
    return {"speed": speed, "mae": {"e_H": eh, "e_V": ev, "e_d": ed}, "lost_fraction": lost}


def test_bar_passes_and_reports_group_means() -> None:
    runs = [
        _run(0.5, 0.02, 0.04, 0.1, 0.0),
        _run(1.5, 0.08, 0.10, 0.2, 0.0),
        _run(3.0, 0.30, 0.20, 0.9, 0.01),
    ]
    bar = check_bar(runs)
    c = bar["checks"]
    assert c["slow (<=1.5 m/s) mean |e_H|"]["value"] == (0.02 + 0.08) / 2  # 0.05 <= 0.10
    assert c["slow (<=1.5 m/s) mean |e_V|"]["value"] == (0.04 + 0.10) / 2  # 0.07 (0.10 would pass too)
    assert abs(c["all speeds mean |e_H|"]["value"] - 0.40 / 3) < 1e-12  # 0.1333 <= 0.15
    assert abs(c["all speeds mean |e_d| (m)"]["value"] - 0.4) < 1e-12  # (0.1+0.2+0.9)/3
    assert c["mean lost fraction at 3.0 m/s"]["value"] == 0.01
    assert bar["pass"]


def test_bar_fails_on_any_loss_at_walking_speed_or_a_vertical_bias() -> None:
    lost = check_bar([_run(2.0, 0.01, 0.01, 0.1, 0.001)])
    assert not lost["checks"]["max lost fraction at <=2.0 m/s"]["pass"] and not lost["pass"]
    biased = check_bar([_run(1.0, 0.01, 0.5, 0.1, 0.0)])  # the planner-like 0.5 vertical bias
    assert not biased["checks"]["slow (<=1.5 m/s) mean |e_V|"]["pass"]
    fast_lost = check_bar([_run(3.0, 0.1, 0.1, 0.1, 0.05)])
    assert not fast_lost["checks"]["mean lost fraction at 3.0 m/s"]["pass"]


def _grid(at: dict | None = None) -> list[dict]:
    """A passing bar grid: every run at 3 m (0.5-3.0 m/s) and at 1.5/4.5 m (0.5-2.0 m/s) with
    small errors; ``at`` maps (distance, speed) -> fields to override in those runs."""
    runs = []
    for d, speeds in ((3.0, (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)), (1.5, (0.5, 1.0, 1.5, 2.0)), (4.5, (0.5, 1.0, 1.5, 2.0))):
        for v in speeds:
            r = {**_run(v, 0.02, 0.02, 0.1, 0.0), "distance": d, "motion": {"rel_speed_mps": 0.5}}
            for key, value in (at or {}).get((d, v), {}).items():
                if key == "lost":
                    r["lost_fraction"] = value
                elif key == "rel_speed":
                    r["motion"] = {"rel_speed_mps": value}
                else:
                    r["mae"] = {**r["mae"], key: value}
            runs.append(r)
    return runs


@pytest.mark.parametrize(
    ("at", "failing"),
    [
        # Each limit just exceeded in one group, and only that check fails. Values are chosen so the
        # group mean crosses the limit: e.g. 3 slow runs at 3 m, one at 0.27 -> (0.02+0.02+0.27)/3 = 0.1033.
        ({(3.0, 1.0): {"e_H": 0.27}}, "slow (<=1.5 m/s) mean |e_H|"),
        # (a slow |e_V| over 0.10 at 3 m is over the centring limit 0.05 too)
        ({(3.0, 1.5): {"e_V": 0.27}}, ("slow (<=1.5 m/s) mean |e_V|", "centred: slow (<=1.5 m/s) mean |e_V|")),
        # All speeds at 3 m: six runs, one at 0.83 -> (5 x 0.02 + 0.83)/6 = 0.155 > 0.15 (slow ok: 2.5 m/s).
        ({(3.0, 2.5): {"e_H": 0.83}}, "all speeds mean |e_H|"),
        ({(3.0, 2.5): {"e_V": 0.83}}, "all speeds mean |e_V|"),
        ({(3.0, 3.0): {"e_d": 2.6}}, "all speeds mean |e_d| (m)"),  # (5 x 0.1 + 2.6)/6 = 0.517 > 0.5
        ({(3.0, 2.0): {"lost": 1e-4}}, "max lost fraction at <=2.0 m/s"),
        ({(3.0, 3.0): {"lost": 0.021}}, "mean lost fraction at 3.0 m/s"),
        # The centring check: slow e_V at 3 m (0.02 + 0.02 + 0.12)/3 = 0.0533 > 0.05, under 0.10.
        ({(3.0, 1.0): {"e_V": 0.12}}, "centred: slow (<=1.5 m/s) mean |e_V|"),
        ({(1.5, 0.5): {"e_d": 0.75}}, "d 1.5 m: slow (<=1.5 m/s) mean |e_d| (m)"),  # (0.1+0.1+0.75)/3
        ({(4.5, 1.0): {"e_H": 0.27}}, "d 4.5 m: slow (<=1.5 m/s) mean |e_H|"),
        ({(4.5, 1.5): {"e_V": 0.27}}, "d 4.5 m: slow (<=1.5 m/s) mean |e_V|"),
        ({(1.5, 2.0): {"lost": 1e-4}}, "d 1.5 m: max lost fraction at <=2.0 m/s"),
        # The orbit check, slow runs only: (3.6 + 0.5 + 0.5)/3 = 1.533 > 1.5 m/s; a fast run may move more.
        ({(3.0, 0.5): {"rel_speed": 3.6}}, ORBIT),
        ({(4.5, 1.5): {"rel_speed": 3.6}}, "d 4.5 m: " + ORBIT),
    ],
)
def test_every_limit_of_the_distance_bar(at: dict, failing: str | tuple[str, ...]) -> None:
    ok = check_bar(_grid(), centring=True)
    assert ok["pass"] and len(ok["checks"]) == 19  # 9 at 3 m (with centring) + 5 at each other d
    assert check_bar(_grid({(3.0, 2.0): {"rel_speed": 9.0}}), centring=True)["pass"]  # not a slow run
    bar = check_bar(_grid(at), centring=True)
    want = list(failing) if isinstance(failing, tuple) else [failing]
    assert [name for name, c in bar["checks"].items() if not c["pass"]] == want
    assert not bar["pass"]


def test_the_limits_sit_where_the_issue_puts_them() -> None:
    # Exactly at each limit passes (<=), just over fails: the limits themselves, not only their order.
    exact = _grid({(3.0, 3.0): {"lost": 0.02}, (1.5, 0.5): {"e_d": 0.7}})  # (0.1+0.1+0.7)/3 = 0.3
    c = check_bar(exact, centring=True)["checks"]
    assert c["mean lost fraction at 3.0 m/s"]["limit"] == 0.02 and c["mean lost fraction at 3.0 m/s"]["pass"]
    assert abs(c["d 1.5 m: slow (<=1.5 m/s) mean |e_d| (m)"]["value"] - 0.3) < 1e-12
    assert c["d 1.5 m: slow (<=1.5 m/s) mean |e_d| (m)"]["limit"] == 0.3
    limits = {name: chk["limit"] for name, chk in c.items()}
    assert limits["all speeds mean |e_H|"] == limits["all speeds mean |e_V|"] == 0.15
    assert limits["all speeds mean |e_d| (m)"] == 0.5 and limits["centred: slow (<=1.5 m/s) mean |e_V|"] == 0.05
    assert limits["slow (<=1.5 m/s) mean |e_H|"] == limits["d 4.5 m: slow (<=1.5 m/s) mean |e_V|"] == 0.10
    # Without centring=True the 3 m check set is the original bar's seven (older model cards).
    assert "centred: slow (<=1.5 m/s) mean |e_V|" not in check_bar(_grid())["checks"]


@pytest.mark.parametrize(
    ("key", "speed", "under", "over", "name"),
    [
        # Six runs at 3 m, five at the grid's 0.02 (e_H, e_V) or 0.1 m (e_d), one set so that the
        # mean sits 0.001 under / over the limit: 0.149 * 6 - 0.1 = 0.794, 0.151 * 6 - 0.1 = 0.806.
        ("e_H", 2.5, 0.794, 0.806, "all speeds mean |e_H|"),
        ("e_V", 2.5, 0.794, 0.806, "all speeds mean |e_V|"),
        # e_d: the run is a SLOW one (0.5 m/s; no slow e_d check at 3 m), so "all speeds" must
        # include the slow runs: 0.499 * 6 - 0.5 = 2.494, 0.501 * 6 - 0.5 = 2.506.
        ("e_d", 0.5, 2.494, 2.506, "all speeds mean |e_d| (m)"),
    ],
)
def test_each_all_speed_limit_just_under_and_just_over(key, speed, under, over, name) -> None:
    limit = 0.5 if key == "e_d" else 0.15
    for value, passes in ((under, True), (over, False)):
        bar = check_bar(_grid({(3.0, speed): {key: value}}), centring=True)
        c = bar["checks"][name]
        assert c["limit"] == limit
        assert abs(c["value"] - (limit - 0.001 if passes else limit + 0.001)) < 1e-12
        assert c["pass"] is passes and bar["pass"] is passes
        assert [n for n, chk in bar["checks"].items() if not chk["pass"]] == ([] if passes else [name])
    # Runs recorded without a distance count as d = 3 m: the same limit applies to them.
    at3 = [r for r in _grid({(3.0, speed): {key: over}}) if r["distance"] == 3.0]
    old = [{k: v for k, v in r.items() if k != "distance"} for r in at3]
    assert not check_bar(old)["checks"][name]["pass"]


def test_the_orbit_check_needs_every_slow_run_to_record_its_motion() -> None:
    """Records written before runs recorded ``motion`` are judged without the check (at that d)."""
    runs = _grid({(3.0, 0.5): {"rel_speed": 9.0}})
    del runs[1]["motion"]  # d = 3 m, 1.0 m/s
    checks = check_bar(runs)["checks"]
    assert ORBIT not in checks
    assert checks["d 1.5 m: " + ORBIT]["value"] == 0.5
