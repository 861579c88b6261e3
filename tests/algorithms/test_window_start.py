"""A BPTT window starts from a state whose tensors require gradient exactly where the states of
its later steps do (shac/window_start.grad_leaves): torch.compile guards on ``requires_grad``, so a
mismatch compiles every compiled region of the step twice (benchmarks/cold_start.py)."""

import dataclasses

import pytest
import torch

from stabletracker.algorithms.shac.window_start import grad_leaves
from stabletracker.dynamics import QuadState
from stabletracker.task import TaskConfig, TrackingTask

COMPILED_INPUTS = ("pos_w", "quat_wxyz", "vel_w", "omega_b", "motor_thrust_n", "cmd_queue", "drag_lin_nspm")


def _pattern(state) -> dict[str, bool]:
    quad = {k: getattr(state.quad, k).requires_grad for k in COMPILED_INPUTS}
    return {**quad, "prev_action": state.prev_action.requires_grad}


@pytest.mark.parametrize("delay", [0, 2])
def test_the_window_start_requires_grad_where_every_later_step_does(delay: int) -> None:
    cfg = TaskConfig(num_scenes=2, agents_per_scene=2)
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, command_delay_steps=delay))
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(0))
    state, _ = task.reset()
    weight = torch.ones(4, requires_grad=True)  # an action that carries gradient, as the actor's does
    start = grad_leaves(task.cut(state))
    later = start
    for _ in range(3):
        later = task.step(later, task.quad.hover_action.expand(4, 4) * weight).state
    assert _pattern(start) == _pattern(later)
    assert _pattern(start)["pos_w"] and not _pattern(start)["drag_lin_nspm"]
    assert _pattern(start)["cmd_queue"] == (delay > 0)
    # the values are the cut state's own
    for a, b in zip(QuadState(*start.quad), task.cut(state).quad, strict=True):
        assert torch.equal(a, b)
