"""Random closed training paths (the paper's domain randomisation of target motion).

Each scene is a periodic cubic spline through 4-6 control points placed at sorted, jittered
angles around the origin with random radii, so the control polygon is star-shaped and the loop
winds once around the origin: a simple loop, never a figure-eight. Loops whose spline still
crosses itself, turns sharper than ``min_turn_radius_m`` or comes close to the held-out
evaluation shapes B and D (``holdout_min_distance``) are redrawn. The speed is drawn per
control point and interpolated periodically along the arc (monotone PCHIP, so it never leaves
[speed_min, speed_max]); altitude is drawn per control point.

The ranges deliberately include tight turns (radii from 1.5 m next to 6 m make dents of ~1 m
turn radius) and fast speed changes: a prototype trained on gentle paths failed at 3 m/s
(docs/sources.md, our own early measurements).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import torch
from scipy.interpolate import PchipInterpolator

from stabletracker.errors import ConfigError
from stabletracker.targets.sampled import SampledTrajectory
from stabletracker.targets.shapes import (
    SpeedProfile,
    SplineLoop,
    arc_length_table,
    shape_curve,
    smooth_outline,
    tabulate_loop,
)


@dataclasses.dataclass(frozen=True)
class RandomPathConfig:
    """Ranges of the random training loops (uniform draws)."""

    n_points_min: int = 4
    """fewest spline control points per loop"""
    n_points_max: int = 6
    """most spline control points per loop"""
    radius_min_m: float = 1.5
    """smallest control point distance from the loop centre, m"""
    radius_max_m: float = 6.0
    """largest control point distance from the loop centre, m"""
    corner_fraction: float = 0.0
    """share of loops drawn as rounded polygons (straight edges, circular corners) instead of
    splines through the control points: long straights into sustained tight turns"""
    corner_radius_min_m: float = 0.5
    """smallest corner radius of a rounded polygon, m"""
    corner_radius_max_m: float = 2.5
    """largest corner radius of a rounded polygon (shrunk where the edges are short), m"""
    stretch_max: float = 1.0
    """loops are stretched along a random horizontal axis by a factor drawn from [1, stretch_max]:
    elongated loops make the drone fly at the target's speed instead of circling inside the loop"""
    mirror_fraction: float = 0.5
    """share of loops mirrored (y -> -y), which reverses their sense of travel. The control points
    go round by increasing angle, so an unmirrored loop turns left almost all the time; policies
    trained on those only held the distance in left turns (docs/training.md, the handedness)"""
    angle_jitter: float = 0.35
    """control angles move by up to this fraction of the mean angular gap (< 0.5 keeps order)"""
    speed_min_mps: float = 0.0
    """slowest control point speed, m/s"""
    speed_max_mps: float = 4.0
    """fastest control point speed, m/s"""
    speed_floor_mps: float = 0.2
    """speed used for timing where the drawn speed is lower, so a zero speed stays finite, m/s"""
    altitude_min_m: float = 1.0
    """lowest control point height, m"""
    altitude_max_m: float = 2.0
    """highest control point height, m"""
    min_turn_radius_m: float = 0.4
    """loops turning sharper than this are redrawn (they would be near-cusps), m"""
    holdout_min_distance: float = 0.15
    """loops closer than this to an evaluation shape (B, D) are redrawn; normalised Hausdorff
    distance (see holdout_distance), 0 disables the check"""
    dt_s: float = 0.01
    """time grid step of the tabulated paths, s"""
    max_tries: int = 100
    """redraws per scene before giving up"""

    def __post_init__(self) -> None:
        if self.n_points_min < 3:
            raise ConfigError(f"n_points_min must be >= 3, got {self.n_points_min}")
        nonneg = ("radius_min_m", "speed_min_mps", "speed_floor_mps", "altitude_min_m",
                  "min_turn_radius_m", "holdout_min_distance")  # fmt: skip
        for name in nonneg:
            if getattr(self, name) < 0.0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        ordered = (
            ("n_points_min", "n_points_max"),
            ("radius_min_m", "radius_max_m"),
            ("speed_min_mps", "speed_max_mps"),
            ("altitude_min_m", "altitude_max_m"),
        )
        for lo, hi in ordered:
            if getattr(self, lo) > getattr(self, hi):
                raise ConfigError(f"{lo} ({getattr(self, lo)}) must not exceed {hi} ({getattr(self, hi)})")
        if not self.radius_min_m > 0.0 or not self.speed_max_mps > 0.0:
            raise ConfigError("radius_min_m and speed_max_mps must be > 0")
        if not self.speed_floor_mps > 0.0 or not self.dt_s > 0.0:
            raise ConfigError("speed_floor_mps and dt_s must be > 0")
        if not 0.0 <= self.angle_jitter < 0.5:
            raise ConfigError(f"angle_jitter must lie in [0, 0.5), got {self.angle_jitter}")
        if not 0.0 <= self.mirror_fraction <= 1.0:
            raise ConfigError(f"mirror_fraction must lie in [0, 1], got {self.mirror_fraction}")
        if not 0.0 <= self.corner_fraction <= 1.0:
            raise ConfigError(f"corner_fraction must lie in [0, 1], got {self.corner_fraction}")
        if not 0.0 < self.corner_radius_min_m <= self.corner_radius_max_m:
            raise ConfigError("need 0 < corner_radius_min_m <= corner_radius_max_m")
        if not self.stretch_max >= 1.0:
            raise ConfigError(f"stretch_max must be >= 1, got {self.stretch_max}")
        if self.max_tries < 1:
            raise ConfigError(f"max_tries must be >= 1, got {self.max_tries}")


