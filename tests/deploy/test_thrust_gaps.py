"""The thrust map's gaps left by tests/deploy/test_setpoints.py (mutation group `deploy`, deploy/thrust.py).

By hand values, each map built inside its test (a map built at import is built before mutmut
switches a mutant on): the default hover throttle is 1 / thrust-to-weight, a hover throttle of
exactly 1 is allowed, a float32 action (what the policy outputs) is mapped in float64, and the
vehicle-side inverse clips out-of-range thrust and rates to [-1, 1].
"""

from __future__ import annotations

import numpy as np
import pytest

from stabletracker.deploy.thrust import ThrustMap
from stabletracker.dynamics import Airframe
from stabletracker.errors import ConfigError

G = 9.81
# VisFly: m = 0.46 kg, 4 x 5 N, a_max = 3 g, rates 3 rad/s; hover throttle m g / 20 N.
HOVER = 0.46 * G / 20.0


def test_the_default_hover_throttle_is_one_over_thrust_to_weight() -> None:
    tm = ThrustMap.for_airframe(Airframe.builtin("visfly"), G)
    assert tm.hover_throttle == pytest.approx(HOVER, rel=1e-12)
    assert tm.setpoint(np.array([-1 / 3, 0.0, 0.0, 0.0]))[0] == pytest.approx(HOVER, rel=1e-12)  # u0 = -1/3 hovers


def test_a_hover_throttle_of_exactly_one_is_allowed() -> None:
    tm = ThrustMap.for_airframe(Airframe.builtin("visfly"), G, hover_throttle=1.0)  # (0, 1]: 1 is in
    assert tm.hover_throttle == 1.0
    assert tm.setpoint(np.array([-1 / 3, 0.0, 0.0, 0.0]))[0] == pytest.approx(1.0)
    with pytest.raises(ConfigError, match=r"^hover throttle must lie in \(0, 1\], got 0.0$"):
        ThrustMap.for_airframe(Airframe.builtin("visfly"), G, hover_throttle=0.0)


def test_a_float32_action_is_mapped_in_float64() -> None:
    tm = ThrustMap.for_airframe(Airframe.builtin("visfly"), G)
    action = np.array([0.1, 0.3, -0.7, 0.9], dtype=np.float32)
    u = action.astype(np.float64)  # the float32 values, exactly
    thrust, rates = tm.setpoint(action)
    # thrust = hover * (u0 + 1) / 2 * a_max / g, a_max = 3 g; in float32 it would be ~1e-8 off
    assert isinstance(thrust, float)
    assert thrust == pytest.approx(HOVER * (u[0] + 1.0) * 1.5, rel=1e-14)
    assert rates.dtype == np.float64
    np.testing.assert_allclose(rates, [3.0 * u[1], -3.0 * u[2], -3.0 * u[3]], rtol=1e-15)  # FLU -> FRD


def test_the_inverse_clips_thrust_and_rates_to_the_unit_box() -> None:
    tm = ThrustMap.for_airframe(Airframe.builtin("visfly"), G)
    # full throttle is 1 / HOVER = 4.43 m g, beyond a_max = 3 m g: u0 = 1.95 -> 1;
    # FRD (9, -9, 0) rad/s is FLU (9, 9, 0) = 3 x the limit -> 1
    np.testing.assert_array_equal(tm.action(1.0, np.array([9.0, -9.0, 0.0])), [1.0, 1.0, 1.0, 0.0])
    # a negative thrust: u0 = -1 - 2 * 0.5 / (3 HOVER) = -2.48 -> -1; FRD (-9, 1.5, 9) is FLU (-3, -0.5, -3) x 3
    np.testing.assert_array_equal(tm.action(-0.5, np.array([-9.0, 1.5, 9.0])), [-1.0, -1.0, -0.5, -1.0])
