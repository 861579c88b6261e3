"""The planning baseline: MINCO algebra, the cost's gradient, the batched L-BFGS, closed loop.

Closed-loop runs: a target flying a straight line along +x at 1.5 m/s, z = 1 m (a CSV path), the
drone starting 3 m behind it (clock angle 180), d = 3 m, tol = 0.3 m. They are the slow part
(every 50 ms a batched solve), so the two height offsets run once per module, 8 s each.
"""


import numpy as np
import pytest
import torch

from stabletracker.baselines.planner import CostConfig, LbfgsConfig, PlannerConfig, PlannerPolicy
from stabletracker.baselines.planner.cost import (
    PlanProblem,
    cost_and_grad,
    cost_and_grad_autograd,
    cost_terms,
    total_cost,
    trajectory_of,
)
from stabletracker.baselines.planner.minco import (
    MincoTrajectory,
    jerk_energy,
    minco_jerk,
    poly_derivative,
    quintic_hermite,
)
from stabletracker.baselines.planner.optimizer import _compact_direction, _two_loop, _wolfe_search, lbfgs
from stabletracker.baselines.planner.policy import Plan, cold_guess, plan_problem, shifted_guess, solve
from stabletracker.baselines.planner.prediction import predict_constant_velocity
from stabletracker.errors import ConfigError
from stabletracker.evaluation.output import EvalResult
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec

F64 = dict(dtype=torch.float64)


