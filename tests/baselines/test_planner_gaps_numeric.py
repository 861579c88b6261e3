"""Gap tests of the planner's numeric helpers: the duration map, the falling factorials of MINCO's
matrix and derivative bases, and the constant-velocity prediction. Unit level, no solve, no flight.

The existing tests only met durations below 1 s (a cold guess is 0.6 s per piece), so the
T >= 1 branch of :func:`duration_to_tau` was never checked; ``_falling`` was only reached through
two ``lru_cache``-d tables, which a process that has filled them once never recomputes.
"""

import math

import pytest
import torch

from stabletracker.baselines.planner.cost import duration_to_tau, pack, tau_to_duration, unpack
from stabletracker.baselines.planner.minco import _falling, minco_jerk
from stabletracker.baselines.planner.prediction import predict_constant_velocity

F64 = dict(dtype=torch.float64)


# ------------------------------------------------------------------- duration map
# T = (tau/2 + 1) tau + 1 for tau > 0 has the inverse tau = sqrt(2T - 1) - 1 (T >= 1);
# T = 1 / ((tau/2 - 1) tau + 1) for tau <= 0 has tau = 1 - sqrt(2/T - 1) (T <= 1).
DURATIONS_AND_TAUS = [
    (0.5, 1.0 - math.sqrt(3.0)),  # -0.7321
    (0.8, 1.0 - math.sqrt(1.5)),  # -0.2247: 2/T - 1 = 1.5 lies between 1 and 2
    (1.0, 0.0),
    (1.2, math.sqrt(1.4) - 1.0),  # 0.1832: 2T - 1 = 1.4 lies between 1 and 2
    (1.5, math.sqrt(2.0) - 1.0),  # 0.4142
    (3.0, math.sqrt(5.0) - 1.0),  # 1.2361
]


@pytest.mark.parametrize(("duration_s", "tau"), DURATIONS_AND_TAUS)
def test_duration_to_tau_is_the_closed_form_inverse_on_both_branches(duration_s: float, tau: float) -> None:
    got = duration_to_tau(torch.tensor([duration_s], **F64))
    assert abs(got.item() - tau) < 1e-12, (duration_s, got.item(), tau)
    # ... and tau_to_duration maps it back.
    assert abs(tau_to_duration(got).item() - duration_s) < 1e-12


def test_pack_and_unpack_round_trip_durations_above_and_below_one_second() -> None:
    # Two agents, M = 3 pieces: durations 0.5, 1.2, 3.0 s and 0.8, 1.0, 1.5 s.
    waypoints = torch.arange(12, **F64).view(2, 2, 3)
    durations = torch.tensor([[0.5, 1.2, 3.0], [0.8, 1.0, 1.5]], **F64)
    x = pack(waypoints, durations)
    assert x.shape == (2, 4 * 3 - 3)
    tau_of = dict(DURATIONS_AND_TAUS)
    expected_tau = torch.tensor([[tau_of[d] for d in row] for row in durations.tolist()], **F64)
    assert torch.allclose(x[:, 6:], expected_tau, atol=1e-12)
    back_wp, back_dur = unpack(x, 3)
    assert torch.equal(back_wp, waypoints)
    assert torch.allclose(back_dur, durations, atol=1e-12)


# ------------------------------------------------------------------- falling factorials
def test_falling_factorial_table() -> None:
    """k! / (k - d)!, the factor of t^(k-d) in the d-th derivative of t^k, and 0 when d > k."""
    table = {(5, 0): 1.0, (5, 1): 5.0, (5, 2): 20.0, (5, 3): 60.0, (5, 4): 120.0, (5, 5): 120.0,
             (4, 2): 12.0, (3, 3): 6.0, (2, 1): 2.0, (1, 1): 1.0, (0, 0): 1.0,
             (2, 3): 0.0, (0, 1): 0.0, (4, 5): 0.0}
    for (k, d), value in table.items():
        got = _falling(k, d)
        assert isinstance(got, float) and got == value, (k, d, got, value)


# ------------------------------------------------------------------- non-finite input
def test_a_nan_time_or_duration_gives_a_nan_state_not_an_exception() -> None:
    # derivative() clamps times to [0, total]; a nan time (or a nan duration, hence nan piece
    # ends) has no piece, and must come out as a nan state of that agent only: the line search
    # relies on a non-finite cost, not an exception, for a bad trial.
    start = torch.zeros(2, 3, 3, **F64)
    end = torch.ones(2, 3, 3, **F64)
    traj = minco_jerk(start, end, torch.zeros(2, 1, 3, **F64), torch.tensor([[1.0, 1.0], [1.0, float("nan")]], **F64))
    times = torch.tensor([[float("nan"), 0.5], [0.5, 1.5]], **F64)
    pos = traj.derivative(times, 0)
    assert pos.shape == (2, 2, 3)
    assert pos[0, 0].isnan().all() and pos[0, 1].isfinite().all() and pos[1].isnan().all()


# ------------------------------------------------------------------- prediction
def test_prediction_times_are_exact_multiples_of_dt_in_float64() -> None:
    # A float64 prediction is k * dt_s * v in float64 (the planner works in float64): at 1 m/s
    # along x the k-th sample is exactly the float64 product k * 0.2, not a float32 time.
    pos = torch.zeros(1, 3, **F64)
    vel = torch.tensor([[1.0, 0.0, 0.0]], **F64)
    pred = predict_constant_velocity(pos, vel)
    assert pred.dtype == torch.float64 and pred.shape == (1, 16, 3)
    expected = torch.arange(16, **F64) * 0.2
    assert (pred[0, :, 0] - expected).abs().max() < 1e-15, (pred[0, :, 0] - expected).abs().max()
    assert pred[0, 3, 0].item() == 3 * 0.2  # 0.6000000000000001, where float32 gives 0.6000000238
    # A float32 prediction stays float32.
    assert predict_constant_velocity(pos.float(), vel.float()).dtype == torch.float32
