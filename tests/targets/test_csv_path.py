"""Recorded CSV paths: a good circle file and each malformed case."""

import math

import numpy as np
import pytest
import torch

from stabletracker.errors import DataError
from stabletracker.targets import load_csv_path


def _write(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def test_circle_at_20_hz_gives_velocity_within_2_percent(tmp_path):
    radius, omega = 3.0, 0.5  # 1.5 m/s
    t = np.arange(0.0, 12.0 + 1e-9, 0.05)  # 20 Hz
    # extra column and shuffled order: only the names matter
    lines = ["quality, z, y, t, x"] + [
        f"1,1.5,{radius * math.sin(omega * s)},{s + 100.0},{radius * math.cos(omega * s)}" for s in t
    ]
    tr = load_csv_path(_write(tmp_path / "loop_run.csv", lines), dtype=torch.float64)
    assert tr.names == ("loop_run",) and not bool(tr.periodic[0])
    assert abs(float(tr.duration_s[0]) - 12.0) < 1e-9  # time zero = first row (t = 100 s)
    n = int(tr.n_samples[0])
    ts = np.arange(n) * tr.dt_s
    vel_true = radius * omega * np.column_stack([-np.sin(omega * ts), np.cos(omega * ts), 0 * ts])
    err = np.linalg.norm(tr.vel_w[0].numpy() - vel_true, axis=1) / (radius * omega)
    assert err.max() < 0.02
    acc_true = -(omega**2) * tr.pos_w[0].numpy()[:, :2]
    interior = slice(100, n - 100)  # spline end conditions: judge acc 1 s away from the ends
    assert np.abs(tr.acc_w[0].numpy()[interior, :2] - acc_true[interior]).max() < 0.02 * 0.75
    assert np.abs(tr.curvature_inv_m[0].numpy()[interior] - 1 / radius).max() < 0.01


def test_smoothing_spline_tolerates_noise(tmp_path):
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 10.0, 0.05)
    x = 1.5 * t + rng.normal(0.0, 0.01, t.size)  # straight line at 1.5 m/s, 1 cm noise
    lines = ["t,x,y,z"] + [f"{a},{b},0,1" for a, b in zip(t, x, strict=True)]
    tr = load_csv_path(_write(tmp_path / "noisy.csv", lines), smooth=True, dtype=torch.float64)
    vx = tr.vel_w[0, 50:-50, 0].numpy()
    assert np.abs(vx - 1.5).max() < 0.1


