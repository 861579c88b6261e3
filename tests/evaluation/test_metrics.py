"""Accuracy / stability statistics against hand-computed series and a naive loop."""

import math

import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.evaluation.metrics import (
    RunSummary,
    mean_abs,
    mean_window_std,
    moving_window_std,
    summarize,
    window_steps,
)


def _naive_moving_std(x: torch.Tensor, window: int) -> torch.Tensor:
    """Reference: one window at a time, population std (ddof 0) from its definition."""
    out = []
    for t in range(window - 1, x.shape[-1]):
        w = x[..., t - window + 1 : t + 1]
        m = w.mean(dim=-1, keepdim=True)
        out.append(((w - m) ** 2).mean(dim=-1).sqrt())
    return torch.stack(out, dim=-1)


def test_window_steps() -> None:
    assert window_steps(0.5, 0.03) == 17  # 0.5 / 0.03 = 16.67 -> 17
    assert window_steps(0.5, 0.005) == 100  # 0.5 / 0.005 = 100
    assert window_steps(0.5, 0.2) == 3  # 2.5 rounds half up -> 3
    assert window_steps(0.06, 0.03) == 2  # exactly two steps is the minimum
    for window_s, dt_s in [(0.05, 0.03), (0.5, 0.0), (0.5, -0.1), (float("nan"), 0.03)]:
        with pytest.raises(ConfigError):
            window_steps(window_s, dt_s)


def test_mean_abs_by_hand() -> None:
    x = torch.tensor([[-1.0, 2.0, -3.0, 4.0], [0.5, -0.5, 0.5, -0.5]])
    # (1 + 2 + 3 + 4) / 4 = 2.5; (4 * 0.5) / 4 = 0.5
    torch.testing.assert_close(mean_abs(x), torch.tensor([2.5, 0.5]))
    torch.testing.assert_close(mean_abs(x.T, dim=0), torch.tensor([2.5, 0.5]))


def test_moving_std_alternating_series() -> None:
    x = torch.tensor([0.0, 2.0] * 5)  # T = 10
    # window 2: each window is {0, 2}: mean 1, deviations +-1 -> std 1 everywhere (9 windows)
    torch.testing.assert_close(moving_window_std(x, 2), torch.ones(9))
    # window 3: {0,2,0}: mean 2/3, squared deviations 4/9 + 16/9 + 4/9 = 24/9, / 3 = 8/9;
    # {2,0,2} gives the same -> std sqrt(8/9) = 0.942809 in all 8 windows
    torch.testing.assert_close(moving_window_std(x, 3), torch.full((8,), math.sqrt(8.0 / 9.0)))
    torch.testing.assert_close(mean_window_std(x, 2), torch.tensor(1.0))


def test_moving_std_ramp_by_hand() -> None:
    x = torch.tensor([[1.0, 2.0, 4.0, 7.0]])
    # window 2: std of {a, b} is |b - a| / 2 -> 0.5, 1.0, 1.5; their mean is 1.0
    torch.testing.assert_close(moving_window_std(x, 2), torch.tensor([[0.5, 1.0, 1.5]]))
    torch.testing.assert_close(mean_window_std(x, 2), torch.tensor([1.0]))
    # window 4 (= T): mean 3.5, squared deviations 6.25 + 2.25 + 0.25 + 12.25 = 21, / 4 = 5.25
    torch.testing.assert_close(moving_window_std(x, 4), torch.tensor([[math.sqrt(5.25)]]))


def test_moving_std_constant_is_zero() -> None:
    x = torch.full((3, 40), 0.7)
    assert torch.equal(moving_window_std(x, 5), torch.zeros(3, 36))
    assert torch.equal(mean_window_std(x, 5), torch.zeros(3))


def test_moving_std_matches_naive_loop() -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 4, 50, generator=g, dtype=torch.float64).cumsum(-1)  # random walks
    for window in (2, 7, 17, 50):
        fast = moving_window_std(x, window)
        assert fast.shape == (3, 4, 51 - window)
        torch.testing.assert_close(fast, _naive_moving_std(x, window), rtol=1e-12, atol=1e-12)
    # time along dim 1: same numbers with the window axis left in place
    xt = x.transpose(1, 2)  # (3, 50, 4)
    torch.testing.assert_close(moving_window_std(xt, 7, dim=1), _naive_moving_std(x, 7).transpose(1, 2))
    torch.testing.assert_close(mean_window_std(xt, 7, dim=1), _naive_moving_std(x, 7).mean(-1))


def test_moving_std_precise_with_large_offset() -> None:
    # float32, offset 1e4: sum-of-squares formulas lose everything here (1e8 * eps32 ~ 10),
    # the per-window reduction keeps std = 1 of the alternating 0/2 pattern (even window 16:
    # 8 zeros and 8 twos, mean 1, deviations +-1; T = 1000 -> 985 windows).
    x = 1.0e4 + torch.tensor([0.0, 2.0] * 500)
    torch.testing.assert_close(moving_window_std(x, 16), torch.ones(985), rtol=0, atol=1e-3)
    # odd window 17: 9 of one value, 8 of the other, mean 1 +- 1/17, var = 1 - 1/17^2 = 288/289
    # -> std 0.998268 (the 8/9 rule of window 3 generalised)
    torch.testing.assert_close(
        moving_window_std(x, 17), torch.full((984,), math.sqrt(288.0 / 289.0)), rtol=0, atol=1e-3
    )


