"""Gap tests of the planner's batched L-BFGS driver (optimizer.lbfgs) and its search directions.

Hand-traced runs on quadratics f = c0 + k/2 |x|^2 (exact in binary at the points they visit), and
a few scripted costs (the optimiser only sees the values and gradients at the points it asks for)
for the bookkeeping of curvature pairs: the counts, flags, dtypes and stopping rules of
:class:`LbfgsResult` are hand values. Unit level, well under a second each.
"""

import time

import torch

from stabletracker.baselines.planner import LbfgsConfig
from stabletracker.baselines.planner.optimizer import History, _compact_direction, _two_loop, lbfgs

F64 = dict(dtype=torch.float64)


def _bowl(k: float = 1.0, c0: float = 0.0):
    """f = c0 + k/2 |x|^2, gradient k x, for every agent."""
    def fun(x, idx):
        return c0 + 0.5 * k * (x * x).sum(-1), k * x
    return fun


def _timed(fun, x0, cfg, history=None):
    tic = time.perf_counter()
    res = lbfgs(fun, x0, cfg, history)
    return res, time.perf_counter() - tic


# ------------------------------------------------------------------- one iteration, counted
def test_one_iteration_from_three_starts_counts_and_flags() -> None:
    # f = |x|^2 / 2 from (3, 4), (0.3, 0.4) and the minimum (0, 0), one iteration at most.
    # No history: d = -g / max(|g|, 1), a unit-length step for |g| = 5 -> (2.4, 3.2), the whole
    # gradient for |g| = 0.5 -> (0, 0) (converged); the third agent is converged at the start.
    x0 = torch.tensor([[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]], **F64)
    res, wall_s = _timed(_bowl(), x0, LbfgsConfig(max_iterations=1))
    assert torch.allclose(res.x, torch.tensor([[2.4, 3.2], [0.0, 0.0], [0.0, 0.0]], **F64), atol=1e-15)
    assert torch.allclose(res.f, torch.tensor([8.0, 0.0, 0.0], **F64), atol=1e-14)
    assert res.iterations.dtype == torch.long and res.iterations.tolist() == [1, 1, 0]
    assert res.converged.dtype == torch.bool and res.converged.tolist() == [False, True, True]
    assert res.stalled.dtype == torch.bool and res.stalled.tolist() == [False, False, False]
    # The start (one batched evaluation) and one accepted unit step (one more).
    assert res.evaluations == 2
    assert res.agent_evaluations.dtype == torch.long and res.agent_evaluations.tolist() == [2, 2, 1]
    # Wall time from the call until each agent stopped: float64, within the call's own duration.
    assert res.finished_s.dtype == torch.float64 and res.finished_s.shape == (3,)
    assert ((res.finished_s >= 0) & (res.finished_s <= wall_s)).all(), (res.finished_s, wall_s)


# ------------------------------------------------------------------- stopping rules
def test_gradient_tolerance_is_inclusive_and_per_agent() -> None:
    # f = x^2 / 2 from 2, 4 and 1 with grad_tol = 1. From 2: d = -1 -> x = 1, |g| = 1 <= 1: converged
    # after 1 iteration. From 4: x = 3, then the pair (s, y) = (-1, -1) gives H = 1, d = -3 -> 0:
    # 2 iterations. From 1: |g| = 1 at the start, converged with 0 iterations. Evaluations: the
    # start, then one trial per iteration (1 + 1 + 1).
    x0 = torch.tensor([[2.0], [4.0], [1.0]], **F64)
    res = lbfgs(_bowl(), x0, LbfgsConfig(grad_tol=1.0))
    assert res.x.tolist() == [[1.0], [0.0], [1.0]]
    assert res.iterations.tolist() == [1, 2, 0]
    assert res.converged.tolist() == [True, True, True]
    assert res.evaluations == 3 and res.agent_evaluations.tolist() == [2, 3, 1]


