"""The flight log's gaps left by tests/deploy/test_log.py (mutation group `deploy`, deploy/log.py).

What is pinned here by hand values: the log's folder is made however deep, each line is on disk
as soon as it is written (line buffering: a crash keeps every cycle before it), the flown time is
last minus first, a log is read as UTF-8 whatever the locale, and what the plot draws: three
panels sharing the time axis in an 8 x 7 in PNG at 100 dpi (whatever the matplotlibrc says), the
four actions, the thrust and the latency against vehicle time, with their labels and legend.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stabletracker.deploy.log import FlightLog, plot_log, read_log, summarize_log

ROOT = Path(__file__).resolve().parents[2]

# Three cycles whose times do not start at 0 (so a time axis and a sample index differ).
T_S = [2.0, 2.25, 2.5]
ACTIONS = [[0.1, 0.2, 0.3, 0.4], [-0.5, 0.6, -0.7, 0.8], [0.9, -1.0, 0.0, 0.25]]
THRUST = [0.2, 0.3, 0.45]
LATENCY_MS = [1.5, 4.0, 2.5]


def _write_flight(path: Path) -> None:
    log = FlightLog(path)
    log.event("engaged")
    for t_s, action, thrust, lat in zip(T_S, ACTIONS, THRUST, LATENCY_MS, strict=True):
        log.cycle(t_s, "track", np.zeros(2), np.array(action), thrust, np.zeros(3), lat)
    log.close()


def _png_size(png: Path) -> tuple[int, int]:
    """(width, height) px from the PNG's IHDR chunk."""
    head = png.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_the_log_folder_is_made_however_deep(tmp_path):
    path = tmp_path / "a" / "b" / "fly.jsonl"  # two missing folders: mkdir needs parents
    log = FlightLog(path)
    log.event("engaged")
    log.close()
    assert path.read_text() == '{"event": "engaged"}\n'


def test_every_line_is_on_disk_before_the_log_is_closed(tmp_path):
    # Line-buffered: after each write, another reader sees the whole line (a crash keeps it).
    path = tmp_path / "fly.jsonl"
    log = FlightLog(path)
    try:
        log.event("engaged")
        assert path.read_text() == '{"event": "engaged"}\n'
        log.cycle(0.5, "track", np.array([1.0]), np.zeros(4), 0.25, np.zeros(3), 2.0)
        lines = path.read_text().splitlines()
        assert len(lines) == 2 and json.loads(lines[1])["thrust"] == 0.25
    finally:
        log.close()


def test_the_flown_time_is_the_last_cycle_time_minus_the_first(tmp_path):
    path = tmp_path / "fly.jsonl"
    _write_flight(path)  # cycles at 2.0, 2.25 and 2.5 s
    s = summarize_log(path)
    assert s["cycles"] == 3 and s["duration_s"] == pytest.approx(0.5)  # not 2.5 + 2.0
    assert s["latency_p50_ms"] == pytest.approx(2.5) and s["latency_p99_ms"] == pytest.approx(3.97)


def test_a_log_is_read_as_utf8_whatever_the_locale(tmp_path):
    # A UTF-8 event line (another writer's, not escaped as json.dumps does) reads the same in
    # this process and in one whose locale encoding is ASCII (LC_ALL=C without UTF-8 mode).
    path = tmp_path / "fly.jsonl"
    path.write_bytes('{"event": "caf\u00e9"}\n'.encode())
    assert read_log(path) == ([], ["caf\u00e9"])
    env = {**os.environ, "LC_ALL": "C", "LANG": "C", "PYTHONUTF8": "0", "PYTHONCOERCECLOCALE": "0",
           "PYTHONPATH": str(ROOT)}  # fmt: skip
    code = ("import json, sys; from stabletracker.deploy.log import read_log; "
            "print(json.dumps(read_log(sys.argv[1])[1]))")  # fmt: skip
    run = subprocess.run([sys.executable, "-c", code, str(path)], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=60)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout) == ["caf\u00e9"]


