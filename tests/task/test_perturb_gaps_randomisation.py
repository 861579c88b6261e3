"""Training's randomisation (task/randomisation.py) beyond test_randomisation.py and
test_sensor_draw.py: each refused range is one line naming the key, the limit and its unit; the
limits themselves are accepted; a whole-step range with a low end above 0 is uniform over its
steps; the wind heading is uniform over the circle; the sensor's four draws are independent and
each spans its range; harsh agents (harsh_fraction) stay inside every range, in its harder half,
with the wind heading untouched, and ``harsh_agents`` is a bool mask at both ends of the fraction."""

import dataclasses
import math

import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.task.randomisation import RandomisationConfig, draw_sensor, draw_world, harsh_agents
from stabletracker.task.sensing import SensorConfig

N = 4000
KEY = torch.arange(N, dtype=torch.long) * 7919
STEP = torch.zeros(N, dtype=torch.long)

# kwargs: the whole one-line message (the key, the limits, the unit where there is one).
REFUSED = [
    ({"command_delay_steps": (0, 11)}, "randomisation.command_delay_steps must be whole steps 0 <= lo <= hi <= 10, "
                                       "got (0, 11)"),
    ({"motor_time_constant_s": (0.1, 0.6)}, "randomisation.motor_time_constant_s must be a range "
                                            "0 <= lo <= hi <= 0.5 s, got (0.1, 0.6)"),
    ({"thrust_scale": (0.2, 1.0)}, "randomisation.thrust_scale must be a range 0.25 <= lo <= hi <= 4, got (0.2, 1.0)"),
    ({"inertia_scale": (1.0, 4.5)}, "randomisation.inertia_scale must be a range 0.25 <= lo <= hi <= 4, "
                                    "got (1.0, 4.5)"),
    ({"wind_mps": (0.0, 21.0)}, "randomisation.wind_mps must be a range 0 <= lo <= hi <= 20 m/s, got (0.0, 21.0)"),
    ({"gust_mps": (-1.0, 1.0)}, "randomisation.gust_mps must be a range 0 <= lo <= hi <= 20 m/s, got (-1.0, 1.0)"),
    ({"sensor_latency_steps": (0, 101)}, "randomisation.sensor_latency_steps must be whole steps "
                                         "0 <= lo <= hi <= 100, got (0, 101)"),
    ({"harsh_fraction": 1.5}, "randomisation.harsh_fraction must lie in [0, 1], got 1.5"),
    ({"pixel_noise_px": (0.0, 100.5)}, "randomisation.pixel_noise_px must be a range 0 <= lo <= hi <= 100 px, "
                                       "got (0.0, 100.5)"),
    ({"range_noise_frac": (0.0, 1.5)}, "randomisation.range_noise_frac must be a range 0 <= lo <= hi <= 1, "
                                       "got (0.0, 1.5)"),
    ({"dropout_prob": (0.0, 1.5)}, "randomisation.dropout_prob must be a range 0 <= lo <= hi <= 1, got (0.0, 1.5)"),
]  # fmt: skip


@pytest.mark.parametrize(("kw", "message"), REFUSED, ids=[next(iter(kw)) for kw, _ in REFUSED])
def test_a_range_beyond_its_limit_is_one_line_naming_key_limit_and_unit(kw, message) -> None:
    with pytest.raises(ConfigError) as info:
        RandomisationConfig(**kw)
    assert str(info.value) == message


def test_the_limits_themselves_are_accepted() -> None:
    cfg = RandomisationConfig(
        command_delay_steps=(0, 10), motor_time_constant_s=(0.0, 0.5), thrust_scale=(0.25, 4.0),
        mass_scale=(0.25, 4.0), inertia_scale=(4.0, 4.0), wind_mps=(0.0, 20.0), gust_mps=(20.0, 20.0),
        sensor_latency_steps=(0, 100), pixel_noise_px=(0.0, 100.0), range_noise_frac=(1.0, 1.0),
        dropout_prob=(0.0, 1.0), harsh_fraction=1.0,
    )  # fmt: skip
    assert cfg.max_delay_steps == 10 and cfg.harsh_fraction == 1.0
    # A range of one value (lo == hi) is a range: every agent draws that value.
    assert RandomisationConfig(sensor_latency_steps=(1, 1)).sensor_latency_steps == (1, 1)


def test_a_delay_range_above_zero_is_uniform_over_its_whole_steps() -> None:
    w = draw_world(RandomisationConfig(command_delay_steps=(1, 2)), 0.033, KEY, STEP, torch.float64)
    counts = torch.bincount(w.plant.delay_steps, minlength=3).tolist()
    assert counts[0] == 0 and counts[1:] == pytest.approx([N / 2, N / 2], rel=0.06), counts
    w = draw_world(RandomisationConfig(command_delay_steps=(2, 5)), 0.033, KEY, STEP, torch.float64)
    counts = torch.bincount(w.plant.delay_steps, minlength=6).tolist()
    assert counts[:2] == [0, 0] and counts[2:] == pytest.approx([N / 4] * 4, rel=0.1), counts