def _decrease_run(c0: float, delta: float, max_iterations: int = 1000):
    """f = c0 + x^2/2 from x = 2 with the gradient test off (grad_tol < 0): x = 1, then 0, then 0 ...
    f_k = c0 + 2, c0 + 0.5, c0, c0, ...; iteration k >= past = 3 tests (f_{k-3} - f_k) / max(1, |f_k|) < delta."""
    res = lbfgs(_bowl(c0=c0), torch.tensor([[2.0]], **F64),
                LbfgsConfig(grad_tol=-1.0, delta=delta, past=3, max_iterations=max_iterations))
    assert res.x.tolist() == [[0.0]] and res.stalled.tolist() == [False]
    return int(res.iterations[0]), bool(res.converged[0])


def test_relative_decrease_test_over_the_last_past_iterations() -> None:
    # c0 = 1000: the decreases at iterations 3, 4, 5 are 2/1000, 0.5/1000 and 0 (relative to |f|).
    assert _decrease_run(1000.0, 3e-3) == (3, True)  # 0.002 < 0.003 at the first iteration tested
    assert _decrease_run(1000.0, 1e-3) == (4, True)  # 0.002 >= 0.001, then 0.0005 < 0.001
    # c0 = 0: |f| < 1, so the decrease is absolute: 2, 0.5, 0 at iterations 3, 4, 5.
    assert _decrease_run(0.0, 0.3) == (5, True)
    # delta = 0 switches the test off ("below delta"): a zero decrease does not stop the run.
    assert _decrease_run(0.0, 0.0, max_iterations=8) == (8, False)


def test_zero_iteration_and_zero_trial_caps() -> None:
    x0 = torch.tensor([[3.0, 4.0]], **F64)
    # max_iterations = 0: the start is evaluated, nothing else; the agent is still active at the end.
    res, wall_s = _timed(_bowl(), x0, LbfgsConfig(max_iterations=0))
    assert torch.equal(res.x, x0) and res.iterations.tolist() == [0] and res.evaluations == 1
    assert res.converged.tolist() == [False] and res.stalled.tolist() == [False]
    assert 0 <= float(res.finished_s[0]) <= wall_s
    # max_linesearch = 0: no trial step at all, so the agent stalls at its start.
    res = lbfgs(_bowl(), x0, LbfgsConfig(max_linesearch=0))
    assert torch.equal(res.x, x0) and res.iterations.tolist() == [0]
    assert res.stalled.tolist() == [True] and res.converged.tolist() == [False]
    assert res.evaluations == 1 and res.agent_evaluations.tolist() == [1]


def test_an_empty_batch_returns_an_empty_result() -> None:
    res = lbfgs(_bowl(), torch.zeros(0, 2, **F64))
    assert res.x.shape == (0, 2) and res.iterations.shape == (0,) and res.evaluations == 1
    assert res.history.rho.shape == (0, 16)


def test_agents_with_a_non_finite_start_are_left_alone_and_do_not_disturb_the_others() -> None:
    # Agent 1 costs inf everywhere, agent 2 has a nan gradient at its start: neither is optimised
    # (0 iterations, one evaluation, not stalled). Agent 0 (f = |x|^2 / 2 from (3, 4)) runs as if
    # alone: a unit step to (2.4, 3.2), then the L-BFGS step (H = I from the pair) to the minimum.
    def fun(x, idx):
        f, g = _bowl()(x, idx)
        f = torch.where(idx == 1, torch.inf, f)
        g = torch.where((idx == 2).unsqueeze(-1), torch.nan, g)
        return f, g

    x0 = torch.tensor([[3.0, 4.0], [1.0, 1.0], [2.0, -1.0]], **F64)
    res = lbfgs(fun, x0, LbfgsConfig())
    alone = lbfgs(_bowl(), x0[:1], LbfgsConfig())
    assert alone.iterations.tolist() == [2] and alone.x.abs().max() < 1e-15
    assert torch.equal(res.x[0], alone.x[0]) and res.iterations[0] == alone.iterations[0]
    assert torch.equal(res.x[1:], x0[1:])
    assert res.iterations.tolist() == [2, 0, 0]
    assert res.converged.tolist() == [True, False, False] and res.stalled.tolist() == [False, False, False]
    assert res.agent_evaluations.tolist() == [3, 1, 1]