def polyline_self_intersects(xy: np.ndarray) -> bool:
    """Whether the closed polyline through points (M, 2) crosses itself (non-adjacent edges)."""
    a, b = xy, np.roll(xy, -1, axis=0)  # edge i runs a[i] -> b[i]

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        # sign of the cross product (q - p) x (r - p) for every edge pair (broadcast (M, M))
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                       - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))  # fmt: skip

    ai, bi, aj, bj = a[:, None], b[:, None], a[None, :], b[None, :]
    cross = (orient(ai, bi, aj) * orient(ai, bi, bj) < 0) & (orient(aj, bj, ai) * orient(aj, bj, bi) < 0)
    m = len(xy)
    i, j = np.triu_indices(m, k=2)
    keep = ~((i == 0) & (j == m - 1))  # first and last edges share a vertex
    return bool(cross[i[keep], j[keep]].any())


HOLDOUT_SHAPES = ("B", "D")  # the 8 needs no check: a simple loop never crosses itself
_OUTLINE_POINTS = 64
_BOUND_SKIP = 0.3  # above this lower bound the exact distance is not needed by any check


def normalised_outline(xy: np.ndarray, n: int = _OUTLINE_POINTS) -> np.ndarray:
    """Closed outline (M, 2) resampled to ``n`` points evenly by arc length, centred on its
    centroid and scaled to unit RMS radius, so shapes compare independent of size and place."""
    loop = np.vstack([xy, xy[:1]])
    s_m = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))])
    s_new = np.arange(n) * s_m[-1] / n
    even = np.column_stack([np.interp(s_new, s_m, loop[:, i]) for i in (0, 1)])
    even = even - even.mean(axis=0)
    return even / np.sqrt((even**2).sum(axis=1).mean())


@functools.lru_cache(maxsize=1)
def _holdout_variants() -> np.ndarray:
    """(V, n, 2) normalised B and D outlines, mirrored and rotated in 5 deg steps."""
    out = []
    for name in HOLDOUT_SHAPES:
        curve = shape_curve(name)
        ref = normalised_outline(curve(np.linspace(0.0, curve.period, 1025)[:-1])[:, :2])
        for mirror in (1.0, -1.0):
            for angle in np.radians(np.arange(0.0, 360.0, 5.0)):
                c, s = np.cos(angle), np.sin(angle)
                out.append((ref * [mirror, 1.0]) @ np.array([[c, s], [-s, c]]))
    return np.array(out, dtype=np.float32)  # float32 halves the cost of the comparison


@functools.lru_cache(maxsize=1)
def _holdout_squared_radii() -> np.ndarray:
    """(V, n) squared distance of each point of :func:`_holdout_variants` from the centre."""
    return (_holdout_variants() ** 2).sum(axis=2)