GOOD = ["0,0,0,0", "1,1,1,1", "2,2,2,2", "3,3,3,3"]
BAD = {  # case: (file lines, expected message); line numbers count the header as line 1
    "missing_column": (["t,x,y", "0,0,0", "1,1,1", "2,2,2", "3,3,3"], "line 1: header lacks"),
    "non_numeric": (["t,x,y,z", *GOOD[:1], "1,1,abc,1", *GOOD[2:]], "line 3: column y: not a"),
    "nan": (["t,x,y,z", *GOOD[:2], "2,nan,2,2", *GOOD[3:]], "line 4: column x: non-finite"),
    "inf": (["t,x,y,z", *GOOD[:1], "1,1,1,inf", *GOOD[2:]], "line 3: column z: non-finite"),
    "not_increasing": (["t,x,y,z", *GOOD[:2], "1,2,2,2", *GOOD[3:]], "line 4: time 1.0 s is not"),
    "too_few": (["t,x,y,z", *GOOD[:3]], "3 data row\\(s\\), need at least 4"),
    "short_row": (["t,x,y,z", *GOOD[:1], "1,1,1", *GOOD[2:]], "line 3: column z: not a number"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_file_gives_one_line_data_error(tmp_path, case):
    lines, message = BAD[case]
    path = _write(tmp_path / f"{case}.csv", lines)
    with pytest.raises(DataError, match=message) as info:
        load_csv_path(path)
    text = str(info.value)
    assert str(path) in text and "\n" not in text


def test_missing_file(tmp_path):
    path = tmp_path / "nope.csv"
    with pytest.raises(DataError, match="not found") as info:
        load_csv_path(path)
    assert str(path) in str(info.value)


def test_empty_file_gives_the_documented_one_line_error(tmp_path):
    for name, text in (("empty.csv", ""), ("blank.csv", "\n")):
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(DataError) as info:
            load_csv_path(path)
        text = str(info.value)
        if name == "empty.csv":  # no header row at all
            assert text == f"{path}: empty file, expected a header with columns t,x,y,z"
        else:  # a blank first line is a header without the columns
            assert text == f"{path}: line 1: header lacks column(s) t,x,y,z (need t,x,y,z)"


def test_recording_shorter_than_one_step_gives_the_documented_one_line_error(tmp_path):
    # Four rows (enough for the cubic) spanning 3 ms, resampled at dt_s = 10 ms: one grid point
    # only, so no velocity could be resampled. 20 ms at 10 ms gives 3 points and loads.
    lines = ["t,x,y,z", "0,0,0,1", "0.001,0.001,0,1", "0.002,0.002,0,1", "0.003,0.003,0,1"]
    path = _write(tmp_path / "blip.csv", lines)
    with pytest.raises(DataError) as info:
        load_csv_path(path, dt_s=0.01)
    assert str(info.value) == f"{path}: recording lasts 0.003 s, shorter than one step dt_s=0.01"
    ok = _write(tmp_path / "short.csv", ["t,x,y,z", "0,0,0,1", "0.005,0.005,0,1", "0.01,0.01,0,1", "0.02,0.02,0,1"])
    tr = load_csv_path(ok, dt_s=0.01, dtype=torch.float64)
    assert int(tr.n_samples[0]) == 3
    assert torch.allclose(tr.vel_w[0, :3, 0], torch.ones(3, dtype=torch.float64), atol=1e-9)  # x = t exactly


def test_edges_of_the_reader_blank_lines_short_rows_two_steps_and_dtype(tmp_path):
    """Each edge worked out by hand: a blank line between rows is skipped (the rows after it
    count); a row missing a column names the column and shows the empty cell; a recording of
    exactly one step dt (n = 2 samples) is long enough; the result has the dtype asked for; a
    time that does not increase names both times."""
    rows = ["t,x,y,z", "0,0,0,1", "0.004,1,2,1", "", "0.008,2,4,1", "0.01,3,6,1"]
    tr = load_csv_path(_write(tmp_path / "blank.csv", rows), dtype=torch.float64)
    assert tr.pos_w.dtype == torch.float64 and int(tr.n_samples[0]) == 2  # 0 and 0.01 s
    assert load_csv_path(tmp_path / "blank.csv").pos_w.dtype == torch.float32  # the default
    assert float(tr.pos_w[0, 1, 1]) == pytest.approx(6.0)  # the last row, after the blank line
    with pytest.raises(DataError, match=r"line 3: column z: not a number: ''$"):
        load_csv_path(_write(tmp_path / "short.csv", ["t,x,y,z", "0,0,0,1", "0.1,1,2"]))
    with pytest.raises(DataError, match=r"line 4: time 0.1 s is not after the previous row's 0.2 s"):
        load_csv_path(_write(tmp_path / "back.csv", ["t,x,y,z", "0,0,0,1", "0.2,1,2,1", "0.1,2,4,1", "0.3,3,6,1"]))


def test_smoothing_keeps_each_axis_its_own_column(tmp_path):
    # x = t, y = 2 t, z = 3 + 0 t: a smoothing spline of a straight line is the line itself.
    t = np.arange(0.0, 2.0 + 1e-9, 0.05)
    lines = ["t,x,y,z"] + [f"{s},{s},{2 * s},3" for s in t]
    tr = load_csv_path(_write(tmp_path / "line.csv", lines), smooth=True, dtype=torch.float64)
    n = int(tr.n_samples[0])
    ts = torch.arange(n, dtype=torch.float64) * tr.dt_s
    expected = torch.stack((ts, 2 * ts, torch.full_like(ts, 3.0)), -1)
    assert torch.allclose(tr.pos_w[0, :n], expected, atol=1e-6)


LINE = ["t,x,y,z", *GOOD]
DOOR = {  # case: (file bytes, expected message): the limits checked before any spline is fitted
    "not_utf8": (("\n".join(LINE) + "\n# caf\xe9\n").encode("latin-1"), r"not UTF-8 text \(byte \d+\)"),
    "nul_byte": ("\n".join([*LINE[:2], "1,1,\0,1", *LINE[3:]]).encode(), r"line 3: column y: not a number"),
    "huge_field": ("\n".join([*LINE[:2], '1,1,"' + "9" * 200_000 + '",1', *LINE[3:]]).encode(),
                   r"line 3: not a CSV row"),
    "far_position": ("\n".join([*LINE[:3], "2,2,20000,2", *LINE[4:]]).encode(),
                     r"line 4: column y: 20000 m is beyond the limit of 10000 m from the origin"),
    "long_recording": ("\n".join([*LINE[:4], "3601,3,3,3"]).encode(), r"lasts 3601 s, longer than the limit of 3600 s"),
}


@pytest.mark.parametrize("case", sorted(DOOR))
def test_door_limits_give_one_line_data_errors_naming_file_and_limit(tmp_path, case):
    data, message = DOOR[case]
    path = tmp_path / f"{case}.csv"
    path.write_bytes(data)
    with pytest.raises(DataError, match=message) as info:
        load_csv_path(path)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)


def test_a_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "excel.csv"
    path.write_bytes(b"\xef\xbb\xbf" + ("\r\n".join(LINE) + "\r\n").encode())  # as a spreadsheet saves it
    assert int(load_csv_path(path, dt_s=0.5).n_samples[0]) == 7


def test_a_file_over_the_size_limit_is_refused_before_it_is_read(tmp_path, monkeypatch):
    from stabletracker.targets import csv_path

    path = _write(tmp_path / "big.csv", LINE)
    monkeypatch.setattr(csv_path, "MAX_FILE_BYTES", path.stat().st_size - 1)
    with pytest.raises(DataError, match=r"bytes, larger than the limit of [\d,]+ bytes"):
        load_csv_path(path)
