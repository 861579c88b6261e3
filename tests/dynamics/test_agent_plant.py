"""Each agent's own vehicle (AgentPlant): every randomised quantity reaches the physics of that agent
alone, against hand-computed answers and against the one-vehicle Plant of ``eval --perturb``."""

import pytest
import torch

from stabletracker.dynamics import AgentPlant, Airframe, Plant, Quadrotor, SimConfig

F64 = torch.float64
G = 9.81
DT = SimConfig().physics_dt_s
NO_DRAG = Airframe(motor_time_constant_s=0.0, drag_lin_nspm=(0.0, 0.0, 0.0), drag_quad_ns2pm2=(0.0, 0.0, 0.0))


def _plant(n: int, **values) -> AgentPlant:
    base = AgentPlant.nominal(n, 0.0, 0, torch.zeros(1, dtype=F64))
    return base._replace(**{k: torch.as_tensor(v, dtype=base._asdict()[k].dtype) for k, v in values.items()})


def test_hover_command_per_agent_mass_and_thrust_by_hand() -> None:
    # Agent 0 nominal, 1 is 20 % heavier, 2 has rotors giving 0.8 of the command, 3 gives 2x.
    q = Quadrotor(NO_DRAG, SimConfig(), dtype=F64)
    plant = _plant(4, mass_scale=[1.0, 1.2, 1.0, 1.0], thrust_scale=[1.0, 1.0, 0.8, 2.0])
    s1 = q.step_ctbr(q.initial_state(4), q.hover_action.expand(4, 4), plant=plant)
    # One control step of 6 sub-steps from rest: v_z = 6 dt a_z, a_z = g / 1.2 - g, 0.8 g - g, 2 g - g.
    expected = torch.tensor([0.0, -G / 6, -0.2 * G, G], dtype=F64) * 6 * DT
    assert torch.allclose(s1.vel_w[:, 2], expected, rtol=0, atol=1e-12)


def test_per_agent_inertia_turns_slower_by_its_factor() -> None:
    # A roll torque from a rate command: the first sub-step's angular acceleration is tau / (J s).
    q = Quadrotor(NO_DRAG, SimConfig(), dtype=F64)
    cmd = q.hover_action.expand(2, 4).clone()
    cmd[:, 1] = 0.5
    rotors = q.rate_controller(q.initial_state(2), *q.ctbr_command(q.initial_state(2), cmd)[:2])
    s1 = q.substep(q.initial_state(2), rotors, plant=_plant(2, inertia_scale=[1.0, 2.0]))
    assert s1.omega_b[1, 0].item() == pytest.approx(s1.omega_b[0, 0].item() / 2, rel=1e-12)
    assert s1.omega_b[0, 0].item() > 0


def test_per_agent_motor_lag_follows_its_own_time_constant() -> None:
    # From hover thrust, a full-thrust command: after one sub-step T = T0 + alpha (T_cmd - T0),
    # alpha = 1 - exp(-dt / tau).
    q = Quadrotor(NO_DRAG, SimConfig(), dtype=F64)
    s0 = q.initial_state(3)
    full = torch.full((3, 4), q.max_thrust_n, dtype=F64)
    taus = [0.0, 0.02, 0.06]
    s1 = q.substep(s0, full, plant=_plant(3, motor_time_constant_s=taus))
    t0 = q.hover_thrust_n / 4
    for i, tau in enumerate(taus):
        alpha = 1.0 if tau == 0 else 1 - torch.exp(torch.tensor(-DT / tau, dtype=F64)).item()
        assert s1.motor_thrust_n[i, 0].item() == pytest.approx(t0 + alpha * (q.max_thrust_n - t0), rel=1e-12)


def test_per_agent_delay_applies_the_command_sent_k_steps_ago() -> None:
    q = Quadrotor(NO_DRAG, SimConfig(command_delay_steps=2), dtype=F64)
    plant = _plant(3, delay_steps=[0, 1, 2])
    state = q.initial_state(3)
    commands = [torch.full((3, 4), 0.1 * (k + 1), dtype=F64) for k in range(4)]
    applied = []
    for cmd in commands:
        a, state_queue = q._delay(state, cmd, plant.delay_steps)
        applied.append(a[:, 0].tolist())
        state = state._replace(cmd_queue=state_queue)
    hover = q.hover_action[0].item()
    # Agent 0: no delay; agent 1: one step late (hover first); agent 2: two steps late.
    expected = [[0.1, hover, hover], [0.2, 0.1, hover], [0.3, 0.2, 0.1], [0.4, 0.3, 0.2]]
    assert torch.allclose(torch.tensor(applied, dtype=F64), torch.tensor(expected, dtype=F64), rtol=0, atol=1e-15)


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_a_batch_of_vehicles_equals_each_vehicle_flown_as_a_perturbed_plant(delay: int) -> None:
    # The per-agent path (training's randomisation) and the one-vehicle Plant (eval --perturb) are one physics.
    af, gen = Airframe(), torch.Generator().manual_seed(0)
    vehicles = [(1.2, 0.7, 0.8, 0.06), (1.0, 1.0, 1.0, 0.02), (0.85, 1.3, 1.2, 0.033)]
    actions = torch.rand(25, 3, 4, generator=gen, dtype=F64) * 2 - 1
    plant = AgentPlant(*(torch.tensor(c, dtype=F64) for c in zip(*vehicles, strict=True)),
                       torch.full((3,), delay))  # fmt: skip
    batch = Quadrotor(af, SimConfig(command_delay_steps=2), dtype=F64)
    s = batch.initial_state(3)
    for a in actions:
        s = batch.step_ctbr(s, a, plant=plant)
    for i, (m, j, t, tau) in enumerate(vehicles):
        one = Quadrotor(af, SimConfig(command_delay_steps=delay), dtype=F64,
                        plant=Plant(mass_scale=m, inertia_scale=j, thrust_scale=t, motor_time_constant_s=tau))
        r = one.initial_state(1)
        for a in actions:
            r = one.step_ctbr(r, a[i : i + 1])
        for field in ("pos_w", "quat_wxyz", "vel_w", "omega_b", "motor_thrust_n"):
            assert torch.allclose(getattr(s, field)[i], getattr(r, field)[0], rtol=0, atol=1e-12), field
