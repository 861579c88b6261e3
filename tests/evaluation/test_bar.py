"""The acceptance-bar arithmetic on hand-made run summaries."""

from __future__ import annotations

from stabletracker.evaluation.bar import check_bar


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
