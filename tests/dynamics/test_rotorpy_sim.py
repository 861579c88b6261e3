"""The RotorPy adapter (dynamics/rotorpy_sim.py): conversions by hand, parameters against our
allocation, and the no-aero equivalence of RotorPy and our simulator on the same inputs.

Numbers: VisFly airframe, m = 0.46 kg, hover 1.12815 N per rotor; RotorPy's Hummingbird thrust
coefficient k_eta = 5.57e-6 N/(rad/s)^2, so hover is sqrt(1.12815 / 5.57e-6) = 450.04 rad/s and
max thrust 5 N is sqrt(5 / 5.57e-6) = 947.45 rad/s.
"""

import math
import sys

import numpy as np
import pytest
import rotorpy  # noqa: F401  (pinned in requirements.lock: a missing package fails, never skips)
import torch
from scipy.spatial.transform import Rotation  # (scipy is RotorPy's quaternion convention)

from stabletracker.dynamics import Airframe, Quadrotor, SimConfig, allocation_matrix
from stabletracker.dynamics.rotorpy_sim import (
    RotorPyConfig,
    RotorPyQuadrotor,
    from_rotorpy,
    parse_sim,
    rotorpy_params,
    to_rotorpy,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)
from stabletracker.errors import ConfigError

F64 = torch.float64
NO_DRAG = {"drag_lin_nspm": (0.0, 0.0, 0.0), "drag_quad_ns2pm2": (0.0, 0.0, 0.0)}
K_ETA = 5.57e-6


