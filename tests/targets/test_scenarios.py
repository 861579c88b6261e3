"""Scripted scenarios: sudden acceleration/deceleration and the maneuver sequence."""

import math

import numpy as np
import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.targets import (
    accel_decel,
    accel_decel_phases,
    maneuver_phases,
    maneuver_sequence,
)


def _at(tr, t):
    return tr.state(torch.tensor([t], dtype=torch.float64))


def test_accel_speeds_ramp_distance_and_peak_acceleration():
    tr = accel_decel(dtype=torch.float64)
    ph = {name: (a, b) for name, a, b in accel_decel_phases()}
    assert tr.names == ("accel",) and not bool(tr.periodic[0])
    ramp_s = 2 * 0.2 / (0.5 + 4.0)  # 0.0889 s: raised cosine covers (v0 + v1) T / 2 = 0.2 m
    a0, a1 = ph["accelerate"]
    assert abs((a1 - a0) - ramp_s) < 1e-12 and abs(a0 - 6.0) < 0.005  # hold stretched < dt/2
    speed = lambda t: float(_at(tr, t).vel_w.norm())  # noqa: E731
    assert abs(speed(a0 - 1.0) - 0.5) < 1e-9 and abs(speed(a1 + 1.0) - 4.0) < 1e-9
    d0, d1 = ph["decelerate"]
    assert abs(speed(d0 - 1.0) - 4.0) < 1e-9 and abs(speed(d1 + 1.0) - 0.5) < 1e-9
    for lo, hi in (ph["accelerate"], ph["decelerate"]):
        ramp_m = float(_at(tr, hi).pos_w[0, 0] - _at(tr, lo).pos_w[0, 0])
        assert abs(ramp_m / 0.2 - 1.0) < 0.01
    # peak |a| = (4.0 - 0.5) pi / (2 * 0.0889) = 61.85 m/s^2, on a grid sample at mid-ramp
    peak = 3.5 * math.pi / (2 * ramp_s)
    acc_x = tr.acc_w[0, :, 0].numpy()
    assert abs(acc_x.max() - peak) < 1e-9 * peak and abs(acc_x.min() + peak) < 1e-9 * peak
    assert abs(float(_at(tr, 0.5 * (a0 + a1)).acc_w[0, 0]) - peak) < 1e-9 * peak
    # straight line along +x at the default height 1.5 m
    assert np.allclose(tr.pos_w[0, :, 1:].numpy(), [0.0, 1.5])


def test_accel_velocity_is_the_derivative_of_position():
    tr = accel_decel(ramp_m=2.0, dtype=torch.float64)  # 0.89 s ramps, resolved by the grid
    pos, vel, acc = (x[0].numpy() for x in (tr.pos_w, tr.vel_w, tr.acc_w))
    dt = tr.dt_s
    fd_v = (pos[2:] - pos[:-2]) / (2 * dt)
    fd_a = (vel[2:] - vel[:-2]) / (2 * dt)
    # central-difference error dt^2/6 |jerk|, jerk peak 3.5 (pi/T)^2 / 2 = 21.8 m/s^3 -> 3.6e-4
    assert np.abs(fd_v - vel[1:-1]).max() < 4e-4
    err_a = np.abs(fd_a - acc[1:-1]).max(axis=1)
    # The raised cosine starts and ends with a jerk step (acc is continuous, its slope is not):
    # next to a step the central difference errs by up to jerk * dt / 4 = 21.8 * 0.0025 = 0.055.
    assert err_a.max() < 0.055
    # Away from the steps: dt^2/6 |snap|, snap peak 3.5 (pi/T)^3 / 2 = 77 m/s^4 -> 1.3e-3.
    t = (np.arange(len(pos)) * dt)[1:-1]
    edges = np.array([p[1] for p in accel_decel_phases(ramp_m=2.0)[1:]])  # segment joins
    smooth = np.abs(t[:, None] - edges[None]).min(axis=1) > 1.5 * dt
    assert err_a[smooth].max() < 1.5e-3


def test_accel_validation():
    with pytest.raises(ConfigError, match="v_low_mps < v_high_mps"):
        accel_decel(4.0, 0.5)
    with pytest.raises(ConfigError, match="ramp_m and hold_s must be > 0"):
        accel_decel(ramp_m=0.0)


def test_maneuver_reaches_5_mps_climbs_turns_and_ends_stopped():
    tr = maneuver_sequence(dtype=torch.float64)
    phases = maneuver_phases()
    names = [p[0] for p in phases]
    assert names[0] == "hover" and names[-1] == "hover_end" and tr.names == ("maneuver",)
    assert abs(phases[-1][2] - 33.0) < 1e-9 and abs(float(tr.duration_s[0]) - 33.0) < 1e-9
    vel = tr.vel_w[0].numpy()
    speed = np.linalg.norm(vel, axis=1)
    ph = {p[0]: p[1:] for p in phases}
    hold = slice(int(ph["hold_fast"][0] / 0.01), int(ph["hold_fast"][1] / 0.01) + 1)
    assert np.allclose(speed[hold], 5.0) and abs(speed.max() - 5.0) < 1e-9
    assert speed[:300].max() == 0.0 and speed[-300:].max() < 1e-12  # hovers at both ends
    z = tr.pos_w[0, :, 2].numpy()
    # ascend 2 m, descend back to the start height 1.5 m
    assert abs(float(_at(tr, ph["ascend"][1]).pos_w[0, 2]) - 3.5) < 1e-6 and abs(z[-1] - 1.5) < 1e-6
    # the turn-around reverses the heading: +x before, -x after
    before, after = _at(tr, ph["turn_around"][0]).vel_w[0], _at(tr, ph["turn_around"][1]).vel_w[0]
    assert torch.allclose(after, -before, atol=1e-9)
    # turn-around radius v T / pi = 1.5 * 3 / pi = 1.43 m at its middle (heading rate peak
    # 2 pi / 3 rad/s there -> curvature = rate / v = 1.396 1/m)
    kappa = float(tr.curvature(torch.tensor([sum(ph["turn_around"]) / 2], dtype=torch.float64)))
    assert abs(kappa - (2 * math.pi / 3) / 1.5) < 1e-3
