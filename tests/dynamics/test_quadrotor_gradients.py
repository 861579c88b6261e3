"""Gradients through the quadrotor step: float64 gradcheck, a 256-agent BPTT rollout, resets and
window cuts, and the straight-through saturation."""

import math

import pytest
import torch

from stabletracker.dynamics import Airframe, Quadrotor, SimConfig

F64 = torch.float64


def _quad(dtype=F64, **sim_kwargs) -> Quadrotor:
    return Quadrotor(Airframe(), SimConfig(**sim_kwargs), dtype=dtype)  # motor lag 0.033 s on


def _start(quad: Quadrotor, n: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    dt = quad.dtype
    return quad.initial_state(
        n,
        pos_w=torch.randn(n, 3, generator=g, dtype=dt),
        vel_w=torch.randn(n, 3, generator=g, dtype=dt),
        omega_b=0.3 * torch.randn(n, 3, generator=g, dtype=dt),
    )


# The full 8 x 26 Jacobian is checked in two halves (translation, rotation) so that each test
# stays under the 5 s budget: gradcheck runs one backward pass per output entry, twice.
@pytest.mark.parametrize("fields", [("pos_w", "vel_w"), ("quat_wxyz", "omega_b")])
def test_gradcheck_ctbr_three_steps(fields: tuple[str, str]) -> None:
    """Action (N=2, 4) -> state after 3 control steps (18 sub-steps of controller, mixer, motor
    lag, integrator). Hover action u0 = 2/3 - 1 = -1/3 plus +-0.05: collective 4.5 +- 0.34 N and
    rate setpoints up to 0.15 rad/s keep every rotor inside (0, 5 N), so no clamp kink is hit."""
    quad = _quad()
    s0 = _start(quad, 2)
    g = torch.Generator().manual_seed(1)
    action = (quad.hover_action + 0.05 * torch.randn(2, 4, generator=g, dtype=F64)).requires_grad_()

    def rollout(a: torch.Tensor) -> tuple[torch.Tensor, ...]:
        s = s0
        for _ in range(3):
            s = quad.step_ctbr(s, a)
        return tuple(getattr(s, f) for f in fields)

    # every rotor command strictly inside (0, T_max) along the way (checked, not assumed)
    s = s0
    for _ in range(3):
        thrust_n = (action.detach()[:, 0] + 1) * 0.5 * quad.mass_kg * quad.max_acc_mps2
        cmd = quad.rate_controller(s, thrust_n, action.detach()[:, 1:] * 3.0)
        assert 0.3 < cmd.min().item() and cmd.max().item() < 4.0
        s = quad.step_ctbr(s, action.detach())
    # Full (not fast-mode) Jacobian check. The undefined-output-grad probe
    # exercises autograd's own None handling, not our physics, and costs a second pass: skipped.
    assert torch.autograd.gradcheck(
        rollout, (action,), eps=1e-6, atol=1e-7, rtol=1e-5, check_undefined_grad=False
    )


def test_gradcheck_rotor_step_wrt_velocity_and_omega() -> None:
    quad = _quad()
    s0 = _start(quad, 2, seed=3)
    cmd = quad.hover_rotor_thrust_n + torch.tensor([0.3, -0.2, 0.1, -0.1], dtype=F64)
    vel = s0.vel_w.clone().requires_grad_()
    omega = s0.omega_b.clone().requires_grad_()

    def step(v: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, ...]:
        s = quad.step_rotor(s0._replace(vel_w=v, omega_b=w), cmd.expand(2, 4))
        s = quad.step_rotor(s, cmd.expand(2, 4))
        return s.pos_w, s.quat_wxyz, s.vel_w, s.omega_b

    assert torch.autograd.gradcheck(
        step, (vel, omega), eps=1e-6, atol=1e-7, rtol=1e-5, check_undefined_grad=False
    )


def test_bptt_rollout_256_agents_32_steps() -> None:
    quad = _quad(torch.float32)
    s = _start(quad, 256, seed=4)
    g = torch.Generator().manual_seed(5)
    # 0.05-sigma commands: the rate loop stays clear of rotor saturation (with the default hard
    # clamp a fully saturated step would pass exactly zero gradient, which test_saturated_rotor_gradient covers)
    actions = (quad.hover_action + 0.05 * torch.randn(32, 256, 4, generator=g)).requires_grad_()
    goal = torch.tensor([1.0, -2.0, 3.0])
    loss = torch.zeros(())
    for k in range(32):
        s = quad.step_ctbr(s, actions[k])
        loss = loss + (s.pos_w - goal).square().sum()
    loss.backward()
    grad = actions.grad
    assert grad is not None and grad.shape == (32, 256, 4)
    assert torch.isfinite(grad).all()
    per_step = grad.abs().sum(dim=(1, 2))
    assert (per_step > 0).all(), per_step
    # the collective-thrust channel moves every agent's position in every step, last one included
    assert (grad[:, :, 0] != 0).all()
    # earlier actions act longer on the summed positions: step 0 outweighs step 31
    assert per_step[0] > per_step[-1]


def test_reset_mid_rollout_blocks_gradients() -> None:
    quad = _quad()
    n = 6
    s = _start(quad, n, seed=6)
    g = torch.Generator().manual_seed(7)
    actions = (quad.hover_action + 0.1 * torch.randn(6, n, 4, generator=g, dtype=F64)).requires_grad_()
    for k in range(3):
        s = quad.step_ctbr(s, actions[k])
    reset = torch.tensor([True, False, True, False, False, True])
    fresh = quad.initial_state(n, pos_w=torch.full((n, 3), 5.0, dtype=F64))
    s = s.where(reset, fresh)
    assert torch.equal(s.pos_w[reset], fresh.pos_w[reset])
    post_loss = torch.zeros(n, dtype=F64)
    for k in range(3, 6):
        s = quad.step_ctbr(s, actions[k])
        post_loss = post_loss + s.pos_w.square().sum(-1)
    (grad_reset,) = torch.autograd.grad(post_loss[reset].sum(), actions, retain_graph=True)
    assert torch.equal(grad_reset[:3], torch.zeros(3, n, 4, dtype=F64))  # exactly 0 pre-reset
    assert (grad_reset[3:, reset].abs().sum(-1) > 0).all()  # post-reset actions still count
    (grad_kept,) = torch.autograd.grad(post_loss[~reset].sum(), actions)
    assert (grad_kept[:3, ~reset].abs().sum(-1) > 0).all()  # non-reset agents: non-zero
    assert torch.equal(grad_kept[:, reset], torch.zeros(6, 3, 4, dtype=F64))  # no cross-talk


def test_detach_cuts_the_graph() -> None:
    quad = _quad()
    s = _start(quad, 3, seed=8)
    before = (quad.hover_action + torch.zeros(3, 4, dtype=F64)).requires_grad_()
    after = (quad.hover_action + torch.zeros(3, 4, dtype=F64)).requires_grad_()
    s = quad.step_ctbr(s, before)
    cut = s.detach()
    assert all(not t.requires_grad for t in cut)
    assert torch.equal(cut.pos_w, s.pos_w)
    loss = quad.step_ctbr(cut, after).pos_w.square().sum()
    g_before, g_after = torch.autograd.grad(loss, (before, after), allow_unused=True)
    assert g_before is None
    assert g_after is not None and g_after.abs().sum() > 0


@pytest.mark.parametrize(("saturation", "passes"), [("straight_through", True), ("hard", False)])
def test_saturated_rotor_gradient(saturation: str, passes: bool) -> None:
    quad = _quad(saturation=saturation)
    s0 = quad.initial_state(1)
    # rotor 0 commanded 8 N > T_max = 5 N: forward clamps to 5 N in both modes
    cmd = torch.tensor([[8.0, 1.2, 1.2, 1.2]], dtype=F64, requires_grad=True)
    s = quad.step_rotor(s0, cmd)
    # motor lag from hover 0.46 * 9.81 / 4 = 1.12815 N towards 5 N over 30 ms: 3.44007 N
    target = 5.0 + (0.46 * 9.81 / 4 - 5.0) * math.exp(-0.03 / 0.033)
    assert s.motor_thrust_n[0, 0].item() == pytest.approx(target, rel=1e-12)
    (grad,) = torch.autograd.grad(s.vel_w[0, 2], cmd)
    assert grad[0, 1:].abs().min() > 0  # unsaturated rotors always pass gradient
    assert (grad[0, 0] > 0).item() is passes  # more thrust -> faster climb, when passed
    if not passes:
        assert grad[0, 0].item() == 0.0
    # the same for the CTBR action clamp: u0 = 1.5 > 1
    action = torch.tensor([[1.5, 0.0, 0.0, 0.0]], dtype=F64, requires_grad=True)
    (g_act,) = torch.autograd.grad(quad.step_ctbr(s0, action).vel_w[0, 2], action)
    assert (g_act[0, 0] > 0).item() is passes
    if not passes:
        assert g_act[0, 0].item() == 0.0
