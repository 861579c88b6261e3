"""Quadrotor step against analytic physics: hover, free fall, rate loop, torque-free spin, drag,
motor lag, command delay, allocation, saturation, batching, torch.compile.

Numbers used below (VisFly airframe, docs/sources.md): m = 0.46 kg, g = 9.81 m/s^2, so hover
thrust m g = 4.5126 N (1.12815 N per rotor); J = diag(1.01, 1.53, 2.03) e-3 kg m^2; arm 0.075 m
(rotor offset a = 0.075 / sqrt(2) = 0.0530330 m per axis); yaw coefficient k = 0.016 m; motor lag
tau_m = 0.033 s; sub-step dt = 5 ms, 6 sub-steps per 30 ms control step.
"""

import math

import pytest
import torch

from stabletracker.dynamics import Airframe, Quadrotor, SimConfig, allocation_matrix
from stabletracker.dynamics.rotations import quat_to_rotmat, rotate, yaw_of

F64 = torch.float64
G = 9.81
NO_DRAG = {"drag_lin_nspm": (0.0, 0.0, 0.0), "drag_quad_ns2pm2": (0.0, 0.0, 0.0)}


def _quad(af: Airframe | None = None, sim: SimConfig | None = None, dtype=F64) -> Quadrotor:
    return Quadrotor(af, sim, dtype=dtype)


def _t(*v: float) -> torch.Tensor:
    return torch.tensor([v], dtype=F64)


# ---------------------------------------------------------------------------------- hover
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("mode", ["ctbr", "rotor"])
def test_hover_drifts_less_than_1mm_in_10s(dtype: torch.dtype, mode: str) -> None:
    """Agent 0 hovers at the equilibrium command. In rotor mode agent 1 also spins at
    omega0 = (2, -1, 3) rad/s under the same equal thrusts (zero torque in the X layout): its
    quaternion must stay unit over the 1998 sub-steps (renormalised each sub-step, so within a
    few float32 eps = 1.2e-7)."""
    quad = _quad(dtype=dtype)
    spin = torch.tensor([[0.0, 0.0, 0.0], [2.0, -1.0, 3.0]], dtype=dtype)
    s = quad.initial_state(2, omega_b=spin)
    cmd = (quad.hover_action if mode == "ctbr" else quad.hover_rotor_thrust_n).expand(2, 4)
    step = quad.step_ctbr if mode == "ctbr" else quad.step_rotor
    worst_norm_err = 0.0
    for _ in range(333):  # 333 * 0.03 s = 9.99 s
        s = step(s, cmd)
        worst_norm_err = max(worst_norm_err, (s.quat_wxyz[1].norm() - 1).abs().item())
    assert s.pos_w.dtype == dtype
    # float32: thrust/weight differ by a few ulp (~1e-7 relative), i.e. ~1e-6 m/s^2, so
    # z ~ 0.5 * 1e-6 * 10^2 = 5e-5 m (measured 4.8e-5); float64 is exact to ~1e-13.
    hover = s.index(slice(0, 1))
    assert hover.pos_w.norm().item() < 1e-3
    assert hover.vel_w.norm().item() < 1e-3 / 10
    assert torch.allclose(hover.quat_wxyz, torch.tensor([[1.0, 0, 0, 0]], dtype=dtype), atol=1e-6)
    assert hover.omega_b.norm().item() < 1e-6
    if mode == "rotor":
        assert worst_norm_err < (1e-6 if dtype == torch.float32 else 1e-14)


# ------------------------------------------------------------------------------ free fall
def _free_fall(physics_dt_s: float, steps: int) -> tuple[Quadrotor, torch.Tensor]:
    af = Airframe(motor_time_constant_s=0.0, **NO_DRAG)
    quad = _quad(af, SimConfig(physics_dt_s=physics_dt_s))
    s = quad.initial_state(1)
    s = s._replace(motor_thrust_n=torch.zeros_like(s.motor_thrust_n))
    z = []
    for _ in range(steps):
        s = quad.step_rotor(s, torch.zeros(1, 4, dtype=F64))
        z.append(s.pos_w[0, 2])
    assert torch.equal(s.pos_w[0, :2], torch.zeros(2, dtype=F64))
    # v_n = -g n dt exactly (no drag, zero thrust at once since tau_m = 0)
    assert s.vel_w[0, 2].item() == pytest.approx(-G * steps * quad.sim.substeps * physics_dt_s, abs=1e-12)
    return quad, torch.stack(z)