def holdout_distance(xy: np.ndarray, exact_below: float = _BOUND_SKIP) -> float:
    """Smallest symmetric Hausdorff distance between the normalised outline of ``xy`` (M, 2)
    and the normalised B / D outlines over mirror images and rotations (5 deg steps).

    Exact when it is below ``exact_below``; a value at or above it may be returned as a lower
    bound instead (it is then still at or above ``exact_below``, so a check ``>= exact_below``
    decides as the exact distance would). Values above 0.3 may be a lower bound in any case."""
    refs = _holdout_variants()
    cand = normalised_outline(xy).astype(np.float32)
    # Both outlines are centred, so the Hausdorff distance is at least the difference of their
    # largest (and of their smallest) radii: a cheap bound that spares most full comparisons.
    r_cand, r_refs = np.linalg.norm(cand, axis=1), np.linalg.norm(refs[:: len(refs) // 2], axis=2)
    bound = np.maximum(np.abs(r_refs.max(axis=1) - r_cand.max()), np.abs(r_refs.min(axis=1) - r_cand.min()))
    if bound.min() > _BOUND_SKIP:
        return float(bound.min())
    # Squared distances d2[v, j, i] between reference point j of variant v and candidate point i,
    # as |a|^2 + |b|^2 - 2 a.b (a matmul instead of a cdist). Each a.b is one element of a float32
    # matmul, whose value does not depend on the matrix it is part of (tests/targets pin this),
    # so the subsets below hold the very numbers of the whole (V, n, n).
    n_refs, n_points = refs.shape[:2]
    r2, c2 = _holdout_squared_radii(), (cand**2).sum(axis=1)
    # A lower bound per variant from every 16th point on each side (a directed distance over a
    # subset of points is at most the whole one): variants already at or above exact_below are
    # left out of the full comparison, which then runs for 12 of 288 on average (918 draws, 2026-12-25).
    step = len(cand) // 4
    dot_cand = (cand[::step] @ refs.reshape(-1, 2).T).reshape(-1, n_refs, n_points)  # [i, v, j]
    to_refs = c2[::step, None, None] + r2[None] - 2.0 * dot_cand
    dot_refs = (refs[:, ::step].reshape(-1, 2) @ cand.T).reshape(n_refs, -1, len(cand))  # [v, j, i]
    to_cand = c2[None, None, :] + r2[:, ::step, None] - 2.0 * dot_refs
    lower = np.maximum(to_refs.min(axis=2).max(axis=0), to_cand.min(axis=2).max(axis=1))
    # The same float32 square root as the result below, compared in float64 like the caller's check.
    near = np.sqrt(np.maximum(lower, 0.0)).astype(np.float64) < exact_below
    dot = (refs[near].reshape(-1, 2) @ cand.T).reshape(-1, n_points, len(cand))
    d2 = c2[None, None, :] + r2[near][:, :, None] - 2.0 * dot
    both = np.maximum(d2.min(axis=1).max(axis=1), d2.min(axis=2).max(axis=1))
    return float(np.sqrt(max(np.concatenate([both, lower[~near]]).min(), 0.0)))


def _draw(rand: torch.Generator, cfg: RandomPathConfig) -> tuple[np.ndarray, np.ndarray]:
    """Control points (n, 3) m and control speeds (n,) m/s of one candidate loop."""

    def u(*shape: int) -> np.ndarray:
        return torch.rand(shape, generator=rand, dtype=torch.float64).numpy()

    span = cfg.n_points_max - cfg.n_points_min + 1
    n = cfg.n_points_min + min(int(u(1)[0] * span), span - 1)
    angle = 2.0 * np.pi * (np.arange(n) + cfg.angle_jitter * (2.0 * u(n) - 1.0)) / n
    angle = angle + 2.0 * np.pi * u(1)[0]
    radius_m = cfg.radius_min_m + (cfg.radius_max_m - cfg.radius_min_m) * u(n)
    alt_m = cfg.altitude_min_m + (cfg.altitude_max_m - cfg.altitude_min_m) * u(n)
    speed = cfg.speed_min_mps + (cfg.speed_max_mps - cfg.speed_min_mps) * u(n)
    points = np.column_stack([radius_m * np.cos(angle), radius_m * np.sin(angle), alt_m])
    if cfg.stretch_max > 1.0:  # drawn last, so configs without stretch keep their loops
        points[:, 0] *= 1.0 + (cfg.stretch_max - 1.0) * u(1)[0]
    return points, speed


def _rounded_polygon(vertices: np.ndarray, radius_m: float) -> SplineLoop:
    """Closed loop through star-shaped ``vertices`` (n, 3) m: straight edges joined by circular
    arcs of ``radius_m`` (smaller where an edge is too short for it), at their mean height."""
    xy = vertices[:, :2]
    prev, nxt = np.roll(xy, 1, axis=0), np.roll(xy, -1, axis=0)
    to_prev, to_next = prev - xy, nxt - xy
    len_prev, len_next = np.linalg.norm(to_prev, axis=1), np.linalg.norm(to_next, axis=1)
    a, b = to_prev / len_prev[:, None], to_next / len_next[:, None]
    half = 0.5 * np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0))  # half the inner angle
    # The tangent points of both neighbouring corners must fit on each edge: t_i <= 0.45 |edge|.
    t_max = 0.45 * np.minimum(len_prev, len_next)
    r = np.minimum(radius_m, t_max * np.tan(half))
    t = r / np.tan(half)
    pieces = []
    for i in range(len(xy)):
        p1, p2 = xy[i] + a[i] * t[i], xy[i] + b[i] * t[i]
        bis = (a[i] + b[i]) / np.linalg.norm(a[i] + b[i])
        centre = xy[i] + bis * r[i] / np.sin(half[i])
        ang1, ang2 = (np.arctan2(*(p - centre)[::-1]) for p in (p1, p2))
        sweep = (ang2 - ang1 + np.pi) % (2 * np.pi) - np.pi  # the short way round
        ang = ang1 + sweep * np.linspace(0.0, 1.0, max(int(np.ceil(r[i] * abs(sweep) / 0.02)), 2))
        pieces.append(centre + r[i] * np.column_stack([np.cos(ang), np.sin(ang)]))
    control = smooth_outline(np.vstack(pieces))  # the straights are the gaps between the arcs
    height = np.full(len(control), float(vertices[:, 2].mean()))
    return SplineLoop(np.column_stack([control, height]), degree=5)


