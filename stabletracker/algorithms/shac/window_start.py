"""Where a BPTT window's graph begins, and how fast the state's gradient fades along it."""

from __future__ import annotations

from stabletracker.dynamics import QuadState
from stabletracker.task import TaskState


def grad_leaves(state: TaskState) -> TaskState:
    """The state a BPTT window starts from (already cut) with the tensors that carry gradient in
    every later step made to require it: the simulated motion, the rotor thrusts, a non-empty
    command queue (it holds actions) and the last action. Values and the actor's gradient are
    unchanged; but torch.compile guards on ``requires_grad``, so the window's first step now runs
    the compiled variant of the other steps, and a training compiles each region once instead of
    twice (the first run's compile time: benchmarks/cold_start.py)."""
    leaf = lambda t: t if t.requires_grad else t.requires_grad_()  # noqa: E731
    q = state.quad
    quad = q._replace(pos_w=leaf(q.pos_w), quat_wxyz=leaf(q.quat_wxyz), vel_w=leaf(q.vel_w), omega_b=leaf(q.omega_b),
                      motor_thrust_n=leaf(q.motor_thrust_n),
                      cmd_queue=leaf(q.cmd_queue) if q.cmd_queue.numel() else q.cmd_queue)  # fmt: skip
    return state._replace(quad=quad, prev_action=leaf(state.prev_action))


def decay_gradient(state: TaskState, factor: float) -> TaskState:
    """x = a x + (1 - a) x.detach(): same value, state gradient scaled by a per step."""
    if factor >= 1.0:
        return state
    q = QuadState(*(factor * t + (1.0 - factor) * t.detach() for t in state.quad))
    return state._replace(quad=q)
