"""The perturbed plant (true mass, inertia, rotor gain and lag vs the controller's airframe) and the
wind input, against hand-computed answers; the defaults are the unperturbed physics bit for bit."""

import math

import pytest
import torch

from stabletracker.dynamics import Airframe, Plant, Quadrotor, SimConfig
from stabletracker.dynamics.rotations import quat_from_axis_angle
from stabletracker.errors import ConfigError

F64 = torch.float64
G = 9.81
AF = Airframe(motor_time_constant_s=0.0)  # rotors follow their commands at once: forces are the commands'
DT = SimConfig().physics_dt_s  # 0.005 s


def _quad(plant: Plant | None = None, airframe: Airframe = AF) -> Quadrotor:
    return Quadrotor(airframe, SimConfig(), dtype=F64, plant=plant)


@pytest.mark.parametrize(
    ("axis", "lin", "quad"),
    [
        # Level: the air comes at body -x, so drag pushes along +x with the x coefficients.
        (None, 0.005, 0.0031),
        # Pitched nose-down 90 deg about body y: world x is body z, drag uses the z coefficients.
        ((0.0, 1.0, 0.0), 0.00575, 0.0092),
    ],
)
def test_drone_at_rest_in_constant_wind_feels_the_drag_of_the_relative_air(axis, lin, quad) -> None:
    q = _quad()
    wind_mps = 3.0
    angle = torch.tensor([math.pi / 2], dtype=F64)
    quat = None if axis is None else quat_from_axis_angle(torch.tensor([axis], dtype=F64), angle)
    s0 = q.initial_state(1, quat_wxyz=quat)
    rotors = torch.zeros(1, 4, dtype=F64)  # no thrust: only gravity and drag
    s1 = q.substep(s0, rotors, wind_w=torch.tensor([[wind_mps, 0.0, 0.0]], dtype=F64))
    # v_rel = v - w = -3 m/s; d = -(k_lin v_rel + k_quad v_rel |v_rel|) = k_lin 3 + k_quad 9 (N), along +x.
    drag_n = lin * wind_mps + quad * wind_mps**2  # level: 0.015 + 0.0279 = 0.0429 N; pitched: 0.10005 N
    expected_vx = drag_n / AF.mass_kg * DT  # level: 0.0429 / 0.46 * 0.005 = 4.663e-4 m/s
    assert s1.vel_w[0, 0].item() == pytest.approx(expected_vx, rel=1e-12)
    assert s1.vel_w[0, 1].item() == pytest.approx(0.0, abs=1e-15)
    assert s1.vel_w[0, 2].item() == pytest.approx(-G * DT, rel=1e-12)


def test_flying_with_the_wind_feels_no_drag_and_zero_wind_is_still_air_bit_for_bit() -> None:
    q = _quad()
    vel = torch.tensor([[2.0, -1.0, 0.5]], dtype=F64)
    s0 = q.initial_state(1, vel_w=vel)
    s1 = q.substep(s0, torch.zeros(1, 4, dtype=F64), wind_w=vel)
    assert torch.allclose(s1.vel_w - vel, torch.tensor([[0.0, 0.0, -G * DT]], dtype=F64), rtol=0, atol=1e-15)

    f32 = Quadrotor(Airframe(), SimConfig(command_delay_steps=1))
    s = f32.initial_state(5, vel_w=torch.randn(5, 3, generator=torch.Generator().manual_seed(0)))
    action = torch.rand(5, 4, generator=torch.Generator().manual_seed(1)) * 2 - 1
    a, b = f32.step_ctbr(s, action), f32.step_ctbr(s, action, wind_w=torch.zeros(5, 3))
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    nominal = Quadrotor(Airframe(), SimConfig(command_delay_steps=1), plant=Plant(motor_time_constant_s=0.033))
    c = nominal.step_ctbr(s, action)
    assert all(torch.equal(x, y) for x, y in zip(a, c, strict=True))


@pytest.mark.parametrize(("plant", "expected_az"), [
    # The hover command asks for m_nominal g; a 20 % heavier body accelerates at g / 1.2 - g = -g / 6.
    (Plant(mass_scale=1.2), -G / 6),
    # Rotors giving 0.8 of the commanded thrust: 0.8 g - g = -0.2 g.
    (Plant(thrust_scale=0.8), -0.2 * G),
    (Plant(thrust_scale=2.0), G),  # twice the thrust: 2 g - g
    (Plant(), 0.0),
])  # fmt: skip
def test_hover_command_on_a_perturbed_plant(plant: Plant, expected_az: float) -> None:
    no_drag = Airframe(motor_time_constant_s=0.0, drag_lin_nspm=(0.0, 0.0, 0.0), drag_quad_ns2pm2=(0.0, 0.0, 0.0))
    q = _quad(plant, airframe=no_drag)
    assert q.mass_kg == AF.mass_kg  # the controller's model is the airframe
    s = q.initial_state(1)
    # One control step of 6 sub-steps from rest, level: v_z = 6 dt a_z.
    s1 = q.step_ctbr(s, q.hover_action.unsqueeze(0))
    assert s1.vel_w[0, 2].item() == pytest.approx(6 * DT * expected_az, abs=1e-12)


