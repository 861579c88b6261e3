"""Built-in loops 8 / B / D / circle: speed, derivatives, closure, curvature, geometry."""

import math

import numpy as np
import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.targets import SHAPE_NAMES, builtin_shape, circle, shape_geometry


def _tables(tr):
    n = int(tr.n_samples[0])
    return (tr.pos_w[0, :n].numpy(), tr.vel_w[0, :n].numpy(), tr.acc_w[0, :n].numpy(), tr.dt_s)


def _central_diff_periodic(x: np.ndarray, dt: float) -> np.ndarray:
    return (np.roll(x, -1, axis=0) - np.roll(x, 1, axis=0)) / (2.0 * dt)


@pytest.mark.parametrize("name", SHAPE_NAMES)
@pytest.mark.parametrize("speed", [0.5, 3.0])
def test_constant_speed_within_one_percent(name, speed):
    tr = builtin_shape(name, speed, dtype=torch.float64)
    v = np.linalg.norm(_tables(tr)[1], axis=1)
    assert np.abs(v / speed - 1.0).max() < 0.01
    # lap time = length / speed, rounded to the 0.01 s grid
    assert abs(float(tr.duration_s[0]) - shape_geometry(name)["length_m"] / speed) <= 0.005 + 1e-9


@pytest.mark.parametrize("name", SHAPE_NAMES)
def test_velocity_and_acceleration_match_central_differences(name):
    pos, vel, acc, dt = _tables(builtin_shape(name, 3.0, dtype=torch.float64))
    # A central difference of a smooth signal errs by dt^2/6 * (third derivative): bound it with
    # the table's own next derivative (jerk from acc, snap from jerk), with 20 % slack.
    jerk = _central_diff_periodic(acc, dt)
    snap = _central_diff_periodic(jerk, dt)
    tol_v = 1.2 * dt**2 / 6 * np.abs(jerk).max() + 1e-9
    tol_a = 1.2 * dt**2 / 6 * np.abs(snap).max() + 1e-9
    assert np.abs(_central_diff_periodic(pos, dt) - vel).max() <= tol_v
    assert np.abs(_central_diff_periodic(vel, dt) - acc).max() <= tol_a
    # the bounds are small against the signals themselves (3 m/s, several m/s^2)
    assert tol_v < 3e-3 and tol_a < 0.05 * np.abs(acc).max()


@pytest.mark.parametrize("name", SHAPE_NAMES)
def test_closed_loop_wraps_seamlessly(name):
    tr = builtin_shape(name, 1.5, dtype=torch.float64)
    period = tr.duration_s
    for t in (0.0, 0.37, 5.111, float(period[0]) - 0.004):
        a = tr.state(torch.tensor([t], dtype=torch.float64))
        b = tr.state(torch.tensor([t], dtype=torch.float64) + period)
        for x, y in zip(a, b, strict=True):
            assert torch.allclose(x, y, atol=1e-9)
    # the step from the last sample back to sample 0 is an ordinary step: |dp| ~ v dt
    pos = _tables(tr)[0]
    assert abs(np.linalg.norm(pos[0] - pos[-1]) - 1.5 * 0.01) < 1e-4


def test_circle_curvature_and_centripetal_acceleration():
    radius, speed = 2.5, 2.0
    tr = circle(radius, speed, height_m=1.2, dtype=torch.float64)
    pos, vel, acc, _ = _tables(tr)
    v = np.linalg.norm(vel, axis=1)
    assert np.allclose(tr.curvature_inv_m[0].numpy(), 1 / radius, rtol=1e-9)  # 0.4 1/m
    # centripetal |a| = v^2 / r (v is the grid-rounded speed), pointing at the centre
    assert np.allclose(np.linalg.norm(acc, axis=1), v**2 / radius, rtol=1e-9)
    inward = -pos[:, :2] / np.linalg.norm(pos[:, :2], axis=1, keepdims=True)
    assert np.allclose(acc[:, :2] / np.linalg.norm(acc[:, :2], axis=1, keepdims=True), inward)
    assert np.allclose(pos[:, 2], 1.2) and abs(v.mean() - speed) < 2e-3
    # lap 2 pi 2.5 / 2 = 7.854 s -> 785 steps
    assert int(tr.n_samples[0]) == 785


@pytest.mark.parametrize(
    ("name", "lo", "hi"),
    [("8", 1.5, 2.0), ("B", 0.9, 1.1), ("D", 0.6, 0.8), ("circle", 2.999, 3.001)],
)
def test_min_radius_of_each_shape(name, lo, hi):
    geo = shape_geometry(name)
    assert lo <= geo["min_radius_m"] <= hi
    # the tabulated curvature agrees with the geometry (grid samples miss the peak by < 2 %)
    kappa_max = float(builtin_shape(name, 1.0, dtype=torch.float64).curvature_inv_m.max())
    assert abs(kappa_max * geo["min_radius_m"] - 1.0) < 0.02


def test_scale_and_curvature_variance_grow_from_8_to_b_to_d():
    g = {n: shape_geometry(n) for n in ("8", "B", "D")}
    std = [g[n]["curvature_std_inv_m"] for n in ("8", "B", "D")]
    length = [g[n]["length_m"] for n in ("8", "B", "D")]
    area = [g[n]["width_m"] * g[n]["height_m"] for n in ("8", "B", "D")]
    assert std[0] < std[1] < std[2]
    assert length[0] < length[1] < length[2] and area[0] < area[1] < area[2]
    assert g["D"]["min_radius_m"] < g["B"]["min_radius_m"] < g["8"]["min_radius_m"]
    # the 8 is ~8 m x 4 m; the circle of radius 3 m is 2 pi 3 = 18.85 m long
    assert 7.9 < g["8"]["width_m"] < 8.1 and 3.7 < g["8"]["height_m"] < 4.1
    assert abs(shape_geometry("circle")["length_m"] - 6 * math.pi) < 1e-6


def test_planar_at_height_and_start_fraction():
    tr = builtin_shape("D", 1.0, height_m=2.0, start_fraction=0.5, dtype=torch.float64)
    pos = _tables(tr)[0]
    assert np.allclose(pos[:, 2], 2.0) and np.allclose(tr.vel_w[0, :, 2].numpy(), 0.0)
    base = builtin_shape("D", 1.0, height_m=2.0, dtype=torch.float64)
    half = base.state(base.duration_s * 0.5).pos_w
    assert torch.allclose(tr.state(torch.zeros(1, dtype=torch.float64)).pos_w, half, atol=0.01)


def test_invalid_shape_requests():
    with pytest.raises(ConfigError, match=r"unknown shape 'Q' \(valid: 8, B, D, circle\)"):
        builtin_shape("Q", 1.0)
    with pytest.raises(ConfigError, match="speed_mps must be > 0"):
        builtin_shape("8", 0.0)
    with pytest.raises(ConfigError, match="speed_mps must be > 0"):
        circle(3.0, -1.0)
    with pytest.raises(ConfigError, match="radius_m must be > 0"):
        circle(0.0, 1.0)