# ------------------------------------------------------------------- curvature pairs
def test_each_agent_keeps_its_pair_by_its_own_curvature_scale() -> None:
    # f = k/2 |x|^2 with k = 1 and 1e8, both from (0, 2), one iteration: s = (0, -1), y = k s, so
    # s.y = 1 and 1e8, |y|^2 = 1 and 1e16: both pairs pass s.y > 1e-12 |y|^2 and rho = 1 / s.y.
    k = torch.tensor([1.0, 1e8], **F64)

    def fun(x, idx):
        return 0.5 * k[idx] * (x * x).sum(-1), k[idx].unsqueeze(-1) * x

    res = lbfgs(fun, torch.tensor([[0.0, 2.0], [0.0, 2.0]], **F64), LbfgsConfig(max_iterations=1))
    assert res.x.tolist() == [[0.0, 1.0], [0.0, 1.0]]
    assert torch.allclose(res.history.rho[:, -1], torch.tensor([1.0, 1e-8], **F64), rtol=1e-15)
    assert (res.history.rho[:, :-1] == 0).all()


def _scripted(start_g: torch.Tensor, trial_f: torch.Tensor, trial_dg: torch.Tensor):
    """At x = 0: f = 0, g = start_g[idx]; anywhere else: f = trial_f[idx], g = start_g[idx] + trial_dg[idx]."""
    def fun(x, idx):
        at_start = (x == 0).all(-1)
        f = torch.where(at_start, 0.0, trial_f[idx])
        g = start_g[idx] + torch.where(at_start.unsqueeze(-1), 0.0, trial_dg[idx])
        return f, g
    return fun


def test_pairs_with_too_little_or_negative_curvature_are_skipped() -> None:
    # One trial each (max_linesearch = 1), one iteration, from x = 0; |g| <= 1, so d = -g (grad_tol = 0:
    # the tiny start gradients are not "converged").
    # Agent 0: s = (1e-12, 0), y = (0.5, 0): s.y = 5e-13 > 1e-12 |y|^2 = 2.5e-13, kept (rho = 2e12).
    # Agent 1: s = (1e-13, 0), y = (1, -3): s.y = 1e-13 <= 1e-12 * 10, skipped.
    # Agent 2: s = (1, 0) (g = (-1, 0)), y = (-2, 0): the trial passes Armijo but not curvature
    # (the fallback step, taken), and s.y = -2 < 0: skipped.
    start_g = torch.tensor([[-1e-12, 0.0], [-1e-13, 0.0], [-1.0, 0.0]], **F64)
    trial_dg = torch.tensor([[0.5, 0.0], [1.0, -3.0], [-2.0, 0.0]], **F64)
    fun = _scripted(start_g, torch.tensor([-1.0, -1.0, -2.0], **F64), trial_dg)
    res = lbfgs(fun, torch.zeros(3, 2, **F64), LbfgsConfig(grad_tol=0.0, max_iterations=1, max_linesearch=1))
    assert torch.equal(res.x, -start_g)  # every agent moved by its full first step
    assert res.iterations.tolist() == [1, 1, 1] and res.stalled.tolist() == [False, False, False]
    rho = res.history.rho
    assert abs(rho[0, -1].item() - 2e12) < 1e-3 * 2e12
    assert rho[1].abs().max() == 0 and rho[2].abs().max() == 0
    assert (res.history.s[1:] == 0).all() and (res.history.y[1:] == 0).all()


def _one_pair_history(s: float, y: float) -> History:
    """A memory of 16 (1-D) holding one pair in its newest slot."""
    z = torch.zeros(1, 16, 1, **F64)
    rho = torch.zeros(1, 16, **F64)
    return History(z.index_fill(1, torch.tensor([15]), s), z.index_fill(1, torch.tensor([15]), y),
                   rho.index_fill(1, torch.tensor([15]), 1.0 / (s * y)))


