"""The quadrotor step in a tilted, moving, rotating state against independent float64 references.

The references are written here from the documented equations (stabletracker/dynamics/quadrotor.py
module docstring, docs/dynamics.md), in numpy with scipy's rotations, never with the package's
own rotation helpers:

    p' = v,   v' = R (f + D_b) / m + g,   q' = q ⊗ (0, w) / 2,   w' = J^-1 (tau - w x J w)

with f = (0, 0, sum T_i) along body z, body-frame drag D_b = -(k_lin v_b + k_quad v_b |v_b|),
v_b = R^T v, and (tau) = allocation of the rotor thrusts T_i for an X layout (rotors FL, RL, RR,
FR at (+a, +a), (-a, +a), (-a, -a), (+a, -a), a = arm / sqrt 2, spin signs +, -, +, -).

Three checks, from the most to the least discrete:
1. one physics sub-step with zero motor lag: the velocity increment divided by dt is exactly
   the continuous acceleration at the start state (semi-implicit Euler takes v first);
2. a whole CTBR control step (rate controller, mixer, motor lag, 6 sub-steps) against a
   matrix-form re-implementation of the documented sub-step;
3. fixed rotor thrusts over 0.3 s against an RK4 integration of the continuous equations: the
   simulator is first order, so its error must halve with dt and be small.
The drag is scaled up (x10-30, as domain randomisation allows) so that a drag term computed from
the wrong velocity is far outside every tolerance; the attitude is tilted ~50 deg so that
rotating by R^T instead of R is too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from stabletracker.dynamics import Airframe, Quadrotor, SimConfig

F64 = torch.float64
G = 9.81

# A tilted, yawed attitude (roll 35, pitch -40, yaw 120 deg), moving and rotating.
ATTITUDE = Rotation.from_euler("ZYX", [120.0, -40.0, 35.0], degrees=True)
VEL0 = np.array([3.0, -2.0, 1.5])
OMEGA0 = np.array([1.2, -0.8, 0.6])
POS0 = np.array([0.5, -1.0, 2.0])
DRAG_SCALE = np.array([20.0, 30.0, 10.0])


def _quat_wxyz(rot: Rotation) -> np.ndarray:
    x, y, z, w = rot.as_quat()
    return np.array([w, x, y, z])


def _rotmat(q_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = q_wxyz
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def _hamilton(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (w, x, y, z) quaternions: (s1 s2 - v1.v2, s1 v2 + s2 v1 + v1 x v2)."""
    s1, v1, s2, v2 = a[0], a[1:], b[0], b[1:]
    return np.concatenate(([s1 * s2 - v1 @ v2], s1 * v2 + s2 * v1 + np.cross(v1, v2)))


def _allocation(af: Airframe) -> np.ndarray:
    a = af.arm_length_m / math.sqrt(2.0)
    rotors = [(a, a, 1.0), (-a, a, -1.0), (-a, -a, 1.0), (a, -a, -1.0)]  # (x, y, spin sign)
    # thrust T along +z at (x, y, 0): torque r x F = (y T, -x T, 0), plus the reaction s k T about z
    return np.array([[1.0] * 4, [y for _, y, _ in rotors], [-x for x, _, _ in rotors],
                     [s * af.yaw_torque_coeff_m for _, _, s in rotors]])  # fmt: skip


def _drag_b(v_b: np.ndarray, k_lin: np.ndarray, k_quad: np.ndarray) -> np.ndarray:
    return -(k_lin * v_b + k_quad * v_b * np.abs(v_b))


def _acceleration(af: Airframe, q: np.ndarray, v: np.ndarray, total_thrust: float, k_lin, k_quad) -> np.ndarray:
    r = _rotmat(q)
    d_b = _drag_b(r.T @ v, k_lin, k_quad)
    return r @ np.array([0.0, 0.0, total_thrust]) / af.mass_kg + np.array([0.0, 0.0, -G]) + r @ d_b / af.mass_kg


def _state(quad: Quadrotor, thrust_n=None):
    s = quad.initial_state(
        1,
        pos_w=torch.tensor(np.asarray(POS0)[None], dtype=F64),
        quat_wxyz=torch.tensor(np.asarray(_quat_wxyz(ATTITUDE))[None], dtype=F64),
        vel_w=torch.tensor(np.asarray(VEL0)[None], dtype=F64),
        omega_b=torch.tensor(np.asarray(OMEGA0)[None], dtype=F64),
        drag_scale=torch.tensor(np.asarray(DRAG_SCALE)[None], dtype=F64),
    )
    if thrust_n is not None:
        s = s._replace(motor_thrust_n=torch.tensor(np.asarray(thrust_n)[None], dtype=F64))
    return s


def _k(af: Airframe) -> tuple[np.ndarray, np.ndarray]:
    return np.array(af.drag_lin_nspm) * DRAG_SCALE, np.array(af.drag_quad_ns2pm2) * DRAG_SCALE


