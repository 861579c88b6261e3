"""Closed evaluation loops: the paper's unseen shapes "8", "B", "D" and a circle.

The paper shows the three evaluation paths only as a figure (scale and curvature variance grow
from 8 to B to D) and gives no coordinates, so these are our own designs (docs/targets.md):

* "8": an 8 m x 3.8 m figure-eight, two circular lobes (r 1.9 m) joined by straight lines that
  cross in the middle (min radius ~1.9 m).
* "B": a letter-B outline, 6.3 m x 10.9 m: straight spine, corners of r 1.5 m, two lobes
  (r 2.4 / 2.9 m) meeting in a notch of r 1.0 m (min radius ~1 m).
* "D": a letter-D outline, the largest (10.1 m x 12 m): a 10.7 m straight spine joined to a
  6 m half circle by straight edges and sharp corners of r 0.65 m (min radius ~0.6 m).

Each is drawn as straight lines and circular arcs (top view), smoothed along the outline with
a Gaussian (sigma 0.2 m, so the curvature is continuous), fitted with a periodic quintic spline
flown at constant height, re-parametrised by arc length and sampled at constant speed. The
loop is closed, so its period is rounded to a whole number of grid steps: the speed differs from
the request by at most dt / (2 * lap time) relative (< 0.1 % for laps over 5 s at dt = 0.01 s).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
import torch
from scipy.integrate import cumulative_trapezoid
from scipy.interpolate import CubicHermiteSpline, CubicSpline, make_interp_spline
from scipy.ndimage import gaussian_filter1d

from stabletracker.errors import ConfigError
from stabletracker.targets.sampled import SampledTrajectory

# Speed profile along the arc: s (N,) m -> (v (N,) m/s, dv/ds (N,) 1/s), periodic in the length.
SpeedProfile = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]

_DENSE = 8192  # arc-length table resolution per loop (relative length error ~1e-8)


class ClosedCurve(Protocol):
    """A closed curve c(u), u periodic with ``period``; ``curve(u, nu)`` is d^nu c/du^nu (N, 3)."""

    period: float

    def __call__(self, u: np.ndarray, nu: int = 0) -> np.ndarray: ...


class SplineLoop:
    """Periodic interpolating spline through points (N, 3) m, chord-length parametrised.

    ``degree`` 3 gives a C2 loop (continuous acceleration); degree 5 a C4 loop, whose jerk is
    continuous too, used for the densely controlled built-in shapes.
    """

    def __init__(self, points: np.ndarray, degree: int = 3) -> None:
        pts = np.vstack([points, points[:1]])
        chord_m = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        self.knots = np.concatenate([[0.0], np.cumsum(chord_m)])
        if degree == 3:  # CubicSpline solves the periodic system much faster for few points
            self._spline = CubicSpline(self.knots, pts, bc_type="periodic")
        else:
            self._spline = make_interp_spline(self.knots, pts, k=degree, bc_type="periodic")
        self.period = float(self.knots[-1])

    def __call__(self, u: np.ndarray, nu: int = 0) -> np.ndarray:
        return self._spline(np.mod(u, self.period), nu)


class CircleLoop:
    """Analytic circle of ``radius_m`` around the origin at ``height_m``, counter-clockwise."""

    def __init__(self, radius_m: float, height_m: float) -> None:
        self.radius_m, self.height_m, self.period = radius_m, height_m, 2.0 * np.pi

    def __call__(self, u: np.ndarray, nu: int = 0) -> np.ndarray:
        # d^nu/du^nu of (r cos u, r sin u) is r (cos, sin)(u + nu pi/2).
        x = self.radius_m * np.cos(u + nu * np.pi / 2)
        y = self.radius_m * np.sin(u + nu * np.pi / 2)
        z = np.full_like(u, self.height_m if nu == 0 else 0.0)
        return np.stack([x, y, z], axis=-1)


def arc_length_table(curve: ClosedCurve) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parameter u (M+1,), arc length s(u) (M+1,) m and its slope ds/du (M+1,) over one period
    of ``curve``."""
    u = np.linspace(0.0, curve.period, _DENSE + 1)
    ds_du = np.linalg.norm(curve(u, 1), axis=1)
    return u, cumulative_trapezoid(ds_du, u, initial=0.0), ds_du