@pytest.mark.parametrize("physics_dt_s", [0.005, 0.0025])
def test_free_fall_semi_implicit_euler_exact(physics_dt_s: float) -> None:
    quad, z = _free_fall(physics_dt_s, 34)  # 34 * 0.03 = 1.02 s
    n = torch.arange(1, 35, dtype=F64) * quad.substeps  # sub-steps at each control step
    # v_k = -g k dt, z_n = dt * sum_{k=1..n} v_k = -g dt^2 n (n + 1) / 2
    assert torch.allclose(z, -G * physics_dt_s**2 * n * (n + 1) / 2, atol=1e-9, rtol=0)
    # vs the continuous -g t^2 / 2 with t = n dt: z_n - (-g t^2/2) = -g dt^2 n / 2 = -g t dt / 2
    t = n * physics_dt_s
    assert torch.allclose(z - (-G * t**2 / 2), -G * t * physics_dt_s / 2, atol=1e-9, rtol=0)


def test_free_fall_error_is_first_order() -> None:
    _, z_coarse = _free_fall(0.005, 34)
    _, z_fine = _free_fall(0.0025, 34)
    t = 1.02
    err_coarse = abs(z_coarse[-1].item() + G * t**2 / 2)  # g t dt / 2 = 9.81 * 1.02 * 0.0025 = 0.0250 m
    err_fine = abs(z_fine[-1].item() + G * t**2 / 2)  # 0.0125 m
    assert err_coarse == pytest.approx(G * t * 0.005 / 2, rel=1e-9)
    assert err_coarse / err_fine == pytest.approx(2.0, rel=1e-9)


# ---------------------------------------------------------------------------- rate loop
def test_yaw_rate_setpoint_is_reached() -> None:
    quad = _quad()
    s = quad.initial_state(1)
    action = quad.hover_action.clone()
    action[3] = 1.0 / 3.0  # u3 * max rate 3 rad/s = 1 rad/s about body z
    for _ in range(17):  # 0.51 s
        s = quad.step_ctbr(s, action[None])
    # The first steps saturate rotors 1 and 3 at 0 N (demand J_z Kp = 0.112 N m needs +-1.74 N
    # per rotor around 1.128 N); the loop still settles: envelope exp(-t / (2 tau_m)) = 5e-4.
    assert (s.omega_b - _t(0.0, 0.0, 1.0)).abs().max().item() < 1e-3


