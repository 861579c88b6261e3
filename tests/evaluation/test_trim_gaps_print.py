"""The calibration's table (evaluation/trim.py ``print_record``) by hand-made records: no flight,
so every line and column is pinned exactly (the trim group's mutants of it re-ran no flights)."""

import io

from stabletracker.evaluation.trim import print_record


def _row(d: float, down: float | None, e_v: float = 0.0, abs_e_v: float = 0.0, e_d: float = 0.0) -> dict:
    seen = down is not None
    return {"distance_m": d, "down_m": down, "signed_e_v": e_v if seen else None, "signed_e_d_m": e_d if seen else None,
            "abs_e_v": abs_e_v, "lost_fraction": 0.0 if seen else 1.0}  # fmt: skip


def _printed(record: dict) -> list[str]:
    out = io.StringIO()
    print_record(record, file=out)
    return out.getvalue().splitlines()


def test_a_policy_never_in_view_prints_each_distance_and_says_it_is_unchanged() -> None:
    """The record trim_policy returns when nothing was measured: its trim is None."""
    before = {"runs": 60, "distances": [_row(1.0, None), _row(3.0, None)]}
    record = {"trim": None, "before": before, "wall_time_s": 5.04}
    assert _printed(record) == [
        "trim (60 runs, 5.0 s): d m | offset down m | slow e_V signed / abs | trim m",
        "   1.0 | target never in view: not measured",
        "   3.0 | target never in view: not measured",
        "  no trim: the target was never in view (the policy is unchanged)",
    ]


def test_a_vertical_trim_prints_the_offset_and_the_trim_per_distance_without_range_columns() -> None:
    record = {
        "trim": {"distance_m": [2.0, 3.0], "shift_m": [0.036, 0.0844], "fade_mps": [1.5, 2.5]},
        "before": {"runs": 24, "distances": [_row(2.0, 0.036, 0.0261, 0.034), _row(3.0, 0.0844, -0.0397, 0.045)]},
        "wall_time_s": 5.66,
    }
    assert _printed(record) == [
        "trim (24 runs, 5.7 s): d m | offset down m | slow e_V signed / abs | trim m",
        "   2.0 | +0.036 | +0.0261 / 0.0340 | +0.036",
        "   3.0 | +0.084 | -0.0397 / 0.0450 | +0.084",
    ]


def test_a_range_trim_adds_the_range_error_before_and_after_the_first_pass_and_the_range_trim() -> None:
    """The second pass's residual where it was measured, "-" where it was not."""
    record = {
        "trim": {"distance_m": [3.0, 4.5], "shift_m": [0.08, 0.2], "fade_mps": [1.5, 2.5], "range_m": [0.01, -0.3]},
        "before": {"runs": 60, "distances": [_row(3.0, 0.08, 0.04, 0.045, -0.027), _row(4.5, 0.2, 0.06, 0.063, 0.298)]},
        "after": {"runs": 60, "distances": [_row(3.0, 0.001, e_d=-0.006)]},
        "wall_time_s": 11.0,
    }
    assert _printed(record) == [
        "trim (60 runs, 11.0 s): d m | offset down m | slow e_V signed / abs | trim m"
        " | e_d m before / after pass 1 | range trim m",
        "   3.0 | +0.080 | +0.0400 / 0.0450 | +0.080 | -0.027 / -0.006 | +0.010",
        "   4.5 | +0.200 | +0.0600 / 0.0630 | +0.200 | +0.298 / - | -0.300",
    ]