def _speed_profile(
    loop: SplineLoop, table: tuple[np.ndarray, np.ndarray, np.ndarray], speed_mps: np.ndarray,
    knots_u: np.ndarray | None = None,
) -> SpeedProfile:
    """v(s), dv/ds along the arc of ``loop`` (``table``: its :func:`arc_length_table`) through the
    speeds at ``knots_u`` (default: the control points), periodic monotone (PCHIP)."""
    u_tab, s_tab = table[:2]
    length_m = float(s_tab[-1])
    knots_u = loop.knots[:-1] if knots_u is None else knots_u
    s_knot = np.interp(knots_u, u_tab, s_tab)
    # Two wrapped knots on each side make the PCHIP slopes at s = 0 and s = L identical.
    s_ext = np.concatenate([s_knot[-2:] - length_m, s_knot, s_knot[:2] + length_m])
    v_ext = np.concatenate([speed_mps[-2:], speed_mps, speed_mps[:2]])
    pchip = PchipInterpolator(s_ext, v_ext)
    dpchip = pchip.derivative()
    return lambda s: (pchip(s), dpchip(s))


def _acceptable(loop: SplineLoop, cfg: RandomPathConfig) -> bool:
    u = np.linspace(0.0, loop.period, 513)[:-1]
    c1, c2 = loop(u, 1), loop(u, 2)
    kappa = np.linalg.norm(np.cross(c1, c2), axis=1) / np.linalg.norm(c1, axis=1) ** 3
    if cfg.min_turn_radius_m > 0.0 and kappa.max() * cfg.min_turn_radius_m > 1.0:
        return False
    if polyline_self_intersects(loop(u[::2])[:, :2]):
        return False
    if cfg.holdout_min_distance <= 0.0:
        return True
    return holdout_distance(loop(u)[:, :2], cfg.holdout_min_distance) >= cfg.holdout_min_distance


def random_closed_splines(
    num_scenes: int,
    generator: torch.Generator,
    cfg: RandomPathConfig = RandomPathConfig(),  # noqa: B008 (frozen, safe as a default)
    *,
    dtype: torch.dtype = torch.float32,
) -> SampledTrajectory:
    """``num_scenes`` random closed loops, periodic, names "random0", "random1", ...

    Deterministic given the state of ``generator`` (all draws go through it, in scene order).
    Raises ConfigError if a scene needs more than ``cfg.max_tries`` draws.
    """
    if num_scenes < 1:
        raise ConfigError(f"num_scenes must be >= 1, got {num_scenes}")
    scenes = []
    for index in range(num_scenes):
        loop, speed_mps, knots_u = _draw_loop(generator, cfg)
        table = arc_length_table(loop)  # once per loop: the speed profile and the tabulation share it
        profile = _speed_profile(loop, table, speed_mps, knots_u)
        scenes.append(
            tabulate_loop(loop, profile, dt_s=cfg.dt_s, name=f"random{index}", speed_floor_mps=cfg.speed_floor_mps,
                          dtype=dtype, table=table)  # fmt: skip
        )
    return SampledTrajectory.stack(scenes)


