"""The last gaps the mutation run showed in the task (docs/testing.md): the configured airframe
and simulator reach the dynamics; re-drawn random paths keep the task's dtype and its path
configuration; a level task's random starts draw exactly four numbers per agent (the paper set-up's
stream); ``observe(noise=False)`` is the true state even with the realistic sensor."""

from __future__ import annotations

import dataclasses

import torch

from stabletracker.dynamics import Airframe, SimConfig
from stabletracker.dynamics.params import builtin_airframes
from stabletracker.targets import RandomPathConfig
from stabletracker.task import TaskConfig, TrackingTask
from stabletracker.task.observation import observation
from stabletracker.task.perception import PerceptionConfig


def test_the_configured_airframe_and_simulator_reach_the_dynamics() -> None:
    other = next(name for name in builtin_airframes() if name != TaskConfig().airframe)
    sim = SimConfig(command_delay_steps=2)
    task = TrackingTask(TaskConfig(num_scenes=1, agents_per_scene=1, airframe=other, sim=sim))
    assert task.quad.airframe == Airframe.builtin(other) and task.quad.sim == sim


def test_redrawn_paths_keep_the_tasks_dtype_and_path_configuration() -> None:
    cfg = TaskConfig(num_scenes=2, agents_per_scene=1, redraw_every_steps=1)
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    state, _ = task.reset()
    task.step(state, task.quad.hover_action.expand(2, 4))  # re-draws
    assert task.target.pos_w.dtype == torch.float64
    wide = dataclasses.replace(cfg, paths=dataclasses.replace(RandomPathConfig(), radius_min_m=4.0, radius_max_m=6.0))
    a = TrackingTask(cfg, generator=torch.Generator().manual_seed(0))
    b = TrackingTask(wide, generator=torch.Generator().manual_seed(0))
    for t in (a, b):
        s, _ = t.reset()
        t.step(s, t.quad.hover_action.expand(2, 4))
    pa, pb = a.target.pos_w, b.target.pos_w
    assert pa.shape != pb.shape or not torch.allclose(pa, pb)  # wider loops: other (and longer) paths


def test_a_level_task_draws_four_start_numbers_per_agent() -> None:
    task = TrackingTask(TaskConfig(num_scenes=2, agents_per_scene=3), generator=torch.Generator().manual_seed(7))
    before = task.generator.get_state()
    task.reset()
    ref = torch.Generator()
    ref.set_state(before)
    for _ in range(4):  # bearing, distance, height offset, drag scale
        torch.rand(6, generator=ref)
    assert torch.equal(ref.get_state(), task.generator.get_state())


def test_observe_without_noise_is_the_true_state_with_the_sensor_too() -> None:
    cfg = TaskConfig(num_scenes=1, agents_per_scene=2, perception=PerceptionConfig.from_spec("realistic"))
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(0))
    state, obs = task.reset()
    tgt = task.target_state(state.time_s)
    true = observation(state.quad, tgt.pos_w, tgt.vel_w)
    assert torch.equal(task.observe(state, noise=False), true) and not torch.equal(obs, true)