def test_a_seeded_pair_keeps_shaping_the_steps_after_a_skipped_one() -> None:
    # 1-D, seeded pair (s, y) = (1, 4): H = s / y = 0.25. From x = 0 (g = -1): d = 0.25; the trial at
    # 0.25 (f = -1, g = -3) fails curvature: the fallback step, pair (0.25, -2) skipped. Second step
    # d = -H g = 0.75 from the seeded pair still (not the history-free -g / |g| = 1): to x = 1.0.
    def fun(x, idx):
        at0, at_quarter = x[:, 0] == 0, x[:, 0] == 0.25
        f = torch.where(at0, 0.0, torch.where(at_quarter, -1.0, -2.0)).to(x.dtype)
        g = torch.where(at0, -1.0, torch.where(at_quarter, -3.0, 0.0)).to(x.dtype).unsqueeze(-1)
        return f, g

    seed = _one_pair_history(1.0, 4.0)
    res = lbfgs(fun, torch.zeros(1, 1, **F64), LbfgsConfig(max_iterations=2, max_linesearch=1), seed)
    assert res.x.tolist() == [[1.0]] and res.iterations.tolist() == [2]
    # The history: the seed, then only the second step's pair (s, y) = (0.75, 3).
    assert res.history.s[0, -2:, 0].tolist() == [1.0, 0.75] and res.history.y[0, -2:, 0].tolist() == [4.0, 3.0]
    assert res.history.rho[0, :-2].abs().max() == 0


def test_a_kept_pair_shapes_the_next_step() -> None:
    # Seeded pair (1, 4); the first step (d = 0.25) lands on f = -1, g = 0.5: pair (0.25, 1.5) kept.
    # In 1-D the L-BFGS matrix is then s / y = 1/6, so the second step is -g/6 = -1/12, to 1/6.
    def fun(x, idx):
        at0, at_quarter = x[:, 0] == 0, x[:, 0] == 0.25
        f = torch.where(at0, 0.0, torch.where(at_quarter, -1.0, -2.0)).to(x.dtype)
        g = torch.where(at0, -1.0, torch.where(at_quarter, 0.5, 0.0)).to(x.dtype).unsqueeze(-1)
        return f, g

    res = lbfgs(fun, torch.zeros(1, 1, **F64), LbfgsConfig(max_iterations=2), _one_pair_history(1.0, 4.0))
    assert abs(res.x[0, 0].item() - 1.0 / 6.0) < 1e-15 and res.iterations.tolist() == [2]