def _plotted_figure(monkeypatch, path: Path, png: Path):
    """plot_log's figure, caught as it is saved (plot_log closes it afterwards)."""
    import matplotlib.figure

    saved = []
    original = matplotlib.figure.Figure.savefig

    def savefig(self, *args, **kwargs):
        saved.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    plot_log(path, png)
    (fig,) = saved
    return fig


def test_the_plot_is_three_panels_sharing_time_in_an_8_by_7_inch_png_at_100_dpi(tmp_path, monkeypatch):
    path, png = tmp_path / "fly.jsonl", tmp_path / "fly.png"
    _write_flight(path)
    fig = _plotted_figure(monkeypatch, path, png)
    assert len(fig.axes) == 3
    assert tuple(fig.get_size_inches()) == (8.0, 7.0)
    assert _png_size(png) == (800, 700)
    top, middle, bottom = fig.axes
    shared = top.get_shared_x_axes()
    assert shared.joined(top, middle) and shared.joined(top, bottom)
    # shared x: only the bottom panel labels its ticks
    assert not any(t.get_visible() for t in top.get_xticklabels())
    assert any(t.get_visible() and t.get_text() for t in bottom.get_xticklabels())


def test_the_plot_keeps_100_dpi_under_a_matplotlibrc_with_another(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    path, png = tmp_path / "fly.jsonl", tmp_path / "fly.png"
    _write_flight(path)
    with matplotlib.rc_context({"figure.dpi": 50, "savefig.dpi": 50}):
        plot_log(path, png)
    assert _png_size(png) == (800, 700)


def test_the_action_panel_draws_the_four_actions_against_time_with_their_legend(tmp_path, monkeypatch):
    path, png = tmp_path / "fly.jsonl", tmp_path / "fly.png"
    _write_flight(path)
    ax = _plotted_figure(monkeypatch, path, png).axes[0]
    assert ax.get_ylabel() == "action"
    assert len(ax.lines) == 4
    for k, line in enumerate(ax.lines):
        np.testing.assert_array_equal(line.get_xdata(), T_S)
        np.testing.assert_array_equal(line.get_ydata(), [a[k] for a in ACTIONS])
    legend = ax.get_legend()
    assert legend is not None
    texts = legend.get_texts()
    assert [t.get_text() for t in texts] == ["u thrust", "u roll", "u pitch", "u yaw"]
    assert [t.get_fontsize() for t in texts] == [7.0] * 4
    # four columns: the four entries side by side in one row
    boxes = [t.get_window_extent() for t in texts]
    assert len({round(b.y0, 3) for b in boxes}) == 1
    assert all(a.x1 < b.x0 for a, b in zip(boxes[:-1], boxes[1:], strict=True))


def test_the_thrust_panel_draws_the_thrust_against_time(tmp_path, monkeypatch):
    path, png = tmp_path / "fly.jsonl", tmp_path / "fly.png"
    _write_flight(path)
    ax = _plotted_figure(monkeypatch, path, png).axes[1]
    assert ax.get_ylabel() == "thrust (normalised)"
    (line,) = ax.lines
    np.testing.assert_array_equal(line.get_xdata(), T_S)
    np.testing.assert_array_equal(line.get_ydata(), THRUST)
    assert ax.get_legend() is None


def test_the_latency_panel_draws_small_dots_against_vehicle_time(tmp_path, monkeypatch):
    path, png = tmp_path / "fly.jsonl", tmp_path / "fly.png"
    _write_flight(path)
    ax = _plotted_figure(monkeypatch, path, png).axes[2]
    assert ax.get_ylabel() == "latency (ms)"
    assert ax.get_xlabel() == "vehicle time (s)"
    (line,) = ax.lines
    np.testing.assert_array_equal(line.get_xdata(), T_S)
    np.testing.assert_array_equal(line.get_ydata(), LATENCY_MS)
    assert (line.get_marker(), line.get_linestyle(), line.get_markersize()) == (".", "None", 2.0)