# ------------------------------------------------------------------------------ conversions
def test_quaternion_order_by_hand() -> None:
    """Yaw 90 deg: ours (w, x, y, z) = (c, 0, 0, s), c = s = sqrt(1/2); RotorPy/scipy (0, 0, s, c).
    Both must rotate body x (forward) to world y (ENU north)."""
    c = math.sqrt(0.5)
    ours = np.array([c, 0.0, 0.0, c])
    theirs = wxyz_to_xyzw(ours)
    np.testing.assert_allclose(theirs, [0.0, 0.0, c, c])
    np.testing.assert_allclose(xyzw_to_wxyz(theirs), ours)
    np.testing.assert_allclose(Rotation.from_quat(theirs).apply([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)


def test_state_round_trip_by_hand() -> None:
    """A tilted, moving, spinning state -> RotorPy vector -> ours is the identity; the pieces land
    where RotorPy's dict says (x, v, q xyzw, w, wind, rotor speeds)."""
    quad = Quadrotor(dtype=F64)
    q = torch.tensor([[0.9, 0.1, -0.3, 0.2]], dtype=F64)
    q = q / q.norm()
    s = quad.initial_state(
        1, pos_w=torch.tensor([[1.0, -2.0, 3.0]]), quat_wxyz=q, vel_w=torch.tensor([[0.5, 0.25, -1.0]]),
        omega_b=torch.tensor([[0.1, -0.2, 0.3]]),
    )  # fmt: skip
    s = s._replace(motor_thrust_n=torch.tensor([[1.0, 2.0, 3.0, 4.0]], dtype=F64))
    v = to_rotorpy(s, K_ETA)
    np.testing.assert_allclose(v[0, 0:3], [1.0, -2.0, 3.0])
    np.testing.assert_allclose(v[0, 3:6], [0.5, 0.25, -1.0])
    np.testing.assert_allclose(v[0, 6:10], [q[0, 1], q[0, 2], q[0, 3], q[0, 0]])
    np.testing.assert_allclose(v[0, 10:13], [0.1, -0.2, 0.3])
    np.testing.assert_allclose(v[0, 13:16], 0.0)
    np.testing.assert_allclose(v[0, 16:20], np.sqrt(np.array([1.0, 2.0, 3.0, 4.0]) / K_ETA))
    back = from_rotorpy(v, s, K_ETA)
    for a, b in zip(back, s, strict=True):
        torch.testing.assert_close(a, b)


def test_params_reproduce_our_allocation_and_limits() -> None:
    """RotorPy's own allocation (f_to_TM) of the params equals ours, rotor for rotor: rotor order,
    spin directions and yaw coefficient k_m / k_eta = 0.016 m are converted right."""
    af = Airframe()
    vehicle = RotorPyQuadrotor(Quadrotor(af, dtype=F64)).vehicle
    np.testing.assert_allclose(vehicle.f_to_TM, allocation_matrix(af).numpy(), atol=1e-15)
    p = rotorpy_params(af)
    assert p["k_eta"] == K_ETA
    assert p["k_eta"] * p["rotor_speed_max"] ** 2 == pytest.approx(5.0)
    assert p["rotor_speed_max"] == pytest.approx(947.45, abs=0.01)
    assert p["tau_m"] == 0.033 and p["mass"] == 0.46
    assert (p["c_Dx"], p["c_Dz"]) == (0.0031, 0.0092) and p["k_d"] > 0 and p["k_z"] > 0
    off = rotorpy_params(af, aero=False)
    assert all(off[k] == 0.0 for k in ("c_Dx", "c_Dy", "c_Dz", "k_d", "k_z", "k_h", "k_flap"))


# ------------------------------------------------------------------------------ equivalence
def _fly_both(af: Airframe, sim: SimConfig, agents: tuple[int, ...] = (0, 1, 2), steps: int = 33) -> tuple:
    """Agents from (1, -2, 3) m yawed 30 deg, 33 control steps (0.99 s), in both simulators
    (RotorPy aero off, our drag zero, our rate controller in both): 0 hovers; 1 a thrust step
    (u0 + 0.2: +0.29 g); 2 a body-rate step (0.6, -0.3, 0.9) rad/s."""
    quad = Quadrotor(af, sim, dtype=F64)
    rp = RotorPyQuadrotor(quad, RotorPyConfig(aero=False))
    h = quad.hover_action
    steps_of = torch.tensor([[0.0, 0, 0, 0], [0.2, 0, 0, 0], [0, 0.2, -0.1, 0.3]], dtype=F64)
    acts = h + steps_of[list(agents)]
    yaw30 = torch.tensor([[math.cos(math.pi / 12), 0.0, 0.0, math.sin(math.pi / 12)]], dtype=F64)
    ours = theirs = quad.initial_state(len(agents), pos_w=torch.tensor([[1.0, -2.0, 3.0]]), quat_wxyz=yaw30)
    for _ in range(steps):
        ours, theirs = quad.step_ctbr(ours, acts), rp.step_ctbr(theirs, acts)
    return ours, theirs


def _err(a, b, field: str) -> np.ndarray:
    """(3,) per agent max |difference| of a state field."""
    return (getattr(a, field) - getattr(b, field)).abs().amax(dim=1).numpy()


def test_no_aero_equivalence_with_our_airframe() -> None:
    """The VisFly airframe (motor lag 33 ms) at 5 ms sub-steps. Hover: equal (exact equilibrium
    in both). Steps: body rates agree to 1e-5 rad/s, the final rotor thrusts to 1e-5 N; attitude
    and position differ by what the two motor models do differently in the 0.1 s transient (ours
    lags thrust, RotorPy rotor speed: equal only to first order; measured 3.4e-3 in the
    quaternion, 0.115 m after 1 s at 2.9 m/s) plus our Euler's O(dt) error (next test). A frame or
    sign error would be off by order one (e.g. a swapped quaternion order: metres)."""
    ours, theirs = _fly_both(Airframe(**NO_DRAG), SimConfig())
    for f in ("pos_w", "vel_w", "quat_wxyz", "omega_b", "motor_thrust_n"):
        assert _err(ours, theirs, f)[0] < 1e-9, f
    assert _err(ours, theirs, "omega_b").max() < 1e-5
    assert _err(ours, theirs, "motor_thrust_n").max() < 1e-5
    np.testing.assert_array_less(_err(ours, theirs, "quat_wxyz"), [1e-9, 1e-9, 5e-3])
    np.testing.assert_array_less(_err(ours, theirs, "pos_w"), [1e-9, 0.025, 0.15])
    np.testing.assert_array_less(_err(ours, theirs, "vel_w"), [1e-9, 0.015, 0.15])
    assert float(theirs.pos_w[1, 2]) > 4.0  # the thrust step climbed ~1.4 m: the test moved something


def test_no_aero_equivalence_converges_with_the_sub_step() -> None:
    """With a fast motor (2 ms, where thrust and speed lags agree) the remaining gap is our
    semi-implicit Euler's, first order in dt: halving the sub-step 5 -> 2.5 ms halves the
    attitude error of the rate step (measured 9.4e-4 -> 4.6e-4) and the states agree to 1.2 cm
    and 6e-3 m/s after 1 s (measured at 5 ms: 1.20e-2 m, 5.2e-3 m/s). The two steps only (the
    stiff motor makes RK45 slow)."""
    af = Airframe(**NO_DRAG, motor_time_constant_s=0.002)
    errs = {}
    for dt in (0.005, 0.0025):
        ours, theirs = _fly_both(af, SimConfig(physics_dt_s=dt), agents=(1, 2))
        errs[dt] = {f: _err(ours, theirs, f) for f in ("pos_w", "vel_w", "quat_wxyz", "omega_b")}
        assert errs[dt]["pos_w"].max() < 0.0125 and errs[dt]["vel_w"].max() < 6e-3
        assert errs[dt]["omega_b"].max() < 1e-9
    ratio = errs[0.0025]["quat_wxyz"][1] / errs[0.005]["quat_wxyz"][1]
    assert 0.4 < ratio < 0.6


# ------------------------------------------------------------------------------ options
@pytest.mark.parametrize(
    "text, expected",
    [(None, None), ("ours", None), ("rotorpy", RotorPyConfig()),
     ("rotorpy,aero=off,rates=rotorpy", RotorPyConfig(aero=False, rates="rotorpy"))],
)  # fmt: skip
def test_parse_sim(text, expected) -> None:
    assert parse_sim(text) == expected


@pytest.mark.parametrize("text", ["gazebo", "ours,aero=off", "rotorpy,aero=maybe", "rotorpy,rates=px4", "rotorpy,x"])
def test_parse_sim_bad_values_are_config_errors(text) -> None:
    with pytest.raises(ConfigError) as info:
        parse_sim(text)
    assert "\n" not in str(info.value)


def test_missing_rotorpy_is_a_one_line_error(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "rotorpy", None)  # import rotorpy... now raises ImportError
    monkeypatch.delitem(sys.modules, "rotorpy.vehicles", raising=False)
    with pytest.raises(ConfigError, match="pip install"):
        parse_sim("rotorpy")


def test_rotorpy_rate_controller_holds_a_rate() -> None:
    """rates=rotorpy: RotorPy's cmd_ctbr P loop (k_w = our Kp) brings the body rate to the command."""
    quad = Quadrotor(dtype=F64)
    rp = RotorPyQuadrotor(quad, RotorPyConfig(rates="rotorpy"))
    act = (quad.hover_action + torch.tensor([0.0, 0.0, 0.0, 0.2], dtype=F64)).expand(1, 4)
    s = quad.initial_state(1)
    for _ in range(10):
        s = rp.step_ctbr(s, act)
    assert float(s.omega_b[0, 2]) == pytest.approx(0.6, abs=0.02)  # 0.2 * 3 rad/s
