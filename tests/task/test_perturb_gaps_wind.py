"""The wind model (task/wind.py) beyond test_perturb.py and test_randomisation.py: a bad wind is a
one-line error naming the problem; the constant wind is (N, 3) in the clock's dtype, exact in
float64, with gusts added at any gust RMS (1 m/s too); an agent's own wind comes back in the clock's
dtype; the gusts repeat every 10 s (periods 10, 3.3, 1.4 s), have RMS exactly ``gust_mps`` per
axis over that period, and their random phases make the agents' gusts at one instant spread with
mean 0 and RMS ``gust_mps``."""

import math

import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.task.wind import WindConfig, agent_wind_velocity, gusts, wind_velocity


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"speed_mps": math.inf}, "speed_mps must be >= 0 m/s and finite, got inf"),
        ({"gust_mps": math.inf}, "gust_mps must be >= 0 m/s and finite, got inf"),
        ({"gust_mps": -0.5}, "gust_mps must be >= 0 m/s and finite, got -0.5"),
        ({"direction_deg": math.nan}, "wind direction must be a finite angle in deg, got nan"),
        ({"direction_deg": -math.inf}, "wind direction must be a finite angle in deg, got -inf"),
    ],
)
def test_a_bad_wind_is_a_one_line_error_naming_the_problem(kw, message) -> None:
    with pytest.raises(ConfigError) as info:
        WindConfig(**kw)
    assert str(info.value) == message


def test_the_constant_wind_is_n_by_3_in_the_clocks_dtype_and_exact() -> None:
    key = torch.tensor([1, 2, 3, 4], dtype=torch.long)
    t = torch.tensor([0.0, 0.5, 1.0, 7.0], dtype=torch.float64)
    w = wind_velocity(WindConfig(speed_mps=2.0, direction_deg=30.0), key, t)
    assert w.shape == (4, 3) and w.dtype == torch.float64
    by_hand = torch.tensor([2.0 * math.cos(math.pi / 6), 2.0 * math.sin(math.pi / 6), 0.0], dtype=torch.float64)
    assert torch.allclose(w, by_hand.expand(4, 3), rtol=0, atol=1e-15)
    w32 = wind_velocity(WindConfig(speed_mps=2.0, direction_deg=30.0), key, t.float())
    assert w32.shape == (4, 3) and w32.dtype == torch.float32


def test_gusts_of_1_mps_are_added_like_any_other() -> None:
    key = torch.tensor([5, 6, 7], dtype=torch.long)
    t = torch.tensor([0.3, 2.0, 11.0], dtype=torch.float64)
    w = wind_velocity(WindConfig(speed_mps=0.0, gust_mps=1.0), key, t)
    assert torch.equal(w, gusts(1.0, key, t)) and w.abs().min() > 0


def test_an_agents_own_wind_comes_back_in_the_clocks_dtype() -> None:
    key = torch.tensor([3, 4], dtype=torch.long)
    t = torch.tensor([1.3, 7.9], dtype=torch.float32)
    f64 = torch.float64
    w = agent_wind_velocity(torch.tensor([2.5, 1.0], dtype=f64), torch.tensor([0.0, math.pi / 2], dtype=f64),
                            torch.tensor([0.0, 0.0], dtype=f64), key, t)  # fmt: skip
    assert w.dtype == torch.float32
    assert torch.allclose(w, torch.tensor([[2.5, 0.0, 0.0], [0.0, 1.0, 0.0]]), rtol=0, atol=1e-6)


def test_gusts_repeat_every_10_s() -> None:
    # 0.1, 0.3 and 0.7 Hz: 1, 3 and 7 whole cycles in 10 s, so the gust at t + 10 k s is that at t.
    key = torch.tensor([11, -5, 2**40], dtype=torch.long)
    t = torch.tensor([0.0, 1.7, 4.2], dtype=torch.float64)
    g = gusts(1.5, key, t)
    for k in (1, 1000):
        assert torch.allclose(gusts(1.5, key, t + 10.0 * k), g, rtol=0, atol=1e-9), k
    # ... and not after half a period (the sum is no constant).
    assert not torch.allclose(gusts(1.5, key, t + 5.0), g, rtol=0, atol=1e-3)


def test_the_gust_rms_over_one_period_is_exactly_the_configured_rms() -> None:
    # 100 equally spaced samples of the 10 s period: each sinusoid's mean square is exactly half its
    # amplitude squared and the cross terms vanish, so the RMS per axis is gust_mps to rounding.
    time_s = torch.arange(100, dtype=torch.float64) * 0.1
    for key in (7, -123456789):
        g = gusts(1.5, torch.full((100,), key, dtype=torch.long), time_s)
        assert torch.allclose(g.pow(2).mean(0).sqrt(), torch.full((3,), 1.5, dtype=torch.float64), rtol=1e-12, atol=0)
        assert torch.allclose(g.mean(0), torch.zeros(3, dtype=torch.float64), rtol=0, atol=1e-12)


def test_the_random_phases_spread_the_agents_gusts_at_one_instant() -> None:
    # Phases uniform over the circle: across 4000 agents at t = 0 the gust per axis has mean ~0 and
    # RMS ~gust_mps (1.5 / sqrt(4000) = 0.024 m/s of sampling error).
    key = torch.arange(4000, dtype=torch.long)
    g = gusts(1.5, key, torch.zeros(4000, dtype=torch.float64))
    assert g.mean(0).abs().max() < 0.1, g.mean(0)
    assert torch.allclose(g.std(0), torch.full((3,), 1.5, dtype=torch.float64), rtol=0.05), g.std(0)
