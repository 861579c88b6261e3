"""Gap tests of the planner's weak-Wolfe line search (optimizer._wolfe_search), unit level.

Every search runs along d = +1 from x = 0 on a one-dimensional cost with f(0) = 0 and f'(0) = -1
(slope g.d = -1), mostly f(x) = -x + c x^2, whose values at the dyadic trial steps 1, 0.5, 2, 1.5
are exact: the accepted step, the trial count and the evaluations are hand values. The module
docstring's rules: Armijo ``f(x + a d) <= f + c1 a g.d`` (a non-finite cost fails it), curvature
``g(x + a d).d >= c2 g.d``; a step failing Armijo is the upper end nu, one passing Armijo but not
curvature the lower end mu; the next trial is (mu + nu) / 2 once nu exists, 2 a before; where the
trials run out, the last Armijo step is taken (the fallback).
"""

import torch

from stabletracker.baselines.planner import LbfgsConfig
from stabletracker.baselines.planner.optimizer import _wolfe_search, lbfgs

F64 = dict(dtype=torch.float64)


def _quadratic(c: float):
    """f(x) = -x + c x^2 and its gradient, one agent, x of shape (b, 1)."""
    def fun(x, idx):
        return -x[:, 0] + c * x[:, 0] ** 2, -1.0 + 2.0 * c * x[:, :1]
    return fun


def _search(fun, cfg: LbfgsConfig):
    """One search from x = 0 along d = 1 (f = 0, g = -1, slope -1); returns step, f, moved, evals, trials."""
    x = torch.zeros(1, 1, **F64)
    f, g = torch.zeros(1, **F64), -torch.ones(1, 1, **F64)
    d = torch.ones(1, 1, **F64)
    x_new, f_new, g_new, moved, evals, trials = _wolfe_search(fun, x, f, g, d, (g * d).sum(-1),
                                                              torch.ones(1, dtype=torch.bool), cfg)
    return x_new[0, 0].item(), f_new.item(), bool(moved), int(evals), trials


def test_a_step_exactly_at_the_armijo_bound_is_accepted() -> None:
    # c1 = 0.25, f = -x + 0.75 x^2: f(1) = -0.25 = f + c1 * 1 * slope, so "<=" accepts the unit step
    # (the curvature f'(1) = 0.5 >= 0.9 * -1 holds): one trial, one evaluation.
    assert _search(_quadratic(0.75), LbfgsConfig(armijo_c1=0.25)) == (1.0, -0.25, True, 1, 1)


def test_a_step_exactly_at_the_curvature_bound_is_accepted() -> None:
    # c2 = 0.5, f = -x + 0.25 x^2: f'(1) d = -0.5 = c2 * slope, so ">=" accepts the unit step
    # (f(1) = -0.75 passes Armijo); a strict test would double to a = 2.
    assert _search(_quadratic(0.25), LbfgsConfig(wolfe_c2=0.5)) == (1.0, -0.75, True, 1, 1)


def test_an_increase_fails_the_sufficient_decrease_test() -> None:
    # c1 = 0.25, f = -x + 1.125 x^2: f(1) = +0.125 > f, rejected (nu = 1); a = 0.5: f = -0.21875
    # <= -0.125 and f'(0.5) = 0.125 >= -0.9: accepted at the second trial.
    assert _search(_quadratic(1.125), LbfgsConfig(armijo_c1=0.25)) == (0.5, -0.21875, True, 2, 2)


def test_the_sufficient_decrease_constant_is_applied_in_the_cost_dtype() -> None:
    # Default c1 = 1e-4. f = -x + c x^2 with c = 1 - 0.99999999e-4: f(1) = -0.99999999e-4, just
    # above f + c1 * slope = -1e-4 (by 1e-12; float32 would round c1 to 0.99999997e-4 and accept).
    # So a = 1 is rejected and a = 0.5 is taken (f(0.5) = -0.25, f'(0.5) = -1e-4 >= -0.9).
    c = 1.0 - 0.99999999e-4
    step, f_new, moved, evals, trials = _search(_quadratic(c), LbfgsConfig())
    assert (step, moved, evals, trials) == (0.5, True, 2, 2)
    assert abs(f_new - (-0.5 + 0.25 * c)) < 1e-15


def test_a_step_failing_only_curvature_doubles_the_next_trial() -> None:
    # f = -x + 0.04 x^2: at a = 1 Armijo holds but f'(1) = -0.92 < -0.9 (mu = 1, no nu yet), so
    # the next trial is 2 a = 2: f'(2) = -0.84 passes, f(2) = -1.84.
    assert _search(_quadratic(0.04), LbfgsConfig()) == (2.0, -1.84, True, 2, 2)


def test_the_bracket_bisects_between_the_armijo_step_and_a_non_finite_one() -> None:
    # f = -x + 0.04 x^2 up to 1.75, non-finite beyond: a = 1 is the lower end (curvature fails),
    # a = 2 the upper end (f = inf), the third trial is (1 + 2) / 2 = 1.5: f'(1.5) = -0.88 passes.
    base = _quadratic(0.04)

    def fun(x, idx):
        f, g = base(x, idx)
        return torch.where(x[:, 0] > 1.75, torch.inf, f), g

    step, f_new, moved, evals, trials = _search(fun, LbfgsConfig())
    assert (step, moved, evals, trials) == (1.5, True, 3, 3)
    assert abs(f_new - (-1.5 + 0.04 * 2.25)) < 1e-15


def test_a_non_finite_trial_with_a_non_finite_gradient_is_only_an_upper_end() -> None:
    # f = -x + 0.5 x^2 up to 0.75, (inf, nan) beyond: a = 1 fails Armijo (the nan curvature must
    # not make it a lower end); a = 0.5: f = -0.375, f' = -0.5: accepted at the second trial.
    base = _quadratic(0.5)

    def fun(x, idx):
        f, g = base(x, idx)
        out = x[:, 0] > 0.75
        return torch.where(out, torch.inf, f), torch.where(out.unsqueeze(-1), torch.nan, g)

    assert _search(fun, LbfgsConfig()) == (0.5, -0.375, True, 2, 2)


def test_when_trials_run_out_the_last_armijo_step_is_the_fallback() -> None:
    # One trial only, f = -x + 0.04 x^2: a = 1 passes Armijo, fails curvature: taken anyway.
    assert _search(_quadratic(0.04), LbfgsConfig(max_linesearch=1)) == (1.0, -0.96, True, 1, 1)


def test_a_search_without_any_armijo_step_does_not_move() -> None:
    # Every trial costs inf: 5 trials (max_linesearch), each one evaluation, and no move; in lbfgs
    # the agent is stalled after 1 + 5 evaluations, at its start.
    def fun(x, idx):
        at_start = (x == 0).all(-1)
        return torch.where(at_start, 0.0, torch.inf).to(x.dtype), -torch.ones_like(x)

    cfg = LbfgsConfig(max_linesearch=5)
    step, f_new, moved, evals, trials = _search(fun, cfg)
    assert (step, f_new, moved, evals, trials) == (0.0, 0.0, False, 5, 5)

    res = lbfgs(fun, torch.zeros(1, 1, **F64), cfg)
    assert res.stalled.tolist() == [True] and res.converged.tolist() == [False]
    assert res.iterations.tolist() == [0] and res.x.tolist() == [[0.0]]
    assert res.evaluations == 6 and res.agent_evaluations.tolist() == [6]