def _random_minco(b: int = 4, m: int = 5, seed: int = 0) -> tuple[MincoTrajectory, torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    start = torch.randn(b, 3, 3, generator=g, **F64)
    end = torch.randn(b, 3, 3, generator=g, **F64)
    waypoints = 2.0 * torch.randn(b, m - 1, 3, generator=g, **F64)
    durations = 0.3 + torch.rand(b, m, generator=g, **F64)
    return minco_jerk(start, end, waypoints, durations), start, end, waypoints


# ------------------------------------------------------------------- MINCO
def test_minco_interpolates_waypoints_and_meets_boundary_conditions() -> None:
    traj, start, end, waypoints = _random_minco()
    joints = traj.durations_s.cumsum(-1)
    assert torch.allclose(traj.derivative(joints[:, :-1], 0), waypoints, atol=1e-10)
    zero, total = torch.zeros(4, 1, **F64), traj.total_duration_s.unsqueeze(-1)
    for order in range(3):
        assert torch.allclose(traj.derivative(zero, order)[:, 0], start[:, order], atol=1e-10)
        assert torch.allclose(traj.derivative(total, order)[:, 0], end[:, order], atol=1e-9)


def test_minco_is_c4_but_not_c5_at_the_joints() -> None:
    traj, *_ = _random_minco()
    c, t = traj.coeffs, traj.durations_s
    for order in range(6):
        left = poly_derivative(c[:, :-1], t[:, :-1], order)  # end of piece j
        right = poly_derivative(c[:, 1:], torch.zeros_like(t[:, 1:]), order)  # start of piece j + 1
        jump = (left - right).abs().max() / left.abs().max()
        if order <= 4:
            assert jump < 1e-10, (order, jump)
        else:  # the 5th derivative jumps: a quintic spline cannot be smoother (the check has teeth)
            assert jump > 1e-3


def test_one_piece_is_the_analytic_quintic() -> None:
    # Rest to rest over D = 2 m in T = 1.5 s: p = D (10 s^3 - 15 s^4 + 6 s^5), s = t / T, i.e.
    # c3 = 10 D / T^3 = 5.926, c4 = -15 D / T^4 = -5.926, c5 = 6 D / T^5 = 1.580 (along x).
    start = torch.zeros(1, 3, 3, **F64)
    end = torch.zeros(1, 3, 3, **F64).index_put((torch.tensor([0]), torch.tensor([0]), torch.tensor([0])),
                                               torch.tensor(2.0, **F64))
    traj = minco_jerk(start, end, torch.zeros(1, 0, 3, **F64), torch.tensor([[1.5]], **F64))
    expected = torch.tensor([0, 0, 0, 10 * 2 / 1.5**3, -15 * 2 / 1.5**4, 6 * 2 / 1.5**5], **F64)
    assert torch.allclose(traj.coeffs[0, 0, :, 0], expected, atol=1e-12)
    assert traj.coeffs[0, 0, :, 1:].abs().max() < 1e-12
    # Its jerk energy: integral of (D/T^3 (60 - 360 s + 360 s^2))^2 T ds = 720 D^2 / T^5
    # = 720 * 4 / 7.59375 = 379.26.
    assert abs(jerk_energy(traj).item() - 720 * 4 / 1.5**5) < 1e-9
    # A general one-piece MINCO is the quintic Hermite through its end states.
    _, s, e, _ = _random_minco(b=3, m=2)
    one = minco_jerk(s, e, torch.zeros(3, 0, 3, **F64), torch.tensor([[0.7], [1.0], [2.3]], **F64))
    assert torch.allclose(one.coeffs[:, 0], quintic_hermite(s, e, one.durations_s[:, 0]), atol=1e-9)


def test_jerk_energy_closed_form_matches_quadrature() -> None:
    traj, *_ = _random_minco(b=2)
    # Simpson's rule on 2001 points per piece; jerk^2 is a quartic, so Simpson is exact up to
    # round-off for any step (error term ~ 4th derivative * h^4, here h = T/2000).
    total = torch.zeros(2, **F64)
    for i in range(traj.coeffs.shape[1]):
        t = traj.durations_s[:, i : i + 1] * torch.linspace(0, 1, 2001, **F64)
        jerk = poly_derivative(traj.coeffs[:, i : i + 1].expand(2, 2001, 6, 3), t, 3)
        y = (jerk**2).sum(-1).numpy()
        h = (traj.durations_s[:, i] / 2000).numpy()
        simpson = y[:, 0] + y[:, -1] + 4 * y[:, 1:-1:2].sum(-1) + 2 * y[:, 2:-1:2].sum(-1)
        total = total + torch.as_tensor(h / 3 * simpson)
    assert torch.allclose(jerk_energy(traj), total, rtol=1e-10)


def _hermite_spline_energy(start, end, waypoints, durations, inner_va) -> torch.Tensor:
    """Jerk energy of the C2 quintic spline with interior (v, a) ``inner_va`` (B, M-1, 2, 3)."""
    states = torch.cat((waypoints.unsqueeze(2), inner_va), 2)  # (B, M-1, 3, 3): p, v, a
    nodes = torch.cat((start.unsqueeze(1), states, end.unsqueeze(1)), 1)  # (B, M+1, 3, 3)
    coeffs = quintic_hermite(nodes[:, :-1], nodes[:, 1:], durations)
    return jerk_energy(MincoTrajectory(coeffs, durations))


def test_minco_has_the_least_jerk_of_all_c2_quintic_splines_through_the_points() -> None:
    traj, start, end, waypoints = _random_minco(b=1, m=5, seed=3)
    joints = traj.durations_s.cumsum(-1)[:, :-1]
    inner_va = torch.stack([traj.derivative(joints, k) for k in (1, 2)], 2)  # MINCO's own v, a
    best = jerk_energy(traj)
    # Rebuilt from its own joint states, the Hermite spline is MINCO itself.
    assert torch.allclose(_hermite_spline_energy(start, end, waypoints, traj.durations_s, inner_va), best, rtol=1e-10)
    g = torch.Generator().manual_seed(1)
    for scale in (1e-4, 1e-2, 1.0):
        bump = scale * torch.randn(200, *inner_va.shape[1:], generator=g, **F64)
        energies = _hermite_spline_energy(start.expand(200, 3, 3), end.expand(200, 3, 3),
                                          waypoints.expand(200, -1, 3), traj.durations_s.expand(200, -1),
                                          inner_va + bump)
        # Energy is quadratic in the free derivatives with its minimum at MINCO: never lower.
        assert (energies >= best * (1 - 1e-12)).all()
        assert (energies > best).float().mean() > 0.99


# ------------------------------------------------------------------- cost
def _moving_target_problem(b: int = 3, seed: int = 0, spread: float = 1.0,
                           lateral: bool = True) -> tuple[PlanProblem, torch.Tensor]:
    """A target at 1.5 m/s along +x at z = 1 m; starts scattered (``spread`` m, m/s; along y
    too if ``lateral``) around the tracking state 3 m behind it at the planned height 2 m."""
    g = torch.Generator().manual_seed(seed)
    cfg = PlannerConfig()
    tgt_p = torch.tensor([[0.0, 0.0, 1.0]], **F64).expand(b, 3)
    tgt_v = torch.tensor([[1.5, 0.0, 0.0]], **F64).expand(b, 3)
    axes = torch.tensor([1.0, 1.0 if lateral else 0.0, 1.0], **F64)
    start = torch.stack((torch.tensor([-3.0, 0.0, 2.0], **F64) + spread * axes * torch.randn(b, 3, generator=g, **F64),
                         tgt_v + spread * axes * torch.randn(b, 3, generator=g, **F64), torch.zeros(b, 3, **F64)), 1)
    problem = plan_problem(cfg, tgt_p, tgt_v, start, torch.full((b,), 3.0, **F64))
    return problem, cold_guess(problem, cfg)


def test_cost_gradient_matches_central_differences() -> None:
    problem, x0 = _moving_target_problem()
    # Random decision variables around a straight line, with short pieces, so that every
    # penalty is active: speed > 3 m/s, acceleration > 6 m/s^2, band and height violated.
    g = torch.Generator().manual_seed(5)
    x = x0 + 0.8 * torch.randn(x0.shape, generator=g, **F64)
    x = torch.cat((x[:, :12], x[:, 12:] - 1.0), -1)
    cfg = CostConfig(nominal_duration_s=1.0)  # the overrun term active too
    terms = cost_terms(trajectory_of(x, problem, 5), problem, cfg)
    for name, value in terms._asdict().items():
        assert (value > 0).all(), name
    f, grad = cost_and_grad(x, problem, cfg, 5)
    assert torch.allclose(f, total_cost(x, problem, cfg, 5))
    h = 1e-6
    fd = torch.zeros_like(x)
    for j in range(x.shape[1]):
        e = torch.zeros_like(x).index_put((torch.arange(3), torch.tensor(j)), torch.tensor(h, **F64))
        fd[:, j] = (total_cost(x + e, problem, cfg, 5) - total_cost(x - e, problem, cfg, 5)) / (2 * h)
    rel = (grad - fd).norm(dim=-1) / grad.norm(dim=-1)
    assert (rel < 1e-5).all(), rel


@pytest.mark.parametrize(("shift", "nominal_s"), [(0.0, 3.0), (-1.0, 1.0), (1.5, 3.0), (-2.5, 3.0)])
def test_hand_written_gradient_matches_autograd(shift: float, nominal_s: float) -> None:
    # Long pieces (shift 1.5), short ones whose total ends before the last tracking sample at
    # 2.2 s (the clamped branch: shift -1, -2.5) and the tau < 0 branch of the duration map.
    problem, x0 = _moving_target_problem(b=6, seed=1)
    g = torch.Generator().manual_seed(7)
    x = x0 + 0.8 * torch.randn(x0.shape, generator=g, **F64)
    x = torch.cat((x[:, :12], x[:, 12:] + shift), -1)
    cfg = CostConfig(nominal_duration_s=nominal_s)
    f_ref, g_ref = cost_and_grad_autograd(x, problem, cfg, 5)
    f, grad = cost_and_grad(x, problem, cfg, 5)
    assert torch.allclose(f, f_ref, rtol=1e-12)
    assert ((grad - g_ref).norm(dim=-1) / g_ref.norm(dim=-1) < 1e-10).all()


def test_prediction_is_constant_velocity_over_3_s() -> None:
    pred = predict_constant_velocity(torch.tensor([[1.0, 2.0, 3.0]]), torch.tensor([[1.5, -0.5, 0.1]]))
    assert pred.shape == (1, 16, 3)  # t = 0, 0.2, ..., 3.0 s
    assert torch.allclose(pred[0, -1], torch.tensor([1.0 + 4.5, 2.0 - 1.5, 3.0 + 0.3]))


# ------------------------------------------------------------------- optimiser
def test_batched_lbfgs_solves_independent_rosenbrocks() -> None:
    # f = (a - x)^2 + 100 (y - x^2)^2 per agent, minimum 0 at (a, a^2); a = 1, -0.5, 2.
    a = torch.tensor([1.0, -0.5, 2.0], **F64)

    def fun(x, idx):
        f = (a[idx] - x[:, 0]) ** 2 + 100 * (x[:, 1] - x[:, 0] ** 2) ** 2
        gx = -2 * (a[idx] - x[:, 0]) - 400 * x[:, 0] * (x[:, 1] - x[:, 0] ** 2)
        return f, torch.stack((gx, 200 * (x[:, 1] - x[:, 0] ** 2)), -1)

    res = lbfgs(fun, torch.tensor([[-1.2, 1.0]] * 3, **F64), LbfgsConfig(grad_tol=1e-8, delta=0.0))
    assert (res.agent_evaluations >= res.iterations + 1).all()
    assert res.converged.all()
    assert torch.allclose(res.x, torch.stack((a, a**2), -1), atol=1e-6)


def _rosenbrock(a: torch.Tensor):
    def fun(x, idx):
        f = (a[idx] - x[:, 0]) ** 2 + 100 * (x[:, 1] - x[:, 0] ** 2) ** 2
        gx = -2 * (a[idx] - x[:, 0]) - 400 * x[:, 0] * (x[:, 1] - x[:, 0] ** 2)
        return f, torch.stack((gx, 200 * (x[:, 1] - x[:, 0] ** 2)), -1)
    return fun


def test_line_search_steps_satisfy_the_weak_wolfe_conditions() -> None:
    # Steepest descent on Rosenbrocks from points where the unit step overshoots (Armijo fails,
    # bisect), undershoots (curvature fails, double) or is fine, and on a quadratic
    # f = 1/2 x.diag(1, 100).x along -g, whose exact line minimum is at a* = g.g / g.A.g.
    cfg = LbfgsConfig()
    a = torch.tensor([1.0, -0.5, 2.0, 1.0], **F64)
    fun = _rosenbrock(a)
    x = torch.tensor([[-1.2, 1.0], [0.3, 0.2], [1.9, 3.5], [1.0001, 1.0]], **F64)
    f, g = fun(x, torch.arange(4))
    d = -1e-3 * g
    slope = (g * d).sum(-1)
    x_new, f_new, g_new, moved, evals, _ = _wolfe_search(fun, x, f, g, d, slope, torch.ones(4, dtype=torch.bool), cfg)
    assert moved.all() and (evals >= 1).all()
    step = ((x_new - x) * d).sum(-1) / (d * d).sum(-1)
    assert (f_new <= f + cfg.armijo_c1 * step * slope).all()
    assert ((g_new * d).sum(-1) >= cfg.wolfe_c2 * slope).all()
    assert (evals > 1).any()  # some needed more than the unit step

    diag = torch.tensor([1.0, 100.0], **F64)
    quad = lambda x, idx: (0.5 * (diag * x * x).sum(-1), diag * x)  # noqa: E731
    x = torch.tensor([[1.0, 1.0], [3.0, -0.1]], **F64)
    f, g = quad(x, None)
    for scale in (1e-4, 1.0, 10.0):  # unit step far too short, about right, far too long
        d = -scale * g
        slope = (g * d).sum(-1)
        x_new, f_new, g_new, moved, _, _ = _wolfe_search(quad, x, f, g, d, slope, torch.ones(2, dtype=torch.bool), cfg)
        step = ((x_new - x) * d).sum(-1) / (d * d).sum(-1)
        assert moved.all()
        assert (f_new <= f + cfg.armijo_c1 * step * slope).all()
        assert ((g_new * d).sum(-1) >= cfg.wolfe_c2 * slope).all()
        # Sufficient decrease bounds the step above by 2 (1 - c1) a*: the search never runs off.
        exact = (g * g).sum(-1) / (diag * g * g).sum(-1) / scale
        assert (step <= 2 * (1 - cfg.armijo_c1) * exact).all()


def test_compact_lbfgs_direction_equals_the_two_loop_recursion() -> None:
    cfg = PlannerConfig()
    problem, x0 = _moving_target_problem(b=4, spread=1.0)
    res = solve(problem, x0, cfg)
    assert ((res.history.rho > 0).sum(-1) == cfg.lbfgs.memory).all()  # a full memory
    _, g = cost_and_grad(x0, problem, cfg.cost, cfg.num_pieces)
    for kept in (16, 5, 1):  # partly empty memories too (the oldest slots are zero)
        s, y, rho = (h.clone() for h in res.history)
        s[:, : 16 - kept], y[:, : 16 - kept], rho[:, : 16 - kept] = 0.0, 0.0, 0.0
        ref = _two_loop(g, s, y, rho, 16)
        got = _compact_direction(g, s, y, rho)
        assert ((got - ref).norm(dim=-1) / ref.norm(dim=-1) < 1e-10).all(), kept


def test_replanning_from_a_converged_plan_is_warm_started() -> None:
    # Tolerances tighter than the defaults (grad 1e-4, delta 1e-4), so that both solves end at the
    # same optimum and their costs can be compared to 1e-8 (at the defaults only to ~1e-4).
    cfg = PlannerConfig(lbfgs=LbfgsConfig(grad_tol=1e-5, delta=1e-6))
    # A drone right behind the target, off in range, height and speed: the end point (on the
    # circle at the drone's bearing) does not move between the two solves, only time does.
    problem, x0 = _moving_target_problem(b=3, seed=2, spread=0.15, lateral=False)
    first = solve(problem, x0, cfg)
    assert first.converged.all()
    traj = trajectory_of(first.x, problem, cfg.num_pieces)
    tgt_p = problem.target_w[:, 0]
    tgt_v = torch.tensor([[1.5, 0.0, 0.0]], **F64).expand(3, 3)
    plan = Plan(traj, first.x, torch.zeros(3, **F64), tgt_p, tgt_v, first.history)
    # 50 ms later: the target moved 7.5 cm, the start is the plan's state at 50 ms.
    elapsed = torch.full((3,), 0.05, **F64)
    start = torch.stack([traj.derivative(elapsed.unsqueeze(-1), k)[:, 0] for k in range(3)], 1)
    later = plan_problem(cfg, tgt_p + 0.05 * tgt_v, tgt_v, start, problem.distance_m)
    cold = solve(later, cold_guess(later, cfg), cfg)
    warm = solve(later, shifted_guess(plan, elapsed, cfg.num_pieces), cfg, first.history)
    assert cold.converged.all() and warm.converged.all()
    assert (3 * warm.iterations <= cold.iterations).all(), (warm.iterations, cold.iterations)
    assert (warm.f <= cold.f * (1 + 1e-8)).all(), (warm.f, cold.f)


def test_config_rejects_nonsense() -> None:
    with pytest.raises(ConfigError, match="replan_period_s"):
        PlannerConfig(replan_period_s=0.0)
    with pytest.raises(ConfigError, match="horizon"):
        PlannerConfig(horizon_s=1.0)  # tracking samples reach 2.2 s


# ------------------------------------------------------------------- closed loop
DURATION_S = 8.0
SETTLE_S = 5.0


def _line_csv(folder) -> str:
    """t, x, y, z every 0.5 s for 40 s: x = 1.5 t, y = 0, z = 1 m (a cubic spline of a line is the line)."""
    path = folder / "line.csv"
    path.write_text("t,x,y,z\n" + "".join(f"{0.5 * i},{0.75 * i},0.0,1.0\n" for i in range(81)))
    return str(path)


@pytest.fixture(scope="module")
def line_runs(tmp_path_factory) -> dict[float, tuple[EvalResult, dict]]:
    csv = _line_csv(tmp_path_factory.mktemp("planner"))
    out = {}
    for offset in (1.0, 0.0):
        policy = PlannerPolicy(PlannerConfig(height_offset_m=offset))
        out[offset] = (evaluate(policy, [RunSpec(csv, 1.5, 3.0, 180.0, DURATION_S)]), policy.stats())
    return out


@pytest.mark.parametrize("offset", [1.0, 0.0])
def test_keeps_a_constant_velocity_target_inside_the_band(line_runs, offset: float) -> None:
    res, stats = line_runs[offset]
    k = round(SETTLE_S / res.dt_s)
    rel = res.target_pos_w[0, k:] - res.drone_pos_w[0, k:]
    horizontal_m = np.linalg.norm(rel[:, :2], axis=-1)
    # Band [d - tol, d + tol] = [2.7, 3.3] m plus a 0.05 m margin: the band is a soft penalty on
    # the plan, and the SO(3) loop tracks the plan with a small lag (a few cm at 1.5 m/s).
    assert horizontal_m.min() > 3.0 - 0.3 - 0.05 and horizontal_m.max() < 3.0 + 0.3 + 0.05
    assert not res.lost.any()
    # 8 s at 30 ms control steps, replans due every 50 ms: 267 steps, 160 replans (20 Hz).
    assert stats["replans"] == 160 and stats["solves"] == 160
    assert stats["failures"] == {"not_converged": 0, "non_finite": 0}
    (run,) = stats["per_run"]  # one run: its own figures are the batch's
    assert run["iterations_max"] == stats["iterations"]["max"] and run["not_converged"] == 0
    assert run["non_finite"] == 0 and run["evaluations_median"] >= run["iterations_median"] + 1
    assert 0 < run["latency_ms"]["median"] <= stats["latency_ms"]["max"]


@pytest.mark.parametrize("offset", [1.0, 0.0])
def test_flies_at_the_planned_height_above_the_target(line_runs, offset: float) -> None:
    res, _ = line_runs[offset]
    k = round(SETTLE_S / res.dt_s)
    height_m = (res.drone_pos_w[0, k:, 2] - res.target_pos_w[0, k:, 2]).mean()
    # The height term is flat inside +-0.3 m, but the plan's end state sits exactly at the offset.
    assert abs(height_m - offset) < 0.1
    if offset == 1.0:
        # 1 m above at 3 m: the target is atan(1/3) = 18.4 deg below the camera axis of a level
        # drone: e_V = tan(18.4 deg) / tan(vfov/2) = (1/3) / (240/320) = 0.44 (hfov 90 deg).
        assert abs(res.e_v[0, k:].mean() - 0.444) < 0.05
    else:
        assert abs(res.e_v[0, k:].mean()) < 0.05