def _draw_loop(generator: torch.Generator, cfg: RandomPathConfig) -> tuple[SplineLoop, np.ndarray, np.ndarray | None]:
    """One acceptable loop, drawn through ``generator``, its speeds (m/s) and the curve parameters
    they belong to (None: its control points). The speed profile is built by the caller, for the
    accepted loop only."""
    for _ in range(cfg.max_tries):
        points, speed = _draw(generator, cfg)
        corner = False
        if cfg.corner_fraction > 0.0:  # drawn only then, so that configs without corners keep their loops
            pick, frac = torch.rand(2, generator=generator, dtype=torch.float64).tolist()
            corner = pick < cfg.corner_fraction
        if cfg.mirror_fraction > 0.0:  # drawn only then, so that configs without mirroring keep their loops
            if torch.rand(1, generator=generator, dtype=torch.float64).item() < cfg.mirror_fraction:
                points = points * np.array([1.0, -1.0, 1.0])  # both loop builders commute with the mirror
        if corner:
            r_m = cfg.corner_radius_min_m + (cfg.corner_radius_max_m - cfg.corner_radius_min_m) * frac
            loop = _rounded_polygon(points, r_m)
            # Speeds at evenly spaced curve parameters, as many as there are corners.
            knots_u = np.arange(len(speed)) * loop.period / len(speed)
        else:
            loop, knots_u = SplineLoop(points), None
        if _acceptable(loop, cfg):
            return loop, speed, knots_u
    raise ConfigError(
        f"no acceptable random loop in {cfg.max_tries} draws: widen the radius range "
        "or lower min_turn_radius_m"
    )


# Validation loops: drawn from their own seed, which no training run uses (training draws
# from the run seed's generator, test-mode from stabletracker.algorithms.runner.HELDOUT_SEED),
# so they can select models and hyperparameters without touching the evaluation shapes.
VALIDATION_SEED = 20_261_214
VALIDATION_PREFIX = "val"
# The default training geometry plus elongated loops (up to 2.5x, ~30 m long), where the drone
# has to fly at the target's speed rather than turn on the spot inside a compact loop, and half
# of them rounded polygons: straights at full speed into sustained tight corners.
# Not mirrored (all turn left), as they were drawn before mirroring existed, so that validation
# figures stay comparable across versions; the tight family below holds the right turns.
VALIDATION_PATHS = RandomPathConfig(stretch_max=2.5, corner_fraction=0.5, mirror_fraction=0.0)


# Tight loops (held out like the validation loops, from their own seed offset): compact loops of
# 1-3 m control radius, half of them rounded polygons with 0.6-2 m corners, where the target
# turns most of the time (at 3 m/s, 4-9 m/s^2 sideways for about half of each lap). The
# validation loops above turn in short corners between long straights; a policy that lags in a
# sustained turn loses distance there, which those loops hardly measure (docs/training.md).
TIGHT_PREFIX = "tight"
TIGHT_SEED_OFFSET = 1_000
# Odd-numbered tight loops are mirrored (turn right), even ones not.
TIGHT_PATHS = RandomPathConfig(
    radius_min_m=1.0, radius_max_m=3.0, corner_fraction=0.5, corner_radius_min_m=0.6, corner_radius_max_m=2.0,
    stretch_max=1.5, mirror_fraction=0.0,
)  # fmt: skip


def validation_loop(
    index: int,
    speed_mps: float,
    *,
    tight: bool = False,
    dtype: torch.dtype = torch.float32,
) -> SampledTrajectory:
    """Held-out random loop number ``index`` (>= 0) of geometry :data:`VALIDATION_PATHS` (its
    speed ranges are ignored), flown at the constant ``speed_mps``; named "val<index>". ``tight=True``: loop
    ``index`` of the tight family instead (geometry :data:`TIGHT_PATHS`, mirrored for odd
    ``index``), named "tight<index>".
    The same loop every call."""
    if index < 0:
        raise ConfigError(f"validation loop index must be >= 0, got {index}")
    if not speed_mps > 0.0:
        raise ConfigError(f"target speed_mps must be > 0, got {speed_mps}")
    cfg, seed, prefix = VALIDATION_PATHS, VALIDATION_SEED + index, VALIDATION_PREFIX
    if tight:
        cfg = dataclasses.replace(TIGHT_PATHS, mirror_fraction=float(index % 2))
        seed, prefix = seed + TIGHT_SEED_OFFSET, TIGHT_PREFIX
    loop, _, _ = _draw_loop(torch.Generator().manual_seed(seed), cfg)
    return tabulate_loop(loop, speed_mps, dt_s=cfg.dt_s, name=f"{prefix}{index}", dtype=dtype)