# ------------------------------------------------------------------- directions
def _dense_direction(g: torch.Tensor, pairs: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
    """-H g with H the L-BFGS matrix built densely: H0 = (s.y / y.y of the newest pair) I, then
    H <- (I - rho s y^T) H (I - rho y s^T) + rho s s^T for the pairs oldest first; without pairs
    -g / max(|g|, 1)."""
    if not pairs:
        return -g / max(float(g.norm()), 1.0)
    s_new, y_new = pairs[-1]
    eye = torch.eye(g.shape[0], **F64)
    h = float(s_new @ y_new) / float(y_new @ y_new) * eye
    for s, y in pairs:
        rho = 1.0 / float(s @ y)
        v = eye - rho * torch.outer(y, s)
        h = v.T @ h @ v + rho * torch.outer(s, s)
    return -h @ g


def test_both_direction_formulas_equal_the_dense_lbfgs_matrix() -> None:
    # n = 3, memory 4. Agent 0: three pairs y = A s (A SPD) in the newest slots, the newest |y| < 1;
    # agent 1: no pairs and |g| = 1.5 (scaled by its own norm, not the batch's); agent 2: four pairs.
    gen = torch.Generator().manual_seed(4)
    a = torch.tensor([[2.0, 0.3, 0.0], [0.3, 1.0, 0.2], [0.0, 0.2, 0.5]], **F64)
    s = torch.zeros(3, 4, 3, **F64)
    s[0, 1:] = torch.randn(3, 3, generator=gen, **F64)
    s[0, 3] *= 0.1 / s[0, 3].norm()  # newest s short: |y| = |A s| < 1
    s[2] = torch.randn(4, 3, generator=gen, **F64)
    y = s @ a  # A symmetric: y_i = A s_i
    rho = torch.where(s.abs().sum(-1) > 0, 1.0 / (s * y).sum(-1).where(s.abs().sum(-1) > 0, 1.0), 0.0)
    g = torch.randn(3, 3, generator=gen, **F64)
    g[1] *= 1.5 / g[1].norm()
    g[2] *= 0.5 / g[2].norm()
    assert float(y[0, 3].norm()) < 1.0
    expected = torch.stack([_dense_direction(g[0], [(s[0, i], y[0, i]) for i in (1, 2, 3)]),
                            _dense_direction(g[1], []),
                            _dense_direction(g[2], [(s[2, i], y[2, i]) for i in range(4)])])
    assert torch.allclose(expected[1], -g[1] / 1.5, atol=1e-15)
    compact = _compact_direction(g, s, y, rho)
    assert ((compact - expected).norm(dim=-1) / expected.norm(dim=-1) < 1e-12).all()
    full = _two_loop(g, s, y, rho, 4)
    assert ((full - expected).norm(dim=-1) / expected.norm(dim=-1) < 1e-12).all()
    # Only the newest 3 slots can hold pairs for agents 0 and 1: the recursion skips the oldest.
    part = _two_loop(g[:2], s[:2], y[:2], rho[:2], 3)
    assert ((part - expected[:2]).norm(dim=-1) / expected[:2].norm(dim=-1) < 1e-12).all()


# ------------------------------------------------------------------- restart from -g
def test_a_slope_that_rounds_to_zero_restarts_along_the_scaled_gradient() -> None:
    # Agent 0 has a gradient of 1e-170 (its square underflows) and a seeded pair giving H = 0.25 I:
    # the L-BFGS slope g.d = -0.25e-340 rounds to 0, "not a descent direction", so the step is the
    # restart -g / max(|g|, 1) = -g: exactly to the minimum. Agent 1 (from (3, 4), |g| = 5, no
    # pairs) takes its unit step to (2.4, 3.2) and must not change agent 0's restart scale.
    s = torch.zeros(2, 16, 2, **F64)
    y = torch.zeros(2, 16, 2, **F64)
    rho = torch.zeros(2, 16, **F64)
    s[0, -1, 0], y[0, -1, 0], rho[0, -1] = 1.0, 4.0, 0.25
    x0 = torch.tensor([[1e-170, 0.0], [3.0, 4.0]], **F64)
    res = lbfgs(_bowl(), x0, LbfgsConfig(grad_tol=0.0, max_iterations=1), History(s, y, rho))
    assert res.x[0].tolist() == [0.0, 0.0] and res.converged.tolist() == [True, False]
    assert torch.allclose(res.x[1], torch.tensor([2.4, 3.2], **F64), atol=1e-15)


def test_a_nan_direction_restarts_along_the_unit_length_gradient() -> None:
    # A seeded pair s = (1e300, 0), y = (1e-10, 0) (s.y = 1e290 > 0, rho = 1e-290) whose scaling
    # s.y / y.y overflows: the compact direction is nan, so the step restarts from -g / max(|g|, 1):
    # from (3, 4) on |x|^2 / 2 that is the unit step to (2.4, 3.2), accepted at the first trial.
    z = torch.zeros(1, 16, 2, **F64)
    s, y, rho = z.clone(), z.clone(), torch.zeros(1, 16, **F64)
    s[0, -1, 0], y[0, -1, 0], rho[0, -1] = 1e300, 1e-10, 1e-290
    res = lbfgs(_bowl(), torch.tensor([[3.0, 4.0]], **F64), LbfgsConfig(max_iterations=1), History(s, y, rho))
    assert torch.allclose(res.x, torch.tensor([[2.4, 3.2]], **F64), atol=1e-15)
    assert res.agent_evaluations.tolist() == [2]
