"""The fly node's flight log (deploy/log.py): what it writes, reads back and summarises, by hand values.

The loopback flight and `flylog`'s CLI tests reach this module too, but only through a whole
flight; these pin each field, each rounding and each refusal on their own (issue 23's mutation
group `deploy`).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from stabletracker.deploy.log import FlightLog, plot_log, read_log, summarize_log
from stabletracker.errors import StableTrackerError


def _write(path, cycles, events=()):
    log = FlightLog(path)
    for e in events:
        log.event(e)
    for t_s, lat_ms, stages in cycles:
        log.cycle(t_s, "track", np.array([0.5, -1.0]), np.array([0.1, 0.2, 0.3, 0.4]), 0.55,
                  np.array([1.0, -2.0, 3.0]), lat_ms, stages)  # fmt: skip
    log.close()


def test_a_cycle_line_holds_every_field_rounded_as_documented(tmp_path):
    path = tmp_path / "sub" / "fly.jsonl"  # the folder is made
    _write(path, [(1.23456789, 2.123456789, {"wait": 0.123456789, "obs_policy": 1.0, "send": 0.5})], ["engaged"])
    lines = path.read_text().splitlines()
    assert json.loads(lines[0]) == {"event": "engaged"}
    rec = json.loads(lines[1])
    assert rec == {
        "t_s": 1.234568, "phase": "track", "obs": [0.5, -1.0], "action": [0.1, 0.2, 0.3, 0.4], "thrust": 0.55,
        "rates_frd_radps": [1.0, -2.0, 3.0], "latency_ms": 2.1235,
        "stages_ms": {"wait": 0.1235, "obs_policy": 1.0, "send": 0.5},
    }  # fmt: skip
    _write(path, [(0.0, 1.0, None)])  # no parts: no stages field; a new log replaces the old one
    (only,) = path.read_text().splitlines()
    assert "stages_ms" not in json.loads(only)


def test_read_log_separates_cycles_from_events_in_order(tmp_path):
    path = tmp_path / "fly.jsonl"
    _write(path, [(0.0, 1.0, None), (0.03, 2.0, None)], ["engaged", "failsafe: stale state"])
    cycles, events = read_log(path)
    assert events == ["engaged", "failsafe: stale state"]
    assert [c["t_s"] for c in cycles] == [0.0, 0.03]


def test_summary_percentiles_duration_and_stages_by_hand(tmp_path):
    path = tmp_path / "fly.jsonl"
    # latencies 1..5 ms: p50 3, p99 4.96 (linear interpolation); duration 0.4 - 0.0 s
    cycles = [(0.1 * i, float(i + 1), {"wait": float(i), "send": 10.0}) for i in range(5)]
    _write(path, cycles, ["engaged"])
    s = summarize_log(path)
    assert s["cycles"] == 5 and s["events"] == ["engaged"]
    assert s["duration_s"] == pytest.approx(0.4)
    assert s["latency_p50_ms"] == pytest.approx(3.0) and s["latency_p99_ms"] == pytest.approx(4.96)
    assert s["stages"]["wait"] == pytest.approx((2.0, 3.96)) and s["stages"]["send"] == pytest.approx((10.0, 10.0))


def test_summary_of_a_log_without_cycles(tmp_path):
    path = tmp_path / "fly.jsonl"
    _write(path, [], ["no vehicle heard"])
    s = summarize_log(path)
    assert s == {"cycles": 0, "duration_s": 0.0, "latency_p50_ms": None, "latency_p99_ms": None, "stages": {},
                 "events": ["no vehicle heard"]}  # fmt: skip


def test_summary_skips_stage_values_that_are_not_numbers(tmp_path):
    path = tmp_path / "fly.jsonl"
    rec = {"t_s": 0.0, "thrust": 0.5, "latency_ms": 1.0, "action": [0, 0, 0, 0],
           "stages_ms": {"wait": True, "send": "x", "obs_policy": 2}}  # fmt: skip
    path.write_text(json.dumps(rec) + "\n")
    assert summarize_log(path)["stages"] == {"obs_policy": (2.0, 2.0)}


@pytest.mark.parametrize(
    "line, says",
    [
        ("not json", "not a flight log line$"),
        ('{"t_s": 0, "thrust": 0.5, "latency_ms": 1, "action": [0, 0, 0]}', "a cycle or an event"),  # 3 actions
        ('{"t_s": true, "thrust": 0.5, "latency_ms": 1, "action": [0, 0, 0, 0]}', "a cycle or an event"),  # a bool
        ('{"t_s": 0, "thrust": 0.5, "latency_ms": "1", "action": [0, 0, 0, 0]}', "a cycle or an event"),
        ('{"t_s": 0, "thrust": 0.5, "latency_ms": 1, "action": [0, 0, "a", 0]}', "a cycle or an event"),
        ('{"t_s": 0, "thrust": 0.5, "latency_ms": 1, "action": [0, true, 0, 0]}', "a cycle or an event"),  # a bool
        ('{"t_s": 0, "thrust": 0.5, "latency_ms": 1, "action": "abcd"}', "a cycle or an event"),
        ('{"event": 3}', "a cycle or an event"),
        ("[1, 2]", "a cycle or an event"),
    ],
)
def test_read_log_names_the_bad_line(tmp_path, line, says):
    path = tmp_path / "fly.jsonl"
    path.write_text('{"event": "engaged"}\n' + line + "\n")
    with pytest.raises(StableTrackerError, match=f"fly.jsonl:2: .*{says}"):
        read_log(path)


def test_read_log_first_line_number_and_file_errors(tmp_path):
    path = tmp_path / "fly.jsonl"
    path.write_text("not json\n")
    with pytest.raises(StableTrackerError, match=r"fly.jsonl:1: not a flight log line$"):
        read_log(path)
    path.write_bytes(b"\xff\xfe\n")
    with pytest.raises(StableTrackerError, match="not a flight log \\(not UTF-8 text\\)"):
        read_log(path)
    with pytest.raises(StableTrackerError, match="cannot read the flight log .*missing.jsonl"):
        read_log(tmp_path / "missing.jsonl")
    (tmp_path / "file").write_text("")
    with pytest.raises(StableTrackerError, match="cannot write the flight log"):
        FlightLog(tmp_path / "file" / "fly.jsonl")  # a parent that is a file


def test_plot_log_writes_a_png_and_refuses_a_log_without_cycles(tmp_path):
    path, png = tmp_path / "fly.jsonl", tmp_path / "fly.png"
    _write(path, [(0.0, 1.0, None), (0.03, 2.0, None)])
    plot_log(path, png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    _write(path, [], ["engaged"])
    with pytest.raises(StableTrackerError, match="no control cycles to plot"):
        plot_log(path, tmp_path / "empty.png")
    assert not (tmp_path / "empty.png").exists()