def test_one_substep_velocity_increment_is_the_documented_acceleration() -> None:
    """Zero motor lag: the rotors take the commands at once. Semi-implicit Euler: v1 = v0 + a(x0) dt,
    p1 = p0 + v1 dt. Float64 differencing of v ~ 4 m/s over dt = 5 ms: roundoff ~ 1e-15 * 4 / 0.005
    ~ 1e-12 m/s^2, so atol 1e-9. For scale: drag from the world-frame velocity instead of the body
    one changes a by ~1 m/s^2 here, thrust rotated by R^T instead of R by ~10 m/s^2."""
    af = Airframe(motor_time_constant_s=0.0)
    quad = Quadrotor(af, SimConfig(), dtype=F64)
    cmd = np.array([1.9, 1.4, 1.7, 1.2])
    s0 = _state(quad)
    s1 = quad.substep(s0, torch.tensor(np.asarray(cmd)[None], dtype=F64))
    dt = quad.dt_s
    k_lin, k_quad = _k(af)
    want = _acceleration(af, _quat_wxyz(ATTITUDE), VEL0, cmd.sum(), k_lin, k_quad)
    got = (s1.vel_w[0].numpy() - VEL0) / dt
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # the position uses the new velocity
    np.testing.assert_allclose(s1.pos_w[0].numpy(), POS0 + s1.vel_w[0].numpy() * dt, rtol=0, atol=1e-14)
    # the drag really matters at this state (the test could not miss a wrong frame)
    r = ATTITUDE.as_matrix()
    wrong = r @ _drag_b(VEL0, k_lin, k_quad) / af.mass_kg - r @ _drag_b(r.T @ VEL0, k_lin, k_quad) / af.mass_kg
    assert np.linalg.norm(wrong) > 0.5


def _reference_ctbr_step(af: Airframe, sim: SimConfig, x: dict, action: np.ndarray) -> dict:
    """One control step of the documented CTBR loop, in matrix form (docs/dynamics.md, Actuation):
    collective (u0 + 1)/2 * acc_max * m, rate setpoint u * rate_max; at every sub-step the PD
    rate loop tau = J Kp (w_d - w) + w x Jw - J Kd wdot with wdot = J^-1 (A_tau T - w x Jw) from
    the current rotor thrusts, the inverse allocation, the rotor clamp, the exact motor lag, then
    the semi-implicit Euler sub-step."""
    m, j = af.mass_kg, np.array(af.inertia_kgm2)
    kp, kd = np.array(af.rate_kp_per_s), np.array(af.rate_kd_s)
    alloc = _allocation(af)
    alloc_inv = np.linalg.inv(alloc)
    dt = sim.physics_dt_s
    alpha = 1.0 - math.exp(-dt / af.motor_time_constant_s)
    u = np.clip(action, -1.0, 1.0)
    collective = (u[0] + 1.0) / 2.0 * af.ctbr_max_acc_g * G * m
    w_des = u[1:] * np.array(af.ctbr_max_rate_radps)
    p, q, v, w, t = (x[k].copy() for k in ("p", "q", "v", "w", "t"))
    k_lin, k_quad = x["k_lin"], x["k_quad"]
    for _ in range(sim.substeps):
        gyro = np.cross(w, j * w)
        w_dot_now = (alloc[1:] @ t - gyro) / j
        tau_des = j * kp * (w_des - w) + gyro - j * kd * w_dot_now
        cmd = np.clip(alloc_inv @ np.concatenate(([collective], tau_des)), 0.0, af.max_thrust_per_rotor_n)
        t = t + alpha * (cmd - t)
        wrench = alloc @ t
        r = _rotmat(q)
        force_b = np.array([0.0, 0.0, wrench[0]]) + _drag_b(r.T @ v, k_lin, k_quad)
        v = v + (r @ force_b / m + np.array([0.0, 0.0, -G])) * dt
        w_new = w + (wrench[1:] - gyro) / j * dt
        q = q + 0.5 * dt * _hamilton(q, np.concatenate(([0.0], w_new)))
        q = q / np.linalg.norm(q)
        w = w_new
        p = p + v * dt
    return {"p": p, "q": q, "v": v, "w": w, "t": t, "k_lin": k_lin, "k_quad": k_quad}


