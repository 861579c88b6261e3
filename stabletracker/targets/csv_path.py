"""Recorded target paths from CSV files.

Format: a header row naming at least the columns ``t,x,y,z`` (any order, extra columns ignored,
names case-sensitive after stripping spaces), then one row per sample: t in seconds (strictly
increasing, any start), x/y/z in metres, world ENU (z up). At least 4 rows. UTF-8, with or without
a byte-order mark (as spreadsheet programs write it).

Limits checked at the door, each a one-line DataError naming the file and the limit: at most
``MAX_FILE_BYTES``, every value finite, every position within ``MAX_ABS_POSITION_M`` of the
origin, a recording of at most ``MAX_DURATION_S``.

The samples are interpolated by a cubic spline (not-a-knot ends) per axis, or, with
``smooth=True``, by a smoothing spline whose strength is chosen by generalised cross-validation
(for noisy recordings). Velocity and acceleration are the spline's derivatives, resampled on the
grid t = k dt_s from the first row's time (trajectory time 0 = first row), up to the last row.
The result is non-periodic and named after the file stem.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch
from scipy.interpolate import CubicSpline, make_smoothing_spline

from stabletracker.config import NonFiniteValue, parse_finite_float
from stabletracker.errors import DataError
from stabletracker.targets.sampled import SampledTrajectory, curvature_from_derivatives

REQUIRED_COLUMNS = ("t", "x", "y", "z")
MIN_ROWS = 4  # a cubic needs four samples
# Why these limits: a path is resampled at dt_s into memory (an hour at 10 ms is 360,000 samples a
# scene), and a position beyond 10 km is a unit mistake (mm, or latitude/longitude), not a flight.
MAX_FILE_BYTES = 50 * 1024 * 1024
MAX_ABS_POSITION_M = 1.0e4
MAX_DURATION_S = 3600.0


def _read_rows(path: Path) -> np.ndarray:
    """Rows (N, 4) of t, x, y, z; DataError naming the file and line on any defect."""
    if not path.is_file():
        raise DataError(f"{path}: target path file not found")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise DataError(f"{path}: {size:,} bytes, larger than the limit of {MAX_FILE_BYTES:,} bytes (50 MiB)")
    try:
        text = path.read_text(encoding="utf-8-sig")  # -sig: a leading byte-order mark is dropped
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not UTF-8 text (byte {exc.start}); save it as UTF-8 CSV") from None
    rows = _parse_rows(path, text)
    data = np.array([r[1] for r in rows])
    _check_times(path, rows, data)
    _check_positions(path, rows, data)
    return data


def _parse_rows(path: Path, text: str) -> list[tuple[int, list[float]]]:
    """(line number, [t, x, y, z]) per data row, at least MIN_ROWS of them."""
    reader = _csv_rows(path, csv.reader(io.StringIO(text, newline="")))
    header = next(reader, None)
    if header is None:
        raise DataError(f"{path}: empty file, expected a header with columns t,x,y,z")
    names = [h.strip() for h in header]
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        raise DataError(f"{path}: line 1: header lacks column(s) {','.join(missing)} (need t,x,y,z)")
    cols = [names.index(c) for c in REQUIRED_COLUMNS]
    rows = []
    for line_no, row in enumerate(reader, start=2):
        if not any(cell.strip() for cell in row):
            continue  # blank lines (e.g. a trailing newline) carry no sample
        rows.append(_parse_row(path, line_no, row, cols))
    if len(rows) < MIN_ROWS:
        raise DataError(f"{path}: {len(rows)} data row(s), need at least {MIN_ROWS}")
    return rows


def _csv_rows(path: Path, reader) -> Iterator[list[str]]:
    """The reader's rows; its own errors (a NUL byte, an unclosed quote) as one DataError line."""
    try:
        yield from reader
    except csv.Error as exc:
        raise DataError(f"{path}: line {reader.line_num}: not a CSV row ({exc})") from None


def _check_times(path: Path, rows: list[tuple[int, list[float]]], data: np.ndarray) -> None:
    dt = np.diff(data[:, 0])
    if (dt <= 0.0).any():
        bad = int(np.argmax(dt <= 0.0)) + 1
        raise DataError(
            f"{path}: line {rows[bad][0]}: time {data[bad, 0]} s is not after the previous "
            f"row's {data[bad - 1, 0]} s (t must increase strictly)"
        )
    duration_s = float(data[-1, 0] - data[0, 0])
    if duration_s > MAX_DURATION_S:
        raise DataError(f"{path}: recording lasts {duration_s:g} s, longer than the limit of {MAX_DURATION_S:g} s")


def _check_positions(path: Path, rows: list[tuple[int, list[float]]], data: np.ndarray) -> None:
    far = np.abs(data[:, 1:]) > MAX_ABS_POSITION_M
    if far.any():
        row, axis = np.argwhere(far)[0]
        raise DataError(
            f"{path}: line {rows[row][0]}: column {REQUIRED_COLUMNS[1 + axis]}: {data[row, 1 + axis]:g} m is beyond "
            f"the limit of {MAX_ABS_POSITION_M:g} m from the origin (metres expected)"
        )


def _parse_row(path: Path, line_no: int, row: list[str], cols: list[int]) -> tuple[int, list[float]]:
    values = []
    for name, col in zip(REQUIRED_COLUMNS, cols, strict=True):
        cell = row[col].strip() if col < len(row) else ""
        try:
            values.append(parse_finite_float(cell))
        except ValueError as exc:
            what = "non-finite value" if isinstance(exc, NonFiniteValue) else "not a number:"
            raise DataError(f"{path}: line {line_no}: column {name}: {what} {cell!r}") from None
    return line_no, values


def load_csv_path(
    path: str | Path,
    *,
    dt_s: float = 0.01,
    smooth: bool = False,
    dtype: torch.dtype = torch.float32,
) -> SampledTrajectory:
    """Load a recorded path (see the module docstring) as one non-periodic scene."""
    path = Path(path)
    data = _read_rows(path)
    t_rec = data[:, 0] - data[0, 0]
    if smooth:
        splines = [make_smoothing_spline(t_rec, data[:, i]) for i in (1, 2, 3)]
        evaluate = lambda t, nu: np.column_stack([s(t, nu) for s in splines])  # noqa: E731
    else:
        spline = CubicSpline(t_rec, data[:, 1:], bc_type="not-a-knot")
        evaluate = spline  # noqa: E731
    n = int(np.floor(t_rec[-1] / dt_s + 1e-9)) + 1
    if n < 2:
        raise DataError(f"{path}: recording lasts {t_rec[-1]} s, shorter than one step dt_s={dt_s}")
    t_s = np.arange(n) * dt_s
    pos, vel, acc = evaluate(t_s, 0), evaluate(t_s, 1), evaluate(t_s, 2)
    return SampledTrajectory.from_arrays(
        pos, vel, acc, curvature_from_derivatives(vel, acc),
        dt_s=dt_s, periodic=False, name=path.stem, dtype=dtype,
    )  # fmt: skip