def invert_monotone(
    x_tab: np.ndarray,
    y_tab: np.ndarray,
    slope: Callable[[np.ndarray], np.ndarray],
    y: np.ndarray,
    slope_tab: np.ndarray | None = None,
) -> np.ndarray:
    """x with y(x) = ``y`` for an increasing table y(x) whose derivative ``slope(x)`` is known
    (``slope_tab``: its values at ``x_tab``, when the caller has them already).

    A linear inverse alone has slope errors of order h y''/y' (a timing error a finite
    difference would see), so two Newton steps on the cubic Hermite interpolant follow it.
    """
    hermite = CubicHermiteSpline(x_tab, y_tab, slope(x_tab) if slope_tab is None else slope_tab)
    x = np.interp(y, y_tab, x_tab)
    for _ in range(2):
        x = np.clip(x - (hermite(x) - y) / slope(x), x_tab[0], x_tab[-1])
    return x


def tabulate_loop(
    curve: ClosedCurve,
    speed: float | SpeedProfile,
    *,
    dt_s: float,
    name: str,
    start_fraction: float = 0.0,
    speed_floor_mps: float = 0.2,
    dtype: torch.dtype = torch.float32,
    table: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> SampledTrajectory:
    """Sample a closed curve in time: arc-length parametrised, flown at ``speed`` (m/s or profile);
    ``table``: the curve's :func:`arc_length_table`, when the caller has it already.

    Time along the loop is t(s) = integral ds / max(v(s), speed_floor_mps), so a zero speed stays
    finite. Velocity = c'(s) ds/dt, acceleration = c''(s) (ds/dt)^2 + c'(s) d2s/dt2, curvature =
    |c_u x c_uu| / |c_u|^3. The lap time is rounded to a whole number of grid steps by scaling the
    speed uniformly (factor within dt / (2 * lap) of 1), so sample n is sample 0 again.
    """
    u_tab, s_tab, ds_du = arc_length_table(curve) if table is None else table
    length_m = float(s_tab[-1])
    s0_m = (start_fraction % 1.0) * length_m
    if callable(speed):
        profile = speed
    else:
        profile = lambda s: (np.full_like(s, speed), np.zeros_like(s))  # noqa: E731

    def eff(s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v, dv = profile(np.mod(s_m, length_m))
        slow = v < speed_floor_mps
        return np.where(slow, speed_floor_mps, v), np.where(slow, 0.0, dv)

    # Time of arrival at each arc position, counted from the start point s0.
    s_dense = s0_m + np.linspace(0.0, length_m, max(4 * _DENSE, 1) + 1)
    dtau_ds = 1.0 / eff(s_dense)[0]
    tau_s = cumulative_trapezoid(dtau_ds, s_dense, initial=0.0)
    n = max(int(round(tau_s[-1] / dt_s)), 4)
    scale = tau_s[-1] / (n * dt_s)
    t_s = np.arange(n) * dt_s
    s_k = invert_monotone(s_dense, tau_s, lambda s: 1.0 / eff(s)[0], t_s * scale, dtau_ds)
    v_k, dv_k = eff(s_k)
    sdot = scale * v_k
    sddot = scale * dv_k * sdot  # d(sdot)/dt = scale dv/ds ds/dt
    speed_u = lambda u: np.linalg.norm(curve(u, 1), axis=1)  # noqa: E731 (ds/du)
    u_k = invert_monotone(u_tab, s_tab, speed_u, np.mod(s_k, length_m), ds_du)
    c1, c2 = curve(u_k, 1), curve(u_k, 2)
    g = np.linalg.norm(c1, axis=1, keepdims=True)
    tangent = c1 / g
    # d2c/ds2: the part of c_uu normal to the tangent, divided by |c_u|^2.
    normal_acc = (c2 - np.sum(c1 * c2, axis=1, keepdims=True) / g**2 * c1) / g**2
    vel = tangent * sdot[:, None]
    acc = normal_acc * sdot[:, None] ** 2 + tangent * sddot[:, None]
    curvature = np.linalg.norm(np.cross(c1, c2), axis=1) / g[:, 0] ** 3
    return SampledTrajectory.from_arrays(
        curve(u_k), vel, acc, curvature, dt_s=dt_s, periodic=True, name=name, dtype=dtype
    )


# Outlines as turtle paths (top view): ("line", length_m) or ("arc", radius_m, turn_deg), left
# turns positive. The letters are closed by _close_letter; the 8 closes by symmetry.
_Cmd = tuple[str, float] | tuple[str, float, float]
_OUTLINE_STEP_M = 0.02  # dense outline resolution before smoothing
_SMOOTH_SIGMA_M = 0.2  # Gaussian smoothing along the outline: makes the curvature continuous
_CONTROL_SPACING_M = 0.2  # spline control point spacing after smoothing


def _turtle(heading_deg: float, commands: list[_Cmd]) -> tuple[np.ndarray, float]:
    """Dense points (N, 2) m of a turtle path from the origin, and the final heading in deg."""
    pos, heading = np.zeros(2), np.radians(heading_deg)
    pieces = [pos[None]]
    for cmd in commands:
        if cmd[0] == "line":
            n = max(int(np.ceil(cmd[1] / _OUTLINE_STEP_M)), 1)
            step = np.array([np.cos(heading), np.sin(heading)])
            pieces.append(pos + np.outer(np.arange(1, n + 1) / n * cmd[1], step))
        else:
            radius_m, turn = cmd[1], np.radians(cmd[2])
            n = max(int(np.ceil(radius_m * abs(turn) / _OUTLINE_STEP_M)), 1)
            side = np.sign(turn) * np.pi / 2  # the centre lies on the side we turn to
            centre = pos + radius_m * np.array([np.cos(heading + side), np.sin(heading + side)])
            ang = heading - side + turn * np.arange(1, n + 1) / n
            pieces.append(centre + radius_m * np.column_stack([np.cos(ang), np.sin(ang)]))
            heading += turn
        pos = pieces[-1][-1]
    return np.vstack(pieces), float(np.degrees(heading))


def _close_letter(corner_m: float, body: list[_Cmd]) -> list[_Cmd]:
    """Spine (north) + 90 deg corner + ``body`` + bottom edge + corner, closed exactly.

    ``body`` starts heading east after the top-left corner and must end heading west; the
    bottom edge and the spine length are solved so that the path returns to its start.
    """
    top = [("arc", corner_m, -90.0)] + body
    points, heading = _turtle(90.0, top)
    end_xy = points[-1]
    if abs((heading - 180.0) % 360.0) > 1e-9:
        raise AssertionError("letter body must end heading west")
    spine_m = -(end_xy[1] + corner_m)
    return [("line", spine_m)] + top + [("line", end_xy[0] - corner_m), ("arc", corner_m, -90.0)]


def _eight_outline() -> tuple[float, list[_Cmd]]:
    """Two circles (radius 1.9 m, centres +-2.1 m on x) joined by crossing tangent lines."""
    radius_m, centre_m = 1.9, 2.1
    tangent_deg = float(np.degrees(np.arcsin(radius_m / centre_m)))
    line_m = float(np.sqrt(centre_m**2 - radius_m**2))
    lobe_deg = 180.0 + 2.0 * tangent_deg
    cmds: list[_Cmd] = [
        ("line", line_m), ("arc", radius_m, -lobe_deg), ("line", 2 * line_m),
        ("arc", radius_m, lobe_deg), ("line", line_m),
    ]  # fmt: skip
    return tangent_deg, cmds


def _b_outline() -> tuple[float, list[_Cmd]]:
    """Letter B: corners r 1.5 m, lobes r 2.4 / 2.9 m meeting in a notch of r 1.0 m."""
    lobe_turn = -(180.0 - 40.0)  # each lobe turns 140 deg, the notch 180 - 2*40 = 100 deg back
    body: list[_Cmd] = [
        ("line", 2.2),
        ("arc", 2.4, lobe_turn),
        ("arc", 1.0, 100.0),
        ("arc", 2.9, lobe_turn),
    ]
    return 90.0, _close_letter(1.5, body)


def _d_outline() -> tuple[float, list[_Cmd]]:
    """Letter D: spine, 3.5 m edges, a 6 m radius half circle, sharp corners r 0.65 m."""
    return 90.0, _close_letter(0.65, [("line", 3.5), ("arc", 6.0, -180.0)])


def _resample_closed(xy: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points (N, 2) evenly spaced by arc length (step ~``spacing_m``) along a closed polyline."""
    loop = np.vstack([xy, xy[:1]])
    s_m = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))])
    n = max(int(round(s_m[-1] / spacing_m)), 8)
    s_new = np.arange(n) * s_m[-1] / n  # even steps all the way round, including the wrap
    return np.column_stack([np.interp(s_new, s_m, loop[:, i]) for i in (0, 1)])


def smooth_outline(xy: np.ndarray) -> np.ndarray:
    """Spline control points (N, 2) m of a closed polyline of lines and arcs (M, 2) m: resampled,
    Gaussian-smoothed along the arc (continuous curvature) and spaced for a degree-5 SplineLoop."""
    dense = _resample_closed(xy, _OUTLINE_STEP_M)
    step_m = np.linalg.norm(dense[1] - dense[0])
    smooth = gaussian_filter1d(dense, _SMOOTH_SIGMA_M / step_m, axis=0, mode="wrap")
    return _resample_closed(smooth, _CONTROL_SPACING_M)


def _outline(name: str) -> np.ndarray:
    """Centred, smoothed top-view spline control points (N, 2) m of a built-in letter shape."""
    heading_deg, cmds = {"8": _eight_outline, "B": _b_outline, "D": _d_outline}[name]()
    xy = smooth_outline(_turtle(heading_deg, cmds)[0][:-1])
    return xy - 0.5 * (xy.min(axis=0) + xy.max(axis=0))


SHAPE_NAMES = ("8", "B", "D", "circle")
CIRCLE_RADIUS_M = 3.0


def shape_curve(name: str, height_m: float = 1.5) -> ClosedCurve:
    """The closed curve of built-in shape ``name`` at flight height ``height_m``."""
    if name == "circle":
        return CircleLoop(CIRCLE_RADIUS_M, height_m)
    if name not in SHAPE_NAMES:
        raise ConfigError(f"unknown shape '{name}' (valid: {', '.join(SHAPE_NAMES)})")
    xy = _outline(name)
    return SplineLoop(np.column_stack([xy, np.full(len(xy), height_m)]), degree=5)


def _check_speed(speed_mps: float) -> None:
    if not speed_mps > 0.0:
        raise ConfigError(f"target speed_mps must be > 0, got {speed_mps}")


def builtin_shape(
    name: str,
    speed_mps: float,
    *,
    dt_s: float = 0.01,
    height_m: float = 1.5,
    start_fraction: float = 0.0,
    dtype: torch.dtype = torch.float32,
) -> SampledTrajectory:
    """One scene flying built-in shape ``name`` ("8", "B", "D", "circle") at ``speed_mps``.

    ``start_fraction`` in [0, 1) picks the start point as a fraction of the loop length.
    """
    curve = shape_curve(name, height_m)
    _check_speed(speed_mps)
    return tabulate_loop(curve, speed_mps, dt_s=dt_s, name=name, start_fraction=start_fraction, dtype=dtype)


def circle(
    radius_m: float = CIRCLE_RADIUS_M,
    speed_mps: float = 1.5,
    *,
    dt_s: float = 0.01,
    height_m: float = 1.5,
    start_fraction: float = 0.0,
    dtype: torch.dtype = torch.float32,
) -> SampledTrajectory:
    """Counter-clockwise circle of ``radius_m`` around the origin, constant ``speed_mps``."""
    if not radius_m > 0.0:
        raise ConfigError(f"circle radius_m must be > 0, got {radius_m}")
    _check_speed(speed_mps)
    return tabulate_loop(
        CircleLoop(radius_m, height_m),
        speed_mps,
        dt_s=dt_s,
        name="circle",
        start_fraction=start_fraction,
        dtype=dtype,
    )


def shape_geometry(name: str) -> dict[str, float]:
    """Geometry of a built-in shape, measured on its curve (uniform in arc length).

    Returns length_m (loop length), min_radius_m (smallest radius of curvature), width_m and
    height_m (top-view bounding box along x and y; not the flight altitude) and
    curvature_std_inv_m (standard deviation of the curvature along the arc, 1/m).
    """
    curve = shape_curve(name)
    u_tab, s_tab, _ = arc_length_table(curve)
    u = np.interp(np.linspace(0.0, s_tab[-1], 20001)[:-1], s_tab, u_tab)  # ~uniform in s
    c1, c2, xy = curve(u, 1), curve(u, 2), curve(u)[:, :2]
    kappa = np.linalg.norm(np.cross(c1, c2), axis=1) / np.linalg.norm(c1, axis=1) ** 3
    extent = xy.max(axis=0) - xy.min(axis=0)
    return {
        "length_m": float(s_tab[-1]),
        "min_radius_m": float(1.0 / kappa.max()),
        "width_m": float(extent[0]),
        "height_m": float(extent[1]),
        "curvature_std_inv_m": float(kappa.std()),
    }