def test_ctbr_control_steps_match_the_documented_loop_in_a_tilted_moving_rotating_state() -> None:
    """Three control steps (18 sub-steps) from the tilted state with unequal rotor thrusts. Both
    sides are float64 implementations of the same discrete equations, so they agree to roundoff
    (~1e-15 per operation; 1e-11 leaves a wide margin and is ~1e10 below any wrong frame)."""
    af = Airframe()
    sim = SimConfig()
    quad = Quadrotor(af, sim, dtype=F64)
    thrust0 = np.array([1.3, 0.9, 1.4, 1.0])
    s = _state(quad, thrust0)
    k_lin, k_quad = _k(af)
    x = {"p": POS0, "q": _quat_wxyz(ATTITUDE), "v": VEL0, "w": OMEGA0, "t": thrust0, "k_lin": k_lin, "k_quad": k_quad}
    actions = [np.array([0.2, 0.3, -0.2, 0.1]), np.array([-0.1, -0.4, 0.25, -0.3]), np.array([0.5, 0.1, 0.1, 0.6])]
    for a in actions:
        s = quad.step_ctbr(s, torch.tensor(np.asarray(a)[None], dtype=F64))
        x = _reference_ctbr_step(af, sim, x, a)
        for name, key in (("pos_w", "p"), ("vel_w", "v"), ("omega_b", "w"), ("motor_thrust_n", "t")):
            np.testing.assert_allclose(getattr(s, name)[0].numpy(), x[key], rtol=0, atol=1e-11, err_msg=name)
        q = s.quat_wxyz[0].numpy()
        np.testing.assert_allclose(q * np.sign(q[0] * x["q"][0]), x["q"], rtol=0, atol=1e-11, err_msg="quat")
    # It moved and its body rates changed (the controller acted on a moving, turning drone).
    assert np.linalg.norm(x["p"] - POS0) > 0.2 and np.linalg.norm(x["w"] - OMEGA0) > 0.1


def _rk4_fixed_thrust(af: Airframe, thrust: np.ndarray, duration_s: float, h: float) -> dict:
    """RK4 on the continuous equations with constant rotor thrusts (zero motor lag)."""
    j = np.array(af.inertia_kgm2)
    wrench = _allocation(af) @ thrust
    k_lin, k_quad = _k(af)

    def f(y: np.ndarray) -> np.ndarray:
        q, v, w = y[3:7], y[7:10], y[10:13]
        acc = _acceleration(af, q, v, wrench[0], k_lin, k_quad)
        q_dot = 0.5 * _hamilton(q, np.concatenate(([0.0], w)))
        w_dot = (wrench[1:] - np.cross(w, j * w)) / j
        return np.concatenate((v, q_dot, acc, w_dot))

    y = np.concatenate((POS0, _quat_wxyz(ATTITUDE), VEL0, OMEGA0))
    for _ in range(round(duration_s / h)):
        k1 = f(y)
        k2 = f(y + 0.5 * h * k1)
        k3 = f(y + 0.5 * h * k2)
        k4 = f(y + h * k3)
        y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        y[3:7] /= np.linalg.norm(y[3:7])
    return {"p": y[:3], "q": y[3:7], "v": y[7:10], "w": y[10:13]}


def _sim_fixed_thrust(af: Airframe, thrust: np.ndarray, steps: int, physics_dt_s: float) -> dict:
    quad = Quadrotor(af, SimConfig(physics_dt_s=physics_dt_s), dtype=F64)
    s = _state(quad, thrust)
    cmd = torch.tensor(np.asarray(thrust)[None], dtype=F64)
    for _ in range(steps):
        s = quad.step_rotor(s, cmd)
    return {"p": s.pos_w[0].numpy(), "q": s.quat_wxyz[0].numpy(), "v": s.vel_w[0].numpy(), "w": s.omega_b[0].numpy()}


def _error(a: dict, b: dict) -> float:
    return max(np.abs(a[k] - b[k]).max() for k in ("p", "v", "w")) + min(
        np.abs(a["q"] - b["q"]).max(), np.abs(a["q"] + b["q"]).max()
    )


def test_fixed_thrust_flight_converges_to_rk4_of_the_continuous_equations() -> None:
    """0.3 s with unequal constant thrusts (collective 6.5 N, roll/pitch/yaw torques) from the
    tilted state. RK4 at h = 0.1 ms has error ~h^4 (negligible); the simulator is first order,
    error ~C dt, so at dt = 2.5, 1.25 and 0.625 ms the error must halve each time (ratio 2 +- 15 %)
    and stay small in absolute terms (measured 9.5e-3, 4.8e-3, 2.4e-3: C ~ 3.8 /s; bound 5e-3 at
    0.625 ms). A frame error in drag or thrust does not converge: it leaves an O(0.1-1) m/s
    error at every dt."""
    af = Airframe(motor_time_constant_s=0.0)
    thrust = np.array([1.9, 1.4, 1.7, 1.5])
    ref = _rk4_fixed_thrust(af, thrust, 0.3, 1e-4)
    errors = [_error(_sim_fixed_thrust(af, thrust, 10, dt), ref) for dt in (0.0025, 0.00125, 0.000625)]
    assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.15), errors
    assert errors[1] / errors[2] == pytest.approx(2.0, rel=0.15), errors
    assert errors[2] < 5e-3, errors