def test_the_wind_blows_towards_a_uniformly_random_heading() -> None:
    heading = draw_world(RandomisationConfig(wind_mps=(1.0, 2.0)), 0.033, KEY, STEP, torch.float64).wind_dir_rad
    # (0, 2 pi) and all of it: 4000 draws leave no gap wider than ~0.01 rad at either end.
    assert 0.0 < heading.min() < 0.01 and 2 * math.pi - 0.01 < heading.max() < 2 * math.pi
    assert heading.mean().item() == pytest.approx(math.pi, abs=0.1)
    # Each quarter of the circle about equally often.
    quarters = torch.bincount((heading / (math.pi / 2)).long(), minlength=4).tolist()
    assert quarters == pytest.approx([N / 4] * 4, rel=0.1), quarters


SENSOR_RANGES = RandomisationConfig(sensor_latency_steps=(0, 3), pixel_noise_px=(1.0, 4.0),
                                    range_noise_frac=(0.02, 0.1), dropout_prob=(0.0, 0.15))  # fmt: skip


def test_the_sensors_draws_are_independent_and_each_spans_its_range() -> None:
    sensor = SENSOR_RANGES.sensor_buffer(SensorConfig(kind="realistic"))
    d = draw_sensor(SENSOR_RANGES, sensor, KEY, STEP, torch.float64)
    assert d is not None
    for t, (lo, hi) in ((d.pixel_noise_px, SENSOR_RANGES.pixel_noise_px),
                        (d.range_noise_frac, SENSOR_RANGES.range_noise_frac),
                        (d.dropout_prob, SENSOR_RANGES.dropout_prob)):  # fmt: skip
        assert lo <= t.min().item() and t.max().item() <= hi and t.max() - t.min() > 0.9 * (hi - lo)
    # Uniform over the whole steps 0..3: each about a quarter.
    counts = torch.bincount(d.latency_steps, minlength=4).tolist()
    assert counts == pytest.approx([N / 4] * 4, rel=0.1), counts
    # Each quantity its own lane: no two move together.
    draws = torch.stack([d.latency_steps.double(), d.pixel_noise_px, d.range_noise_frac, d.dropout_prob])
    corr = torch.corrcoef(draws) - torch.eye(4, dtype=torch.float64)
    assert corr.abs().max() < 0.1, corr


def test_a_latency_range_above_zero_is_uniform_over_its_whole_steps() -> None:
    cfg = RandomisationConfig(sensor_latency_steps=(1, 2))
    d = draw_sensor(cfg, cfg.sensor_buffer(SensorConfig(kind="realistic")), KEY, STEP, torch.float64)
    assert d is not None
    counts = torch.bincount(d.latency_steps, minlength=3).tolist()
    assert counts[0] == 0 and counts[1:] == pytest.approx([N / 2, N / 2], rel=0.06), counts


WORLD_RANGES = RandomisationConfig(
    command_delay_steps=(0, 3), motor_time_constant_s=(0.02, 0.06), thrust_scale=(0.8, 1.2), mass_scale=(0.85, 1.2),
    inertia_scale=(0.7, 1.3), wind_mps=(0.0, 3.0), gust_mps=(0.0, 1.5),
)  # fmt: skip


def test_every_agent_harsh_draws_the_harder_half_inside_each_range() -> None:
    all_harsh = dataclasses.replace(WORLD_RANGES, harsh_fraction=1.0)
    assert bool(harsh_agents(all_harsh, KEY, STEP).all())  # a fraction of 1: every agent
    w = draw_world(all_harsh, 0.033, KEY, STEP, torch.float64)
    p = w.plant
    upper = ((p.mass_scale, (0.85, 1.2)), (p.inertia_scale, (0.7, 1.3)), (p.motor_time_constant_s, (0.02, 0.06)),
             (w.wind_mps, (0.0, 3.0)), (w.gust_mps, (0.0, 1.5)))  # fmt: skip
    for t, (lo, hi) in upper:  # more is harder: the top half, and never beyond the range
        mid = (lo + hi) / 2
        assert mid <= t.min().item() and t.max().item() <= hi and t.max().item() > hi - 0.01 * (hi - lo)
    lo, hi = 0.8, 1.2  # less thrust is harder: the bottom half
    assert lo <= p.thrust_scale.min().item() and p.thrust_scale.max().item() <= (lo + hi) / 2
    assert set(p.delay_steps.tolist()) == {2, 3}
    # The heading has no harder end: the same heading as without harsh agents, agent by agent.
    plain = draw_world(WORLD_RANGES, 0.033, KEY, STEP, torch.float64)
    assert torch.equal(w.wind_dir_rad, plain.wind_dir_rad)


def test_harsh_agents_is_a_bool_mask_at_both_ends_of_the_fraction() -> None:
    key, step = KEY[:5], STEP[:5]
    none = harsh_agents(RandomisationConfig(), key, step)
    assert none.dtype == torch.bool and none.shape == (5,) and not bool(none.any())
    every = harsh_agents(RandomisationConfig(harsh_fraction=1.0), key, step)
    assert every.dtype == torch.bool and every.tolist() == [True] * 5
