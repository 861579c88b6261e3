"""Training's per-agent real-flight variation (task/randomisation.py): the draws stay in their
ranges, depend only on the agent's stream, reach the simulator, and are re-drawn at a restart."""

import dataclasses

import pytest
import torch

from stabletracker.dynamics import Quadrotor
from stabletracker.errors import ConfigError
from stabletracker.task import TaskConfig, TrackingTask
from stabletracker.task.randomisation import RandomisationConfig, draw_world
from stabletracker.task.wind import WindConfig, agent_wind_velocity, wind_velocity

FULL = RandomisationConfig(
    command_delay_steps=(0, 2), motor_time_constant_s=(0.02, 0.06), thrust_scale=(0.8, 1.2),
    mass_scale=(0.85, 1.2), inertia_scale=(0.7, 1.3), wind_mps=(0.0, 3.0), gust_mps=(0.0, 1.5),
)  # fmt: skip


def test_draws_stay_in_their_ranges_and_cover_every_delay() -> None:
    key = torch.arange(4000, dtype=torch.long) * 7919
    w = draw_world(FULL, 0.033, key, torch.zeros_like(key), torch.float32)
    p = w.plant
    for t, (lo, hi) in ((p.mass_scale, FULL.mass_scale), (p.inertia_scale, FULL.inertia_scale),
                        (p.thrust_scale, FULL.thrust_scale), (p.motor_time_constant_s, FULL.motor_time_constant_s),
                        (w.wind_mps, FULL.wind_mps), (w.gust_mps, FULL.gust_mps)):  # fmt: skip
        assert lo <= t.min().item() and t.max().item() <= hi and t.max() - t.min() > 0.9 * (hi - lo)
    # Each quantity its own lane of the stream: no two drawn quantities move together.
    draws = torch.stack([p.mass_scale, p.inertia_scale, p.thrust_scale, p.motor_time_constant_s, w.wind_mps,
                         w.wind_dir_rad, w.gust_mps, p.delay_steps.float()])  # fmt: skip
    corr = torch.corrcoef(draws.double()) - torch.eye(8, dtype=torch.float64)
    assert corr.abs().max() < 0.1
    counts = torch.bincount(p.delay_steps, minlength=3)
    assert counts.tolist() == pytest.approx([4000 / 3] * 3, rel=0.1)


def test_a_draw_depends_only_on_the_agents_key_and_step() -> None:
    key = torch.tensor([5, 17, 99], dtype=torch.long)
    step = torch.tensor([0, 3, 8], dtype=torch.long)
    batch = draw_world(FULL, 0.033, key, step, torch.float64)
    alone = draw_world(FULL, 0.033, key[1:2], step[1:2], torch.float64)
    assert all(torch.equal(a[1:2], b) for a, b in zip(batch.plant, alone.plant, strict=True))
    later = draw_world(FULL, 0.033, key, step + 1, torch.float64)
    assert not torch.equal(batch.plant.mass_scale, later.plant.mass_scale)


def test_bad_ranges_are_one_line_errors_naming_the_key() -> None:
    with pytest.raises(ConfigError, match="command_delay_steps"):
        RandomisationConfig(command_delay_steps=(2, 1))
    with pytest.raises(ConfigError, match="mass_scale"):
        RandomisationConfig(mass_scale=(0.0, 1.0))
    with pytest.raises(ConfigError, match="wind_mps"):
        RandomisationConfig(wind_mps=(0.0, float("inf")))
    assert not RandomisationConfig().active and FULL.active


def test_agent_wind_equals_the_evaluations_wind_for_the_same_values() -> None:
    key = torch.tensor([3, 4], dtype=torch.long)
    t = torch.tensor([1.3, 7.9], dtype=torch.float64)
    cfg = WindConfig(2.5, 90.0, 1.2)
    ours = agent_wind_velocity(torch.full((2,), 2.5, dtype=torch.float64), torch.full((2,), torch.pi / 2,
                               dtype=torch.float64), torch.full((2,), 1.2, dtype=torch.float64), key, t)  # fmt: skip
    assert torch.allclose(ours, wind_velocity(cfg, key, t), rtol=0, atol=1e-12)


def _task(**kw) -> TrackingTask:
    cfg = TaskConfig(num_scenes=2, agents_per_scene=3, randomisation=FULL, **kw)
    return TrackingTask(cfg, generator=torch.Generator().manual_seed(0), dtype=torch.float64)


def test_the_step_flies_each_agents_drawn_vehicle_and_wind() -> None:
    task = _task()
    state, _ = task.reset()
    assert state.world is not None and task.quad.sim.command_delay_steps == 2  # the queue holds the longest delay
    action = task.quad.hover_action.expand(task.num_agents, 4)
    res = task.step(state, action, auto_reset=False)
    w = state.world
    clocks = state.time_s[task.scene_of_agent]
    wind = agent_wind_velocity(w.wind_mps, w.wind_dir_rad, w.gust_mps, state.noise_key, clocks)
    by_hand = task.quad.step_ctbr(state.quad, action, wind, w.plant)
    assert torch.equal(res.state.quad.vel_w, by_hand.vel_w)
    nominal = task.quad.step_ctbr(state.quad, action)
    assert not torch.allclose(res.state.quad.vel_w, nominal.vel_w)


def test_a_restarted_agent_gets_a_new_vehicle_the_others_keep_theirs() -> None:
    task = _task(episode_steps=3)
    state, _ = task.reset()
    state = state._replace(episode_step=torch.tensor([2, 0, 0, 0, 0, 0]))  # agent 0 truncates on this step
    res = task.step(state, task.quad.hover_action.expand(task.num_agents, 4))
    before, after = state.world.plant.mass_scale, res.state.world.plant.mass_scale
    assert res.truncated.tolist() == [True, False, False, False, False, False]
    assert after[0] != before[0] and torch.equal(after[1:], before[1:])
    drawn = draw_world(FULL, task.quad.motor_time_constant_s, state.noise_key, state.noise_step + 1, torch.float64)
    assert after[0] == drawn.plant.mass_scale[0]


def test_without_randomisation_the_task_runs_the_nominal_vehicle() -> None:
    task = TrackingTask(TaskConfig(num_scenes=1, agents_per_scene=2), generator=torch.Generator().manual_seed(0))
    state, _ = task.reset()
    assert state.world is None and isinstance(task.quad, Quadrotor) and task.quad.sim.command_delay_steps == 0
    cfg = dataclasses.replace(TaskConfig(), randomisation=RandomisationConfig(command_delay_steps=(1, 1)))
    assert TrackingTask(cfg).quad.sim.command_delay_steps == 1