def _rate_step(axis: int, rate_radps: float, substeps: int) -> dict[str, object]:
    """Run the rate loop sub-step by sub-step from hover; record omega and commands."""
    quad = _quad()
    s = quad.initial_state(1)
    thrust = torch.tensor([quad.hover_thrust_n], dtype=F64)
    omega_des = torch.zeros(1, 3, dtype=F64)
    omega_des[0, axis] = rate_radps
    omegas, cmds = [], []
    for _ in range(substeps):
        cmd = quad.rate_controller(s, thrust, omega_des)
        s = quad.substep(s, cmd)
        omegas.append(s.omega_b[0, axis].item())
        cmds.append(cmd)
    # The public step runs the same loop: compare with step_ctbr from the same start.
    action = quad.hover_action.clone()
    action[axis + 1] = rate_radps / 3.0
    s_ctbr = quad.initial_state(1)
    for _ in range(substeps // quad.substeps):
        s_ctbr = quad.step_ctbr(s_ctbr, action[None])
    assert torch.allclose(s_ctbr.quat_wxyz, s.quat_wxyz, atol=1e-13)
    assert torch.allclose(s_ctbr.omega_b, s.omega_b, atol=1e-12)
    return {"quad": quad, "state": s, "omegas": omegas, "cmds": torch.cat(cmds)}


def test_yaw_integrates_the_body_rate() -> None:
    run = _rate_step(axis=2, rate_radps=1.0, substeps=120)  # 0.6 s
    dt = 0.005
    yaw = yaw_of(run["state"].quat_wxyz)[0].item()
    # q_{n+1} = normalise(q_n + dt/2 q_n (0, 0, 0, w)) turns by exactly 2 atan(w dt / 2) about z
    assert yaw == pytest.approx(sum(2 * math.atan(w * dt / 2) for w in run["omegas"]), abs=1e-12)
    # ... which equals the rectangle-rule integral of omega_z up to sum (w dt)^3 / 12 ~ 120 * 1e-8
    assert yaw == pytest.approx(sum(w * dt for w in run["omegas"]), abs=1e-4)
    # roll/pitch untouched: rotors 1 and 3 saturate together (symmetric), no x/y torque
    assert run["state"].omega_b[0, :2].abs().max().item() < 1e-12


@pytest.mark.parametrize(("axis", "rate_radps"), [(0, 1.0), (2, 0.5)])
def test_rate_step_lag_is_the_analytic_one(axis: int, rate_radps: float) -> None:
    """Linear regime: tau_cmd = J Kp e - Kd tau, motor tau_{n+1} = tau_n + alpha (tau_cmd,n -
    tau_n), J w_{n+1} = J w_n + tau_{n+1} dt, with e_n = w_d - w_n. Summing the motor recursion from
    tau_0 = 0 to tau_inf = 0 gives sum tau_cmd,n = sum tau_n, so J Kp sum e_n = (1 + Kd) sum tau_n;
    summing the rate recursion gives dt sum_{n>=1} tau_n = J w_d. Hence exactly (discrete-time)
        dt sum_{n>=0} e_n = (1 + Kd) w_d / Kp,
    and the angle after N sub-steps is w_d N dt - [(1 + Kd) w_d / Kp - w_d dt] + tail, the tail
    <= w_d / sqrt(1 - zeta^2) e^{-sigma T} / sigma with sigma = 1 / (2 tau_m) = 15.15 /s,
    zeta = 1 / (2 sqrt(tau_m Kp)) = 0.355 (roll): at T = 0.6 s, tail <= 8e-6 rad.
    Roll 1 rad/s needs +-0.29 N per rotor and yaw 0.5 rad/s +-0.87 N: both unsaturated."""
    run = _rate_step(axis, rate_radps, substeps=120)
    quad, s, cmds = run["quad"], run["state"], run["cmds"]
    assert cmds.min().item() > 0.0 and cmds.max().item() < quad.max_thrust_n  # linear regime
    q = s.quat_wxyz[0]
    others = [i for i in range(1, 4) if i != axis + 1]
    assert q[others].abs().max().item() < 1e-12  # a pure rotation about the body axis
    angle = 2 * math.atan2(q[axis + 1].item(), q[0].item())
    kp, kd, dt = quad.rate_kp[axis], quad.rate_kd[axis], quad.dt_s
    lag = (1 + kd) * rate_radps / kp - rate_radps * dt  # roll: 1.001/60 - 0.005 = 0.011683 rad
    assert rate_radps * 120 * dt - angle == pytest.approx(lag, abs=1e-5)
    assert abs(s.omega_b[0, axis].item() - rate_radps) < 1e-3


# ------------------------------------------------------------------------ torque-free spin
def _energy_and_momentum(quad: Quadrotor, s) -> tuple[torch.Tensor, torch.Tensor]:
    j = torch.tensor(quad.inertia_kgm2, dtype=s.omega_b.dtype)
    energy = 0.5 * (j * s.omega_b**2).sum(-1)
    momentum_w = rotate(quat_to_rotmat(s.quat_wxyz), j * s.omega_b)
    return energy, momentum_w


def test_torque_free_spin_euler_increments_are_exact() -> None:
    """Explicit Euler on J w' = -w x J w: with g = w_n x J w_n and w_{n+1} = w_n - J^-1 g dt,
    w.J g = 0 and (Jw).g = 0, so E_{n+1} - E_n = dt^2/2 g^T J^-1 g and
    |J w_{n+1}|^2 - |J w_n|^2 = dt^2 |g|^2, both >= 0: the drift is O(dt^2) per step, O(dt) per
    unit time (first order), and monotone."""
    quad = _quad()
    j = torch.tensor(quad.inertia_kgm2, dtype=F64)
    s = quad.initial_state(1, omega_b=_t(2.0, -1.0, 3.0))
    cmd = quad.hover_rotor_thrust_n.expand(1, 4)  # equal thrusts: zero torque in the X layout
    dt = quad.dt_s
    for _ in range(60):
        w = s.omega_b[0]
        gyro = torch.linalg.cross(w, j * w)
        e0, jw0 = 0.5 * (j * w * w).sum(), (j * w).square().sum()
        s = quad.substep(s, cmd)
        w1 = s.omega_b[0]
        de = 0.5 * (j * w1 * w1).sum() - e0
        assert de.item() == pytest.approx((0.5 * dt**2 * gyro.square() / j).sum().item(), rel=1e-6)
        djw = (j * w1).square().sum() - jw0
        assert djw.item() == pytest.approx((dt**2 * gyro.square()).sum().item(), rel=1e-6)


def _spin_drift(physics_dt_s: float) -> tuple[float, float]:
    quad = _quad(sim=SimConfig(physics_dt_s=physics_dt_s))
    s = quad.initial_state(1, omega_b=_t(2.0, -1.0, 3.0))
    e0, l0 = _energy_and_momentum(quad, s)
    for _ in range(33):  # 0.99 s
        s = quad.step_rotor(s, quad.hover_rotor_thrust_n.expand(1, 4))
    e1, l1 = _energy_and_momentum(quad, s)
    return ((l1 - l0).norm() / l0.norm()).item(), ((e1 - e0) / e0).item()


def test_torque_free_spin_conserves_momentum_to_first_order() -> None:
    """Tolerance: from the increment identity, E drift ~ T dt/2 wdot^T J wdot with
    wdot(0) = J^-1 (-w x Jw) = (-1.485, -4.000, -0.512) rad/s^2:
    0.99 * 0.005/2 * 0.0272 = 6.7e-5 J = 5.7e-3 of E0 = 0.0119 J (measured 5.1e-3).
    World L = R J w drifts at the same order (measured 3.5e-3). Bound both by 1e-2 at
    dt = 5 ms, and require the drift to halve with dt (first order)."""
    dl, de = _spin_drift(0.005)
    dl_half, de_half = _spin_drift(0.0025)
    assert 0 < dl < 1e-2 and 0 < de < 1e-2
    assert dl / dl_half == pytest.approx(2.0, rel=0.05)
    assert de / de_half == pytest.approx(2.0, rel=0.05)


# ---------------------------------------------------------------------------------- drag
def test_terminal_velocity() -> None:
    """Level, zero thrust: m g = k v + c v^2 -> v_t = (-k + sqrt(k^2 + 4 c m g)) / (2 c).
    Drag scale 1 (k = 0.00575, c = 0.0092): v_t = 21.837 m/s, but the time scale v_t / g = 2.2 s
    needs ~10 s; scaled drag shortens it. Scale 10: v_t = 6.6980 m/s, v_t / g = 0.683 s, and with
    v = v_t tanh(g t / v_t) (quadratic part) 1 - tanh(4 / 0.683) = 1.6e-5 after 4 s; scale 100:
    v_t = 1.9242 m/s, 20 time scales. The discrete fixed point (zero acceleration) is exactly
    v_t."""
    af = Airframe(motor_time_constant_s=0.0)
    quad = _quad(af)
    scale = torch.tensor([[10.0], [100.0]], dtype=F64)
    s = quad.initial_state(2, drag_scale=scale)
    s = s._replace(motor_thrust_n=torch.zeros_like(s.motor_thrust_n))
    for _ in range(134):  # 4.02 s
        s = quad.step_rotor(s, torch.zeros(2, 4, dtype=F64))
    for i, (expected, rel_tol) in enumerate([(6.6980, 1e-4), (1.9242, 1e-6)]):
        k, c, mg = 0.00575 * scale[i].item(), 0.0092 * scale[i].item(), 0.46 * G
        v_t = (-k + math.sqrt(k * k + 4 * c * mg)) / (2 * c)
        assert v_t == pytest.approx(expected, abs=1e-4)
        assert -s.vel_w[i, 2].item() == pytest.approx(v_t, rel=rel_tol)  # well inside 0.5 %
    assert s.vel_w[:, :2].abs().max().item() == 0.0
    # the unscaled number, from the same formula: 21.837 m/s
    v_t1 = (-0.00575 + math.sqrt(0.00575**2 + 4 * 0.0092 * 0.46 * G)) / (2 * 0.0092)
    assert v_t1 == pytest.approx(21.837, abs=1e-3)


def test_linear_drag_decay_is_exponential() -> None:
    """k_quad = 0, hover thrust, v0 = 5 m/s along x, k = 40 * 0.005 = 0.2 N s/m:
    semi-implicit Euler gives v_n = v0 (1 - x)^n with x = k dt / m exactly; vs v0 exp(-k t / m)
    the relative error is 1 - exp(-n (x^2/2 + x^3/3 + ...)) ~ n x^2 / 2 (first order)."""
    af = Airframe(drag_quad_ns2pm2=(0.0, 0.0, 0.0))
    quad = _quad(af)
    s = quad.initial_state(1, vel_w=_t(5.0, 0.0, 0.0), drag_scale=torch.tensor([[40.0]], dtype=F64))
    for _ in range(100):  # 3 s, 600 sub-steps
        s = quad.step_rotor(s, quad.hover_rotor_thrust_n.expand(1, 4))
    x, n = 0.2 * 0.005 / 0.46, 600
    v = s.vel_w[0, 0].item()
    assert v == pytest.approx(5.0 * (1 - x) ** n, rel=1e-12)
    exact = 5.0 * math.exp(-0.2 * 3.0 / 0.46)  # 1.3567 m/s
    assert 1 - v / exact == pytest.approx(n * x * x / 2, rel=0.02)  # 1.42e-3
    assert abs(s.pos_w[0, 2].item()) < 1e-12 and abs(s.vel_w[0, 1].item()) == 0.0


def test_linear_plus_quadratic_drag_decay() -> None:
    """v' = -(a v + b v^2), a = k/m, b = c/m; with u = 1/v: u' = a u + b, so
    1/v(t) = (1/v0 + b/a) e^{a t} - b/a. Scale 40: a = 0.2/0.46 = 0.4348, b = 0.124/0.46 = 0.2696;
    v0 = 5 m/s -> v(1.5 s) = 1.04804 m/s. The velocity update is explicit Euler in v, so the
    relative error is C dt + O(dt^2): C must be the same at dt = 5 and 2.5 ms (measured 0.888/s)."""
    a, b = 0.2 / 0.46, 0.124 / 0.46
    exact = 1.0 / ((1 / 5.0 + b / a) * math.exp(a * 1.5) - b / a)
    assert exact == pytest.approx(1.04804, abs=1e-5)
    coeff = []
    for physics_dt_s in (0.005, 0.0025):
        quad = _quad(sim=SimConfig(physics_dt_s=physics_dt_s))
        s = quad.initial_state(1, vel_w=_t(5.0, 0.0, 0.0), drag_scale=torch.tensor([[40.0]], dtype=F64))
        for _ in range(50):  # 1.5 s
            s = quad.step_rotor(s, quad.hover_rotor_thrust_n.expand(1, 4))
        coeff.append((1 - s.vel_w[0, 0].item() / exact) / physics_dt_s)
    assert 0.5 < coeff[0] < 1.0  # 4.4e-3 relative at dt = 5 ms
    assert coeff[1] == pytest.approx(coeff[0], rel=0.01)  # error halves with dt: first order


# ----------------------------------------------------------------------------- motor lag
def test_motor_lag_is_exactly_discretised() -> None:
    quad = _quad()
    s = quad.initial_state(1)
    s = s._replace(motor_thrust_n=torch.zeros_like(s.motor_thrust_n))
    t_cmd = _t(1.0, 2.0, 3.0, 4.0)
    for n in range(1, 13):
        s = quad.substep(s, t_cmd)
        # T(n dt) = T_cmd (1 - exp(-n dt / tau)), e.g. n = 1: 1 - exp(-0.005/0.033) = 0.14060
        expected = t_cmd * (1 - math.exp(-n * 0.005 / 0.033))
        assert torch.allclose(s.motor_thrust_n, expected, rtol=1e-13, atol=0)
    # From hover (1.12815 N) to 3 N over one control step: T = 3 + (1.12815 - 3) e^{-0.03/0.033}
    s = quad.step_rotor(quad.initial_state(1), _t(3.0, 3.0, 3.0, 3.0))
    expected = 3.0 + (0.46 * G / 4 - 3.0) * math.exp(-0.03 / 0.033)
    assert torch.allclose(s.motor_thrust_n, torch.full((1, 4), expected, dtype=F64), rtol=1e-13)


def test_zero_motor_lag_is_immediate() -> None:
    quad = _quad(Airframe(motor_time_constant_s=0.0))
    s = quad.substep(quad.initial_state(1), _t(0.5, 1.5, 2.5, 3.5))
    assert torch.equal(s.motor_thrust_n, _t(0.5, 1.5, 2.5, 3.5))


# ------------------------------------------------------------------------- command delay
@pytest.mark.parametrize("mode", ["ctbr", "rotor"])
def test_command_delay_shifts_by_two_steps(mode: str) -> None:
    delayed = _quad(sim=SimConfig(command_delay_steps=2))
    plain = _quad()
    g = torch.Generator().manual_seed(0)
    if mode == "ctbr":
        fill = plain.hover_action
        cmds = fill + 0.2 * torch.randn(8, 3, 4, generator=g, dtype=F64)
    else:
        fill = plain.hover_rotor_thrust_n
        cmds = fill + 0.3 * torch.randn(8, 3, 4, generator=g, dtype=F64)
    s_d = delayed.initial_state(3, queue_fill=fill)
    s_p = plain.initial_state(3)
    assert s_d.cmd_queue.shape == (3, 2, 4) and s_p.cmd_queue.shape == (3, 0, 4)
    shifted = torch.cat((fill.expand(2, 3, 4), cmds[:-2]))  # fill, fill, c0, c1, ...
    for k in range(8):
        s_d = getattr(delayed, f"step_{mode}")(s_d, cmds[k])
        s_p = getattr(plain, f"step_{mode}")(s_p, shifted[k])
        for name in ("pos_w", "quat_wxyz", "vel_w", "omega_b", "motor_thrust_n"):
            assert torch.equal(getattr(s_d, name), getattr(s_p, name)), (k, name)
        # the queue holds the two newest commands, oldest first (after step 0: fill, c0)
        waiting = torch.stack((fill.expand(3, 4) if k == 0 else cmds[k - 1], cmds[k]), dim=1)
        assert torch.equal(s_d.cmd_queue, waiting)
    assert not torch.equal(s_d.pos_w, delayed.initial_state(3).pos_w)  # it did move


@pytest.mark.parametrize("delay", [0, 2])
def test_a_fresh_command_queue_has_the_strides_a_stepped_one_has(delay: int) -> None:
    # torch.compile (dynamic=False) guards on strides, even of an empty (N, 0, 4) queue: a fresh
    # queue laid out unlike the one the step returns compiles the task's step math twice.
    quad = _quad(sim=SimConfig(command_delay_steps=delay))
    fresh = quad.initial_state(3)
    stepped = quad.step_ctbr(fresh, quad.hover_action.expand(3, 4))
    mixed = torch.where(torch.ones(3, 1, 1, dtype=torch.bool), fresh.cmd_queue, stepped.cmd_queue)
    assert fresh.cmd_queue.stride() == stepped.cmd_queue.stride() == mixed.stride()


# ---------------------------------------------------------------------------- allocation
def test_allocation_matrix_entries() -> None:
    a, k = 0.075 / math.sqrt(2), 0.016
    expected = torch.tensor(
        [[1, 1, 1, 1], [a, a, -a, -a], [-a, a, a, -a], [k, -k, k, -k]], dtype=F64
    )  # rotors FL, RL, RR, FR at (+a,+a), (-a,+a), (-a,-a), (+a,-a); tau = (y T, -x T, s k T)
    assert torch.allclose(allocation_matrix(Airframe()), expected, atol=1e-17)


def test_mixer_reproduces_demanded_wrench() -> None:
    quad = _quad()
    alloc = allocation_matrix(quad.airframe)
    j, kp = torch.tensor(quad.inertia_kgm2, dtype=F64), torch.tensor(quad.rate_kp, dtype=F64)
    s = quad.initial_state(1)
    w_d = _t(0.4, -0.3, 0.5)
    cmd = quad.rate_controller(s, torch.tensor([5.0], dtype=F64), w_d)
    # omega = 0, equal rotor thrusts (no current torque): tau_des = J Kp w_d
    wrench = (alloc @ cmd[0]).unsqueeze(0)
    assert torch.allclose(wrench, torch.cat((_t(5.0), j * kp * w_d), -1), atol=1e-14)
    # General state: tau_des = J Kp (w_d - w) + w x Jw - Kd (tau_now - w x Jw)
    w = _t(1.0, -2.0, 0.5)
    s = s._replace(omega_b=w, motor_thrust_n=_t(1.0, 1.3, 0.9, 1.2))
    cmd = quad.rate_controller(s, torch.tensor([5.0], dtype=F64), w_d)
    gyro = torch.linalg.cross(w, j * w)
    tau_now = (alloc[1:] @ s.motor_thrust_n[0]).unsqueeze(0)
    tau_des = j * kp * (w_d - w) + gyro - 0.001 * (tau_now - gyro)
    assert torch.allclose((alloc @ cmd[0]).unsqueeze(0), torch.cat((_t(5.0), tau_des), -1), atol=1e-14)


@pytest.mark.parametrize(
    ("axis", "up", "gain"),
    [(0, [0, 1], 0.075 / math.sqrt(2)), (1, [1, 2], 0.075 / math.sqrt(2)), (2, [0, 2], 0.016)],
)
def test_pure_torque_demand_moves_the_right_rotors(axis: int, up: list[int], gain: float) -> None:
    """Roll +x (left side up): rotors 0, 1 (left) up; pitch +y (nose down): rear 1, 2 up;
    yaw +z: rotors 0, 2 (reaction +z) up. Each by tau / (4 * lever)."""
    quad = _quad()
    w_d = torch.zeros(1, 3, dtype=F64)
    w_d[0, axis] = 0.2
    cmd = quad.rate_controller(quad.initial_state(1), torch.tensor([quad.hover_thrust_n], dtype=F64), w_d)[0]
    tau = quad.inertia_kgm2[axis] * quad.rate_kp[axis] * 0.2  # e.g. roll: 1.01e-3 * 60 * 0.2 = 0.01212 N m
    delta = torch.full((4,), -tau / (4 * gain), dtype=F64)
    delta[up] = tau / (4 * gain)
    assert torch.allclose(cmd, quad.hover_thrust_n / 4 + delta, atol=1e-14)


# ---------------------------------------------------------------------------- saturation
@pytest.mark.parametrize("saturation", ["straight_through", "hard"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_rotor_saturation_clamps(saturation: str, dtype: torch.dtype) -> None:
    quad = _quad(Airframe(motor_time_constant_s=0.0), SimConfig(saturation=saturation), dtype)
    cmd = torch.tensor([[1e9, -1e9, 2.0, 7.5]], dtype=dtype)
    s = quad.step_rotor(quad.initial_state(1), cmd)
    # 1e9 -> 5 N (T_max), -1e9 -> 0, 2 -> 2, 7.5 -> 5, exactly (no rounding of the big numbers)
    assert torch.equal(s.motor_thrust_n, torch.tensor([[5.0, 0.0, 2.0, 5.0]], dtype=dtype))
    # CTBR: u0 = 1e9 -> 1, collective m * 3 g = 13.5378 N -> 3.38445 N per rotor (< T_max)
    s = quad.step_ctbr(quad.initial_state(1), torch.tensor([[1e9, 0.0, 0.0, 0.0]], dtype=dtype))
    expected = torch.full((1, 4), 0.46 * 3 * G / 4, dtype=dtype)
    assert torch.allclose(s.motor_thrust_n, expected, rtol=1e-6)
    # a huge rate demand saturates the mixer: every rotor stays inside [0, T_max]
    s = quad.step_ctbr(quad.initial_state(1), torch.tensor([[0.0, 50.0, -50.0, 50.0]], dtype=dtype))
    assert s.motor_thrust_n.min().item() >= 0.0 and s.motor_thrust_n.max().item() <= 5.0


# ------------------------------------------------------------------------------ batching
def _batch_inputs(quad: Quadrotor, n: int):
    g = torch.Generator().manual_seed(1)
    s = quad.initial_state(
        n,
        pos_w=torch.randn(n, 3, generator=g, dtype=F64),
        vel_w=torch.randn(n, 3, generator=g, dtype=F64),
        omega_b=0.5 * torch.randn(n, 3, generator=g, dtype=F64),
        drag_scale=0.5 + torch.rand(n, 3, generator=g, dtype=F64),
    )
    actions = quad.hover_action + 0.3 * torch.randn(4, n, 4, generator=g, dtype=F64)
    return s, actions


def test_batch_agents_are_independent() -> None:
    quad = _quad()
    s, actions = _batch_inputs(quad, 5)
    batch = s
    for a in actions:
        batch = quad.step_ctbr(batch, a)
    for i in range(5):
        alone = s.index(slice(i, i + 1))
        for a in actions:
            alone = quad.step_ctbr(alone, a[i : i + 1])
        for x, y in zip(alone, batch.index(slice(i, i + 1)), strict=True):
            assert torch.allclose(x, y, rtol=1e-15, atol=1e-15)


def test_nan_in_one_agent_stays_there() -> None:
    quad = _quad()
    s, actions = _batch_inputs(quad, 5)
    bad = actions.clone()
    bad[0, 2, 1] = math.nan
    clean, dirty = s, s
    for a, b in zip(actions, bad, strict=True):
        clean, dirty = quad.step_ctbr(clean, a), quad.step_ctbr(dirty, b)
    assert dirty.is_finite().tolist() == [True, True, False, True, True]
    assert clean.is_finite().all()
    keep = torch.tensor([0, 1, 3, 4])
    for x, y in zip(clean.index(keep), dirty.index(keep), strict=True):
        assert torch.equal(x, y)


# ------------------------------------------------------------------------------- compile
@pytest.mark.slow  # compile takes 9 s warm-cache, 34 s cold on the 2-core CPU (measured)
def test_compiled_step_equals_eager() -> None:
    eager, comp = Quadrotor(), Quadrotor().compile()
    g = torch.Generator().manual_seed(2)
    s0 = eager.initial_state(
        64, vel_w=torch.randn(64, 3, generator=g), omega_b=0.5 * torch.randn(64, 3, generator=g)
    )
    acts = eager.hover_action + 0.3 * torch.randn(20, 64, 4, generator=g)
    se, sc = s0, comp.step_ctbr(s0, acts[0])
    se = eager.step_ctbr(se, acts[0])
    for a in acts[1:]:
        se, sc = eager.step_ctbr(se, a), comp.step_ctbr(sc, a)
    # The compiled step really replaced the eager one (a silent fallback would compare eager to eager).
    assert comp.compiled and comp._ctbr_impl != comp._step_ctbr and eager._ctbr_impl == eager._step_ctbr
    assert not torch.equal(se.pos_w, s0.pos_w)  # 0.6 s of flight: the comparison is not of the start state
    for x, y in zip(se, sc, strict=True):
        assert torch.allclose(x, y, atol=1e-5, rtol=0)


def test_compiled_substep_forward_and_backward_equal_eager() -> None:
    # The compiled path training uses (granularity "substep", with autograd), in the default run:
    # a small case (8 agents, one sub-step per control step, 3 steps) so that it compiles in
    # seconds; values and gradients w.r.t. the actions and the start state against eager.
    sim = SimConfig(physics_dt_s=0.03)
    eager, comp = Quadrotor(sim=sim), Quadrotor(sim=sim).compile(granularity="substep")
    g = torch.Generator().manual_seed(4)
    vel0 = torch.randn(8, 3, generator=g)
    acts0 = eager.hover_action + 0.2 * torch.randn(3, 8, 4, generator=g)

    def run(quad: Quadrotor) -> tuple[torch.Tensor, ...]:
        vel = vel0.clone().requires_grad_(True)
        acts = acts0.clone().requires_grad_(True)
        s = quad.initial_state(8, vel_w=vel, omega_b=0.3 * vel0)
        for a in acts:
            s = quad.step_ctbr(s, a)
        loss = (s.pos_w**2).sum() + s.quat_wxyz[:, 1:].sum() + s.omega_b.sum()
        loss.backward()
        return s.pos_w.detach(), s.quat_wxyz.detach(), acts.grad, vel.grad

    ref, out = run(eager), run(comp)
    assert comp.compiled and comp._controlled_substep != comp._controlled_substep_eager  # bound methods: ==
    for x, y in zip(ref, out, strict=True):
        assert torch.isfinite(x).all() and x.abs().sum() > 0
        assert torch.allclose(x, y, atol=1e-5, rtol=1e-5)