def test_moving_std_errors() -> None:
    x = torch.zeros(2, 5)
    with pytest.raises(ConfigError, match="5 steps.*6 steps"):
        moving_window_std(x, 6)
    for bad in (1, 0, 2.0):
        with pytest.raises(ConfigError):
            moving_window_std(x, bad)  # type: ignore[arg-type]


def test_summarize_tiny_series() -> None:
    # dt 0.25 s, window 0.5 s -> 2 steps; T = 4, the last frame of run 0 is lost (e_h saturated)
    e_h = torch.tensor([[0.0, 0.2, -0.2, 1.0], [0.1, 0.1, 0.1, 0.1]])
    e_v = torch.tensor([[0.0, 0.0, 0.0, -1.0], [0.0, 0.4, 0.0, 0.4]])
    e_d = torch.tensor([[0.5, -0.5, 0.5, 1.5], [0.0, 0.0, 0.0, 0.0]])
    lost = torch.tensor([[False, False, False, True], [False] * 4])
    s = summarize(e_h, e_v, e_d, lost, dt_s=0.25, window_s=0.5)
    assert isinstance(s, RunSummary)
    # mae_e_h: (0 + 0.2 + 0.2 + 1) / 4 = 0.35; 0.1
    torch.testing.assert_close(s.mae_e_h, torch.tensor([0.35, 0.1]))
    # mae_e_v: 1 / 4 = 0.25; (0.4 + 0.4) / 4 = 0.2
    torch.testing.assert_close(s.mae_e_v, torch.tensor([0.25, 0.2]))
    # mae_e_d: (0.5 + 0.5 + 0.5 + 1.5) / 4 = 0.75; 0
    torch.testing.assert_close(s.mae_e_d, torch.tensor([0.75, 0.0]))
    # window-2 std = |diff| / 2. e_h run 0: diffs 0.2, 0.4, 1.2 -> 0.1, 0.2, 0.6, mean 0.3;
    # run 1 constant -> 0
    torch.testing.assert_close(s.std_e_h, torch.tensor([0.3, 0.0]))
    # e_v run 0: diffs 0, 0, 1 -> 0, 0, 0.5, mean 1/6; run 1: diffs 0.4 each -> 0.2
    torch.testing.assert_close(s.std_e_v, torch.tensor([1.0 / 6.0, 0.2]))
    # e_d run 0: diffs 1, 1, 1 -> 0.5 each; run 1 -> 0
    torch.testing.assert_close(s.std_e_d, torch.tensor([0.5, 0.0]))
    # one lost frame of T = 4 -> 1/4; none -> 0
    torch.testing.assert_close(s.lost_fraction, torch.tensor([0.25, 0.0]))


def test_summarize_errors() -> None:
    z = torch.zeros(2, 4)
    lost = torch.zeros(2, 4, dtype=torch.bool)
    with pytest.raises(ConfigError, match="4 steps.*6 steps"):
        summarize(z, z, z, lost, dt_s=0.25, window_s=1.5)  # 1.5 / 0.25 = 6 > T = 4
    with pytest.raises(ConfigError):
        summarize(z, z, z, lost, dt_s=0.25, window_s=0.25)  # one step is not a window
    with pytest.raises(ValueError):
        summarize(z, z, torch.zeros(2, 5), lost, dt_s=0.25)
    with pytest.raises(ValueError):
        summarize(z, z, z, lost.float(), dt_s=0.25)


def test_summary_defaults_shapes_and_messages_by_hand() -> None:
    """The paper's 0.5 s window is the default: at dt 0.25 s that is 2 samples, and a square wave
    of period 2 samples (+1, -1, ...) has a window std of exactly 1 (a 1.5 s window: 6 samples,
    also 1), so use a ramp 0, 1, 2, ...: every 2-sample window has std 0.5 (6 samples: 1.7078)."""
    ramp = torch.arange(8, dtype=torch.float64).reshape(1, 8)
    zeros, lost = torch.zeros_like(ramp), torch.zeros(1, 8, dtype=torch.bool)
    s = summarize(ramp, zeros, zeros, lost, dt_s=0.25)
    assert float(s.std_e_h[0]) == pytest.approx(0.5)
    with pytest.raises(ValueError, match=r"^summarize expects four \(B, T\) tensors of one shape; got \(1, 8, 1\)"):
        three = ramp.unsqueeze(-1)
        summarize(three, three, three, lost.unsqueeze(-1), dt_s=0.25)
    with pytest.raises(ValueError, match="^summarize expects a bool lost mask, got torch.float64$"):
        summarize(ramp, zeros, zeros, zeros, dt_s=0.25)
    with pytest.raises(ConfigError, match=r"^dt_s must be a positive number, got -1\.0$"):
        window_steps(0.5, -1.0)
    with pytest.raises(ConfigError, match=r"^window_s=0\.1 must span at least two steps of dt_s=0\.1$"):
        window_steps(0.1, 0.1)
    with pytest.raises(ConfigError, match="^moving-window length must be an integer >= 2, got 1$"):
        moving_window_std(ramp, 1)
