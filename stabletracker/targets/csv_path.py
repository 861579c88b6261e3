"""Recorded target paths from CSV files.

Format: a header row naming at least the columns ``t,x,y,z`` (any order, extra columns ignored,
names case-sensitive after stripping spaces), then one row per sample: t in seconds (strictly
increasing, any start), x/y/z in metres, world ENU (z up). At least 4 rows.

The samples are interpolated by a cubic spline (not-a-knot ends) per axis, or, with
``smooth=True``, by a smoothing spline whose strength is chosen by generalised cross-validation
(for noisy recordings). Velocity and acceleration are the spline's derivatives, resampled on the
grid t = k dt_s from the first row's time (trajectory time 0 = first row), up to the last row.
The result is non-periodic and named after the file stem.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import torch
from scipy.interpolate import CubicSpline, make_smoothing_spline

from stabletracker.config import NonFiniteValue, parse_finite_float
from stabletracker.errors import DataError
from stabletracker.targets.sampled import SampledTrajectory, curvature_from_derivatives

REQUIRED_COLUMNS = ("t", "x", "y", "z")
MIN_ROWS = 4  # a cubic needs four samples


def _read_rows(path: Path) -> np.ndarray:
    """Rows (N, 4) of t, x, y, z; DataError naming the file and line on any defect."""
    if not path.is_file():
        raise DataError(f"{path}: target path file not found")
    with path.open(newline="") as handle:
        reader = csv.reader(handle)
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
    data = np.array([r[1] for r in rows])
    dt = np.diff(data[:, 0])
    if (dt <= 0.0).any():
        bad = int(np.argmax(dt <= 0.0)) + 1
        raise DataError(
            f"{path}: line {rows[bad][0]}: time {data[bad, 0]} s is not after the previous "
            f"row's {data[bad - 1, 0]} s (t must increase strictly)"
        )
    return data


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
