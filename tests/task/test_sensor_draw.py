"""Each sensing agent's own sensor (``RandomisationConfig.sensor_*``, ``SensorDraw``): an agent with
drawn latency l, pixel and range noise and dropout rate sees, in a batch whose frame buffer holds
the longest latency, exactly what a one-sensor perception configured with its values gives it
alone; the draws stay in their ranges and depend only on the agent's key and step; the task raises
the buffer, draws at every start and redraws at a restart."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from stabletracker import records
from stabletracker.errors import ConfigError
from stabletracker.task import TaskConfig, TrackingTask
from stabletracker.task.camera import CameraConfig
from stabletracker.task.perception import PerceptionConfig, perception_reset, perception_step
from stabletracker.task.randomisation import RandomisationConfig, draw_sensor
from stabletracker.task.sensing import SensorConfig, SensorDraw

DT_S = 0.03
REAL = PerceptionConfig.from_spec("realistic,dropout_prob=0.2")  # many misses: the dropout rate matters
# Hand values, one agent each: latency 0..3, noise and dropout all different from the config's.
LATENCY = [0, 1, 2, 3]
PIXEL_PX = [0.5, 4.0, 2.0, 8.0]
RANGE_FRAC = [0.01, 0.2, 0.05, 0.1]
DROPOUT = [0.0, 0.5, 0.2, 0.9]


def _flight(n: int, steps: int) -> tuple[list, list]:
    """A drone drifting and turning slowly while a target walks past it, (N, ...) per step (every
    agent the same flight: only its sensor differs)."""
    template = TrackingTask(TaskConfig(num_scenes=1, agents_per_scene=1)).reset()[0].quad
    quads, targets = [], []
    for k in range(steps + 1):
        t = k * DT_S
        yaw = torch.tensor(0.05 * t)
        pos = torch.tensor([[0.2 * t, 0.1 * math.sin(t), 1.5]])
        quat = torch.stack((torch.cos(yaw / 2), 0 * yaw, 0 * yaw, torch.sin(yaw / 2))).reshape(1, 4)
        quad = template._replace(pos_w=pos, quat_wxyz=quat)
        quads.append(records.map_tensors(lambda x: x.expand(n, *x.shape[1:]).clone(), quad))
        targets.append(torch.tensor([[3.0, -0.5 + 1.5 * t, 1.5]]).repeat(n, 1))
    return quads, targets


def _run(cfg: PerceptionConfig, draw: SensorDraw | None, key: torch.Tensor, steps: int = 30) -> list:
    n = key.shape[0]
    quads, targets = _flight(n, steps)
    vel = torch.tensor([[0.0, 1.5, 0.0]]).repeat(n, 1)
    state, seen = perception_reset(cfg, DT_S, quads[0], targets[0], vel, key, draw=draw)
    out = [seen]
    for k in range(1, steps + 1):
        step = torch.full_like(key, k)
        state, seen = perception_step(cfg, CameraConfig(), DT_S, state, quads[k], targets[k], key, step)
        out.append(seen)
    return out


def test_each_agent_sees_what_its_own_sensor_gives_it_alone() -> None:
    key = torch.tensor([11, 12, 13, 14])
    draw = SensorDraw(torch.tensor(LATENCY), torch.tensor(PIXEL_PX), torch.tensor(RANGE_FRAC),
                      torch.tensor(DROPOUT, dtype=torch.float64))  # fmt: skip
    batch_cfg = dataclasses.replace(REAL, sensor=dataclasses.replace(REAL.sensor, latency_steps=3))
    batch = _run(batch_cfg, draw, key)
    for i in range(4):
        own = dataclasses.replace(REAL.sensor, latency_steps=LATENCY[i], pixel_noise_px=PIXEL_PX[i],
                                  range_noise_frac=RANGE_FRAC[i], dropout_prob=DROPOUT[i])  # fmt: skip
        alone = _run(dataclasses.replace(REAL, sensor=own), None, key[i : i + 1])
        for k, (b, a) in enumerate(zip(batch, alone, strict=True)):
            assert torch.equal(b.detection.valid[i : i + 1], a.detection.valid), (i, k)
            torch.testing.assert_close(b.detection.uv_px[i : i + 1], a.detection.uv_px, rtol=0, atol=1e-5)
            torch.testing.assert_close(b.tgt_pos_w[i : i + 1], a.tgt_pos_w, rtol=0, atol=1e-5)
            torch.testing.assert_close(b.tgt_cov[i : i + 1], a.tgt_cov, rtol=1e-5, atol=1e-7)
    # The hand values matter: the agents' delivered frames differ in count and timing.
    counts = [int(sum(s.detection.valid[i] for s in batch)) for i in range(4)]
    assert counts[0] > counts[2] > counts[3], counts
    first = [next(k for k, s in enumerate(batch) if s.detection.valid[i]) for i in range(3)]
    assert first[0] == 1 and first[1] >= 2 and first[2] >= 3, first  # entry 0 is the reset's (none)


def test_a_draw_of_the_configs_own_values_changes_nothing() -> None:
    key = torch.arange(5)
    n = key.shape[0]
    s = REAL.sensor
    same = SensorDraw(torch.full((n,), s.latency_steps), torch.full((n,), s.pixel_noise_px),
                      torch.full((n,), s.range_noise_frac),
                      torch.full((n,), s.dropout_prob, dtype=torch.float64))  # fmt: skip
    for a, b in zip(_run(REAL, same, key), _run(REAL, None, key), strict=True):
        assert torch.equal(a.detection.valid, b.detection.valid)
        assert torch.equal(a.tgt_pos_w, b.tgt_pos_w) and torch.equal(a.tgt_cov, b.tgt_cov)


RANGES = RandomisationConfig(sensor_latency_steps=(0, 3), pixel_noise_px=(1.0, 4.0), range_noise_frac=(0.02, 0.1),
                             dropout_prob=(0.0, 0.15))  # fmt: skip


def test_draws_stay_in_their_ranges_cover_every_latency_and_depend_on_key_and_step_only() -> None:
    sensor = RANGES.sensor_buffer(SensorConfig(kind="realistic"))
    assert sensor.latency_steps == 3
    key = torch.arange(4000)
    d = draw_sensor(RANGES, sensor, key, torch.zeros_like(key), torch.float32)
    assert d is not None
    assert set(d.latency_steps.tolist()) == {0, 1, 2, 3}
    assert 1.0 <= d.pixel_noise_px.min() and d.pixel_noise_px.max() <= 4.0
    assert 0.02 <= d.range_noise_frac.min() and d.range_noise_frac.max() <= 0.1
    assert 0.0 <= d.dropout_prob.min() and d.dropout_prob.max() <= 0.15 and d.dropout_prob.dtype == torch.float64
    alone = draw_sensor(RANGES, sensor, key[7:8], torch.zeros(1, dtype=torch.long), torch.float32)
    assert alone is not None and all(torch.equal(a, b[7:8]) for a, b in zip(alone, d, strict=True))
    later = draw_sensor(RANGES, sensor, key, torch.ones_like(key), torch.float32)
    assert later is not None and not torch.equal(later.pixel_noise_px, d.pixel_noise_px)
    # A range left None keeps the config's value for every agent; nothing ranged: no draw at all.
    only_latency = draw_sensor(RandomisationConfig(sensor_latency_steps=(1, 2)), sensor, key, 0 * key, torch.float32)
    assert only_latency is not None and torch.all(only_latency.pixel_noise_px == sensor.pixel_noise_px)
    assert draw_sensor(RandomisationConfig(), sensor, key, 0 * key, torch.float32) is None
    # A buffer shorter than the longest drawn latency is refused, not silently wrapped around.
    with pytest.raises(ValueError, match="sensor buffer of 2 steps is shorter than the drawn latency 3"):
        draw_sensor(RANGES, SensorConfig(kind="realistic"), key, 0 * key, torch.float32)


def test_bad_sensor_ranges_are_one_line_errors_naming_the_key() -> None:
    for kw, name in (({"sensor_latency_steps": (2, 1)}, "sensor_latency_steps"),
                     ({"sensor_latency_steps": (0, 1.5)}, "sensor_latency_steps"),
                     ({"dropout_prob": (0.0, 1.5)}, "dropout_prob"),
                     ({"pixel_noise_px": (-1.0, 2.0)}, "pixel_noise_px"),
                     ({"range_noise_frac": (0.0, float("nan"))}, "range_noise_frac")):  # fmt: skip
        with pytest.raises(ConfigError, match=name):
            RandomisationConfig(**kw)


def test_the_task_raises_the_buffer_draws_per_agent_and_redraws_at_a_restart() -> None:
    cfg = TaskConfig(num_scenes=2, agents_per_scene=3, episode_steps=5, perception=REAL, randomisation=RANGES)
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(3))
    assert task.perception is not None and task.perception.sensor.latency_steps == 3
    state, _ = task.reset()
    assert state.perception is not None and state.perception.draw is not None
    assert state.perception.sensor.pending.valid.shape == (6, 3)
    before = state.perception.draw
    for _ in range(5):  # every agent reaches its episode end at step 5 and restarts
        state = task.step(state, task.quad.hover_action.expand(6, 4).clone()).state
    after = state.perception.draw
    assert not torch.equal(before.pixel_noise_px, after.pixel_noise_px)
    # Without sensor ranges the task keeps the config's buffer and draws nothing.
    plain = TrackingTask(dataclasses.replace(cfg, randomisation=RandomisationConfig()))
    assert plain.perception.sensor.latency_steps == 2 and plain.reset()[0].perception.draw is None


def test_harsh_agents_draw_the_harder_half_of_every_range_and_always_sense() -> None:
    from stabletracker.task.randomisation import draw_world, harsh_agents

    cfg = dataclasses.replace(RANGES, command_delay_steps=(0, 3), motor_time_constant_s=(0.02, 0.06),
                              thrust_scale=(0.8, 1.2), mass_scale=(0.85, 1.2), harsh_fraction=0.3)  # fmt: skip
    key = torch.arange(4000)
    step = torch.zeros_like(key)
    harsh = harsh_agents(cfg, key, step)
    assert 0.25 < harsh.float().mean() < 0.35
    w = draw_world(cfg, 0.033, key, step, torch.float32)
    p = w.plant
    assert set(p.delay_steps[harsh].tolist()) == {2, 3} and set(p.delay_steps[~harsh].tolist()) == {0, 1, 2, 3}
    assert p.motor_time_constant_s[harsh].min() >= 0.04 and p.thrust_scale[harsh].max() <= 1.0
    assert p.mass_scale[harsh].min() >= 1.025 and p.mass_scale[~harsh].min() < 0.9
    sensor = cfg.sensor_buffer(SensorConfig(kind="realistic"))
    d = draw_sensor(cfg, sensor, key, step, torch.float32)
    assert d is not None and set(d.latency_steps[harsh].tolist()) == {2, 3}
    assert d.dropout_prob[harsh].min() >= 0.075 and d.pixel_noise_px[harsh].min() >= 2.5
    # The plain agents' draws are those of the config without harsh agents (their lanes untouched).
    plain = draw_world(dataclasses.replace(cfg, harsh_fraction=0.0), 0.033, key, step, torch.float32)
    assert torch.equal(plain.plant.mass_scale[~harsh], p.mass_scale[~harsh])
    # In a task with the sensor on 10 % of the agents, every harsh agent observes through it.
    task_cfg = TaskConfig(num_scenes=50, agents_per_scene=8, perception=REAL, randomisation=cfg,
                          perception_fraction=0.1)
    task = TrackingTask(task_cfg, generator=torch.Generator().manual_seed(3))
    state, _ = task.reset()
    h = harsh_agents(cfg, state.noise_key, state.noise_step)
    assert h.any() and bool(state.perception.active[h].all())
    assert 0.3 < state.perception.active.float().mean() < 0.5  # 10 % + 90 % x 30 %


def test_a_draw_of_the_configs_own_latency_starts_a_float64_filter_where_the_config_does() -> None:
    # The filter's start is the target carried back by the latency; in a float64 task the drawn
    # latency's seconds must be float64 too (an int tensor times a Python float is float32).
    key = torch.arange(3)
    quads, targets = _flight(3, 1)
    quad = records.map_tensors(lambda x: x.double() if x.is_floating_point() else x, quads[0])
    tgt, vel = targets[0].double(), torch.tensor([[0.0, 1.7, 0.3]], dtype=torch.float64).repeat(3, 1)
    s = REAL.sensor
    same = SensorDraw(torch.full((3,), s.latency_steps), torch.full((3,), s.pixel_noise_px, dtype=torch.float64),
                      torch.full((3,), s.range_noise_frac, dtype=torch.float64),
                      torch.full((3,), s.dropout_prob, dtype=torch.float64))  # fmt: skip
    drawn = perception_reset(REAL, DT_S, quad, tgt, vel, key, draw=same)[1]
    configured = perception_reset(REAL, DT_S, quad, tgt, vel, key)[1]
    assert drawn.tgt_pos_w.dtype == torch.float64
    assert torch.equal(drawn.tgt_pos_w, configured.tgt_pos_w)