def test_inertia_scale_slows_the_commanded_rate_and_motor_lag_is_the_plants() -> None:
    omega = []
    for scale in (1.0, 1.3):
        q = _quad(Plant(inertia_scale=scale))
        s = q.initial_state(1)
        rate_des = torch.tensor([[0.3, 0.0, 0.0]], dtype=F64)
        cmd = q.rate_controller(s, torch.tensor([AF.mass_kg * G], dtype=F64), rate_des)
        omega.append(q.substep(s, cmd).omega_b[0, 0].item())
    # The rate loop's torque J_nominal Kp w_d = 1.01e-3 * 60 * 0.3 N m acts on J_true: dw = tau dt / J_true.
    assert omega[0] == pytest.approx(60 * 0.3 * DT, rel=1e-9)
    assert omega[1] == pytest.approx(omega[0] / 1.3, rel=1e-9)

    q = _quad(Plant(motor_time_constant_s=0.06), airframe=Airframe())
    alpha = 1 - math.exp(-DT / 0.06)  # 0.0800 per sub-step (the airframe's 33 ms would give 0.1405)
    assert q.motor_alpha == pytest.approx(alpha, rel=1e-15)
    s = q.initial_state(1)
    s1 = q.substep(s, torch.zeros(1, 4, dtype=F64))
    assert torch.allclose(s1.motor_thrust_n, s.motor_thrust_n * (1 - alpha), rtol=1e-12)


def test_a_plant_that_cannot_hover_or_bad_values_are_one_line_errors() -> None:
    with pytest.raises(ConfigError, match="cannot hover"):
        Quadrotor(Airframe(), plant=Plant(thrust_scale=0.2))  # 4 N of thrust for a 4.51 N weight
    for kwargs, key in (({"mass_scale": 0.0}, "mass_scale"), ({"inertia_scale": math.nan}, "inertia_scale"),
                        ({"motor_time_constant_s": -0.01}, "motor_time_constant_s")):  # fmt: skip
        with pytest.raises(ConfigError, match=key):
            Plant(**kwargs)


@pytest.mark.parametrize("mode", ["ctbr", "rotor"])
def test_a_whole_control_step_flies_in_the_wind_it_is_given(mode: str) -> None:
    """Two drones moving with the wind at 2 m/s, no thrust: over one control step (6 sub-steps)
    they feel no horizontal drag; in still air the same drones decelerate (drag). Two agents,
    so that a wind split along the wrong axis cannot pass as three components."""
    q = _quad()
    vel = torch.tensor([[2.0, 0.0, 0.0], [0.0, -2.0, 0.0]], dtype=F64)
    s0 = q.initial_state(2, vel_w=vel)
    if mode == "ctbr":
        act = torch.tensor([[-1.0, 0.0, 0.0, 0.0]] * 2, dtype=F64)  # zero collective thrust, zero rates
        step = lambda wind: q.step_ctbr(s0, act, wind_w=wind)  # noqa: E731
    else:
        step = lambda wind: q.step_rotor(s0, torch.zeros(2, 4, dtype=F64), wind_w=wind)  # noqa: E731
    windy, still = step(vel), step(None)
    dv = windy.vel_w - vel
    assert torch.allclose(dv[:, :2], torch.zeros(2, 2, dtype=F64), atol=1e-15)
    assert (dv[:, 2] < -0.29).all()  # falling (-g 6 dt = -0.294 m/s, less a little vertical drag)
    assert (still.vel_w[:, :2].abs().sum(-1) < 2.0 - 1e-4).all()  # drag slowed them


def test_a_sub_step_keeps_the_delay_queue_and_a_one_step_delay_applies_the_fill_first() -> None:
    q = Quadrotor(AF, SimConfig(command_delay_steps=1), dtype=F64)
    plain = _quad()
    s0 = q.initial_state(1)
    assert torch.equal(q.substep(s0, torch.zeros(1, 4, dtype=F64)).cmd_queue, s0.cmd_queue)
    cmd = q.hover_action.unsqueeze(0) + torch.tensor([[0.3, 0.0, 0.0, 0.0]], dtype=F64)
    s1 = q.step_ctbr(s0, cmd)  # applies the queue's fill (hover), holds cmd
    assert torch.equal(s1.vel_w, plain.step_ctbr(plain.initial_state(1), q.hover_action.unsqueeze(0)).vel_w)
    assert torch.equal(s1.cmd_queue, cmd.unsqueeze(1))


def test_ctbr_commands_beyond_the_range_are_clamped_to_it() -> None:
    q = _quad()
    s0 = q.initial_state(1)
    low = q.ctbr_command(s0, torch.tensor([[-1.5, -3.0, 2.0, -1.2]], dtype=F64))
    edge = q.ctbr_command(s0, torch.tensor([[-1.0, -1.0, 1.0, -1.0]], dtype=F64))
    assert float(low[0][0]) == 0.0 and torch.equal(low[0], edge[0]) and torch.equal(low[1], edge[1])


def test_initial_state_defaults_in_the_quadrotors_dtype() -> None:
    s = _quad().initial_state(3)
    for name, t in s._asdict().items():
        assert t.dtype == F64, name
    assert torch.equal(s.quat_wxyz, torch.tensor([[1.0, 0.0, 0.0, 0.0]] * 3, dtype=F64))
    assert torch.equal(s.pos_w, torch.zeros(3, 3, dtype=F64)) and s.pos_w.shape == (3, 3)


def test_compile_takes_its_two_granularities_and_names_a_wrong_one() -> None:
    # torch.compile is lazy: nothing is compiled until a step runs, so this costs nothing.
    assert _quad().compiled is False  # eager until asked
    for granularity in (None, "substep"):
        q = _quad()
        assert (q.compile() if granularity is None else q.compile(granularity=granularity)) is q and q.compiled
    with pytest.raises(ValueError, match="^granularity must be 'step' or 'substep', got 'kernel'$"):
        _quad().compile(granularity="kernel")
