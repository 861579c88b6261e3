"""The planning baseline's policy layer (baselines/planner/policy.py) piece by piece, by hand values:
its config checks, the planning problem's end state, the cold and shifted guesses, the replan
schedule, the warm/cold start and the failure fallback of a replan, the yaw-rate limit of the
control step, and the statistics. A few control steps at most, no line flight, so that each
mutant of the module is judged in about a second (the closed-loop line runs in test_planner.py
stay the check of the whole)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch

import stabletracker.baselines.planner.policy as policy_module
from stabletracker.baselines.planner import CostConfig, PlannerConfig, PlannerPolicy
from stabletracker.baselines.planner.cost import cost_and_grad, trajectory_of, unpack
from stabletracker.baselines.planner.optimizer import History, LbfgsConfig, LbfgsResult
from stabletracker.baselines.planner.policy import (
    Plan,
    _select,
    _wrap,
    cold_guess,
    plan_problem,
    shifted_guess,
    solve,
)
from stabletracker.baselines.planner.prediction import predict_constant_velocity
from stabletracker.baselines.so3 import so3_ctbr
from stabletracker.dynamics.rotations import yaw_of
from stabletracker.errors import ConfigError
from stabletracker.targets import load_csv_path
from stabletracker.task import TaskConfig, TrackingTask

F64 = dict(dtype=torch.float64)


# ------------------------------------------------------------------- config
@pytest.mark.parametrize("name", ["replan_period_s", "horizon_s", "prediction_dt_s", "max_yaw_rate_radps",
                                  "max_plan_deviation_m"])  # fmt: skip
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_each_period_rate_and_limit_must_be_positive_and_finite(name: str, value: float) -> None:
    with pytest.raises(ConfigError) as err:
        PlannerConfig(**{name: value})
    assert str(err.value) == f"planner {name} must be > 0 and finite, got {value}"


def test_pieces_height_and_tracking_samples_are_checked() -> None:
    with pytest.raises(ConfigError) as err:
        PlannerConfig(num_pieces=0)
    assert str(err.value) == "planner num_pieces must be >= 1, got 0"
    assert PlannerConfig(num_pieces=1).num_pieces == 1
    for bad in (math.nan, math.inf):
        with pytest.raises(ConfigError) as err:
            PlannerConfig(height_offset_m=bad)
        assert str(err.value) == f"planner height_offset_m must be finite, got {bad}"
    assert PlannerConfig(height_offset_m=-2.0).height_offset_m == -2.0  # below the target is allowed
    # 16 samples 0.2 s apart end at 3.0 s: exactly the horizon, allowed; a 17th is beyond it.
    assert PlannerConfig(cost=CostConfig(tracking_samples=16)).horizon_s == 3.0
    with pytest.raises(ConfigError) as err:
        PlannerConfig(cost=CostConfig(tracking_samples=17))
    assert str(err.value) == "planner tracking samples reach beyond the prediction horizon"
    assert PlannerConfig(horizon_s=2.2).horizon_s == 2.2  # the default 12 samples reach 2.2 s
    # The cost reads prediction k at k * tracking_dt_s: another prediction step would compare the
    # plan with the target at the wrong times (it was accepted, and planned wrong, before).
    with pytest.raises(ConfigError) as err:
        PlannerConfig(prediction_dt_s=0.1)
    assert str(err.value) == ("planner prediction_dt_s must equal cost.tracking_dt_s (the cost reads prediction k "
                              "at k * tracking_dt_s), got 0.1 and 0.2")  # fmt: skip
    assert PlannerConfig(prediction_dt_s=0.1, cost=CostConfig(tracking_dt_s=0.1)).prediction_dt_s == 0.1


def test_select_and_wrap() -> None:
    new, old = torch.ones(3, 2, 2), torch.zeros(3, 2, 2)
    got = _select(torch.tensor([True, False, True]), new, old)
    assert got[:, 0, 0].tolist() == [1.0, 0.0, 1.0] and torch.equal(got[0], new[0]) and torch.equal(got[1], old[1])
    angles = torch.tensor([0.5, 1.5 * math.pi, -1.5 * math.pi, 2 * math.pi + 0.25], **F64)
    assert _wrap(angles).tolist() == pytest.approx([0.5, -0.5 * math.pi, 0.5 * math.pi, 0.25])


# ------------------------------------------------------------------- the planning problem
def test_the_end_lies_on_the_circle_at_the_starts_bearing_at_the_planned_height() -> None:
    cfg = PlannerConfig(height_offset_m=1.0)
    tgt_p = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [0.0, 0.0, 1.0]], **F64)
    tgt_v = torch.tensor([[1.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], **F64)
    start = torch.zeros(4, 3, 3, **F64)
    start[0, 0] = torch.tensor([-3.0, 0.0, 2.0])  # 3 m behind: the end is 3 m behind the last prediction
    start[1, 0] = torch.tensor([0.0, 0.0, 5.0])  # right above: behind the target's velocity
    start[2, 0] = torch.tensor([2.0, 0.0, 4.0])  # right above a target at rest: the (1, 1) bearing
    start[3, 0] = torch.tensor([0.0, 0.5, 1.0])  # 0.5 m off: its bearing, at d
    start[:, 1] = torch.tensor([0.3, -0.2, 0.1])
    d = torch.tensor([3.0, 3.0, 2.0, 3.0], **F64)
    problem = plan_problem(cfg, tgt_p, tgt_v, start, d)
    r = 2.0 / math.sqrt(2.0)
    want_end = [[4.5 - 3.0, 0.0, 2.0], [0.0, 1.5 - 3.0, 2.0], [2.0 + r, r, 2.0], [0.0, 3.0, 2.0]]
    assert problem.end_pva[:, 0].tolist() == [pytest.approx(w) for w in want_end]
    assert torch.equal(problem.end_pva[:, 1], tgt_v) and not problem.end_pva[:, 2].any()
    assert torch.equal(problem.start_pva, start) and torch.equal(problem.distance_m, d)
    pred = predict_constant_velocity(tgt_p, tgt_v, 3.0, 0.2)
    assert pred.shape == (4, 16, 3) and torch.equal(problem.target_w, pred)
    assert problem.target_w[0, 5].tolist() == pytest.approx([1.5, 0.0, 1.0])  # 1.5 m/s for 1 s
    assert torch.equal(problem.focus_z_m, pred[..., 2] + 1.0)
    # The configured prediction step: 0.1 s gives 31 predictions over the 3 s
    fine = plan_problem(PlannerConfig(prediction_dt_s=0.1, cost=CostConfig(tracking_dt_s=0.1)), tgt_p, tgt_v, start, d)
    assert fine.target_w.shape == (4, 31, 3) and fine.target_w[0, 10].tolist() == pytest.approx([1.5, 0.0, 1.0])


def test_the_cold_guess_is_a_straight_line_in_equal_times() -> None:
    cfg = PlannerConfig()
    start = torch.zeros(1, 3, 3, **F64)
    start[0, 0] = torch.tensor([1.0, 1.0, 1.0])
    end = torch.zeros(1, 3, 3, **F64)
    end[0, 0] = torch.tensor([6.0, 11.0, -4.0])
    problem = policy_module.PlanProblem(start, end, torch.zeros(1, 16, 3, **F64), torch.zeros(1, 16, **F64),
                                        torch.ones(1, **F64))  # fmt: skip
    waypoints, durations = unpack(cold_guess(problem, cfg), cfg.num_pieces)
    want = torch.tensor([[1.0 + i, 1.0 + 2.0 * i, 1.0 - i] for i in (1.0, 2.0, 3.0, 4.0)], **F64)
    assert waypoints.dtype == torch.float64 and (waypoints[0] - want).abs().max() < 1e-12  # float64 fractions
    assert durations[0].tolist() == pytest.approx([0.6] * 5)


def _line_plan(cfg: PlannerConfig) -> tuple[Plan, policy_module.PlanProblem]:
    tgt_p = torch.tensor([[0.0, 0.0, 1.0]], **F64)
    tgt_v = torch.tensor([[1.5, 0.0, 0.0]], **F64)
    start = torch.zeros(1, 3, 3, **F64)
    start[0, 0] = torch.tensor([-3.0, 0.0, 2.0])
    problem = plan_problem(cfg, tgt_p, tgt_v, start, torch.tensor([3.0], **F64))
    x = cold_guess(problem, cfg)
    k = x.shape[1]
    empty = History(torch.zeros(1, 1, k, **F64), torch.zeros(1, 1, k, **F64), torch.zeros(1, 1, **F64))
    return Plan(trajectory_of(x, problem, cfg.num_pieces), x, torch.zeros(1, **F64), tgt_p, tgt_v, empty), problem


def test_the_shifted_guess_reads_the_old_plan_later_and_continues_past_its_end() -> None:
    cfg = PlannerConfig()
    plan, problem = _line_plan(cfg)
    for elapsed in (0.1, 1.0):
        waypoints, durations = unpack(shifted_guess(plan, torch.tensor([elapsed], **F64), 5), 5)
        assert durations[0].tolist() == pytest.approx([0.6] * 5)  # the old durations
        times = [elapsed + 0.6 * (i + 1) for i in range(4)]
        for t, w in zip(times, waypoints[0], strict=True):
            if t <= 3.0:
                want = plan.traj.derivative(torch.tensor([[t]], **F64), 0)[0, 0]
            else:  # beyond the plan's 3 s: its end point moved on at its end velocity (the target's)
                want = problem.end_pva[0, 0] + (t - 3.0) * problem.end_pva[0, 1]
            assert w.tolist() == pytest.approx(want.tolist(), abs=1e-9), (elapsed, t)
    assert times[-1] > 3.0  # the last case reached past the end


def test_solve_runs_single_threaded_and_restores_the_threads(monkeypatch) -> None:
    cfg = PlannerConfig()
    plan, problem = _line_plan(cfg)
    seen = []

    def spy_cost(x, sub, cost_cfg, m):
        seen.append((torch.get_num_threads(), sub))
        return cost_and_grad(x, sub, cost_cfg, m)

    monkeypatch.setattr(policy_module, "cost_and_grad", spy_cost)
    torch.set_num_threads(2)
    res = solve(problem, plan.x, cfg)
    assert torch.get_num_threads() == 2 and bool(res.converged.all())
    assert {t for t, _ in seen} == {1} and all(sub is problem for _, sub in seen)  # all agents: the problem itself
    short = PlannerConfig(lbfgs=LbfgsConfig(max_iterations=2))
    assert int(solve(problem, cold_guess(problem, short), short).iterations.max()) <= 2  # its own L-BFGS settings

    # Agents still iterating are evaluated alone: their rows of the problem, nothing else.
    two = policy_module.PlanProblem(*(torch.cat((p, p + 1.0)) for p in problem))
    def fake_lbfgs(fun, x0, lbfgs_cfg, history):
        fun(x0[1:], torch.tensor([1]))
        raise RuntimeError("stop")

    monkeypatch.setattr(policy_module, "lbfgs", fake_lbfgs)
    x2 = torch.cat((plan.x, plan.x))
    with pytest.raises(RuntimeError):
        solve(two, x2, cfg)
    assert torch.get_num_threads() == 2  # restored after an error too
    sub = seen[-1][1]
    assert all(torch.equal(a, b[1:]) for a, b in zip(sub, two, strict=True))


# ------------------------------------------------------------------- in a task
def _still_csv(folder) -> str:
    path = folder / "still.csv"
    path.write_text("t,x,y,z\n" + "".join(f"{t},1.0,-2.0,1.5\n" for t in range(4)))
    return str(path)


def _task(tmp_path, agents: int = 2) -> tuple[TrackingTask, object, torch.Tensor]:
    task = TrackingTask(TaskConfig(num_scenes=1, agents_per_scene=agents), target=load_csv_path(_still_csv(tmp_path)))
    state, obs = task.reset_at(torch.tensor([0.0, 135.0][:agents]), torch.tensor([3.0, 2.0][:agents]))
    return task, state, obs


def test_reset_holds_the_drone_where_it_is_with_a_cold_start_due(tmp_path) -> None:
    task, state, _ = _task(tmp_path)
    policy = PlannerPolicy(PlannerConfig(num_pieces=4))
    policy.latency_s.append(1.0)
    policy.reset(task, state)
    plan = policy._plan
    for t in (0.0, 1.3, 5.0):
        at = torch.full((2, 1), t, **F64)
        assert torch.allclose(plan.traj.derivative(at, 0)[:, 0], state.quad.pos_w.double(), atol=1e-12)
        assert not plan.traj.derivative(at, 1).any()
    assert plan.traj.durations_s.tolist() == [[0.75] * 4] * 2
    waypoints, durations = unpack(plan.x, 4)
    assert torch.equal(waypoints, state.quad.pos_w.double().unsqueeze(1).expand(2, 3, 3))
    assert durations.tolist() == [pytest.approx([0.75] * 4)] * 2
    tgt = task.target_state(state.time_s)
    assert torch.equal(plan.t0_s, state.time_s[task.scene_of_agent].double())
    assert torch.equal(plan.target_pos_w, tgt.pos_w.double()) and torch.equal(plan.target_vel_w, tgt.vel_w.double())
    mem = policy.cfg.lbfgs.memory  # 4 pieces: 13 decision variables
    assert [h.shape for h in plan.history] == [(2, mem, 13), (2, mem, 13), (2, mem)] and not plan.history.rho.any()
    assert plan.x.dtype == torch.float64 and plan.history.s.dtype == torch.float64
    assert policy._warm.tolist() == [False, False]
    assert torch.equal(policy._yaw_cmd, yaw_of(state.quad.quat_wxyz).double())
    assert policy._next_due_s == float(state.time_s.min())
    assert policy.latency_s == [] and policy.stats()["agents"] == 2 and policy.counts == {
        "max_iter": 0, "stalled": 0, "non_finite": 0}  # fmt: skip


def _fly(task, state, obs, policy, steps: int) -> tuple[object, list[int]]:
    replans = []
    with torch.no_grad():
        for i in range(steps):
            before = len(policy.latency_s)
            action = policy.act(task, state, obs)
            if len(policy.latency_s) > before:
                replans.append(i)
            state, obs = (r := task.step(state, action, auto_reset=False)).state, r.obs
    return state, replans


def test_replans_come_on_the_first_step_at_or_after_each_50_ms(tmp_path) -> None:
    task, state, obs = _task(tmp_path)
    policy = PlannerPolicy()
    state, replans = _fly(task, state, obs, policy, 10)
    # steps at 0, 30, 60, ... 270 ms; due at 0, 50, 100, 150 (the 0.1 ms slack), 200, 250 ms
    assert replans == [0, 2, 4, 5, 7, 9]
    assert policy._next_due_s == pytest.approx(0.30)
    assert policy.stats()["replans"] == 6 and policy.stats()["solves"] == 12
    assert policy._warm.tolist() == [True, True]
    # A clock that jumps ahead: one replan now, the next one period later (no burst of catch-ups).
    jumped = state._replace(time_s=state.time_s + 1.0)
    policy.act(task, jumped, obs)
    assert len(policy.latency_s) == 7 and policy._next_due_s == pytest.approx(float(jumped.time_s.max()) + 0.05)
    policy.act(task, jumped, obs)
    assert len(policy.latency_s) == 7
    # Another batch size: the policy starts afresh.
    task1, state1, obs1 = _task(tmp_path, agents=1)
    policy.act(task1, state1, obs1)
    assert policy._plan.t0_s.shape == (1,) and len(policy.latency_s) == 1


class _SpySolve:
    """Records each solve's arguments and lets a test corrupt its result."""

    def __init__(self, monkeypatch, corrupt=None) -> None:
        self.calls, self.corrupt = [], corrupt
        monkeypatch.setattr(policy_module, "solve", self)

    def __call__(self, problem, x0, cfg, history=None):
        res = solve(problem, x0, cfg, history)
        self.calls.append({"problem": problem, "x0": x0, "history": history, "res": res})
        return self.corrupt(res) if self.corrupt else res


def _planner(tmp_path, monkeypatch, cfg: PlannerConfig | None = None, agents: int = 2, corrupt=None):
    """A task, a planner reset in it and a spy on the planner's solves."""
    task, state, _ = _task(tmp_path, agents)
    spy = _SpySolve(monkeypatch, corrupt)
    policy = PlannerPolicy(cfg)
    policy.reset(task, state)
    return task, state, spy, policy


def test_a_replan_starts_cold_then_warm_from_the_plan_and_cold_again_far_from_it(tmp_path, monkeypatch) -> None:
    task, state, spy, policy = _planner(tmp_path, monkeypatch, PlannerConfig(seed_history=True))
    policy._replan(task, state)
    first = spy.calls[0]
    assert torch.equal(first["x0"], cold_guess(first["problem"], policy.cfg))
    meas = torch.stack((state.quad.pos_w.double(), state.quad.vel_w.double(), torch.zeros(2, 3, **F64)), 1)
    assert torch.equal(first["problem"].start_pva, meas)
    assert not first["history"].rho.any()  # no warm agent yet: seeded with empty pairs
    plan = policy._plan
    assert torch.equal(plan.x, first["res"].x)
    assert all(torch.equal(a, b) for a, b in zip(plan.history, first["res"].history, strict=True))
    assert policy._warm.tolist() == [True, True]

    # 60 ms later (agent 1's plan is 30 ms older: each agent's plan has its own age), agent 0
    # moved 2 m off its plan: agent 1 warm from its plan, agent 0 cold.
    plan = policy._plan = plan._replace(t0_s=plan.t0_s - torch.tensor([0.0, 0.03], **F64))
    later = state._replace(time_s=state.time_s + 0.06)
    moved = later.quad._replace(pos_w=later.quad.pos_w + torch.tensor([[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    later = later._replace(quad=moved)
    policy._replan(task, later)
    second = spy.calls[1]
    elapsed = torch.tensor([0.06, 0.09], **F64)
    t = elapsed.unsqueeze(-1)
    from_plan = torch.stack([plan.traj.derivative(t, k)[:, 0] for k in range(3)], 1)
    assert torch.allclose(second["problem"].start_pva[1], from_plan[1])
    assert torch.allclose(second["problem"].start_pva[0, 0], moved.pos_w[0].double())
    assert not second["problem"].start_pva[0, 2].any()
    assert torch.allclose(second["x0"][1], shifted_guess(plan, elapsed, 5)[1])
    assert torch.equal(second["x0"][0], cold_guess(second["problem"], policy.cfg)[0])
    assert torch.equal(second["history"].s[1], plan.history.s[1]) and not second["history"].s[0].any()
    assert policy._plan.t0_s.tolist() == pytest.approx(later.time_s[task.scene_of_agent].double().tolist())


def test_without_seeding_each_solve_starts_with_empty_curvature(tmp_path, monkeypatch) -> None:
    task, state, spy, policy = _planner(tmp_path, monkeypatch)
    policy._replan(task, state)
    policy._replan(task, state._replace(time_s=state.time_s + 0.05))
    assert [c["history"] for c in spy.calls] == [None, None]


def test_a_failed_solve_keeps_the_agents_old_plan_and_is_counted(tmp_path, monkeypatch) -> None:
    def corrupt(res: LbfgsResult) -> LbfgsResult:
        f = res.f.clone()
        f[0] = math.nan  # agent 0: non-finite
        # agent 1: not converged and not stalled (hit the iteration limit)
        return res._replace(f=f, converged=torch.tensor([True, False]), stalled=torch.tensor([False, False]))

    task, state, spy, policy = _planner(tmp_path, monkeypatch, corrupt=corrupt)
    old = policy._plan
    policy._replan(task, state._replace(time_s=state.time_s + 0.05))
    new, res = policy._plan, spy.calls[0]["res"]
    for a, b in ((new.traj.coeffs, old.traj.coeffs), (new.traj.durations_s, old.traj.durations_s), (new.x, old.x),
                 (new.t0_s, old.t0_s), (new.target_pos_w, old.target_pos_w), (new.target_vel_w, old.target_vel_w),
                 *zip(new.history, old.history, strict=True)):  # fmt: skip
        assert torch.equal(a[0], b[0])
    assert torch.equal(new.x[1], res.x[1]) and new.t0_s[1] == pytest.approx(0.05)
    assert not torch.equal(new.traj.coeffs[1], old.traj.coeffs[1])
    assert torch.equal(new.history.s[1], res.history.s[1])
    assert policy._warm.tolist() == [False, True]
    assert policy.counts == {"max_iter": 1, "stalled": 0, "non_finite": 1}
    assert policy._agent_counts["non_finite"].tolist() == [1, 0] and policy._agent_counts["max_iter"].tolist() == [0, 1]
    policy._replan(task, state._replace(time_s=state.time_s + 0.1))
    assert policy._agent_counts["non_finite"].tolist() == [2, 0] and policy._agent_counts["max_iter"].tolist() == [0, 2]


def test_a_non_finite_iterate_fails_only_its_agent(tmp_path, monkeypatch) -> None:
    def corrupt(res: LbfgsResult) -> LbfgsResult:
        x = res.x.clone()
        x[0, 0] = math.nan  # agent 0's plan would be NaN (its cost is not)
        return res._replace(x=x)

    task, state, spy, policy = _planner(tmp_path, monkeypatch, corrupt=corrupt)
    old = policy._plan
    policy._replan(task, state)
    assert torch.equal(policy._plan.x[0], old.x[0]) and torch.equal(policy._plan.x[1], spy.calls[0]["res"].x[1])
    assert torch.isfinite(policy._plan.traj.coeffs).all()
    assert policy._warm.tolist() == [False, True] and policy.counts["non_finite"] == 1


@pytest.mark.parametrize(("converged", "stalled", "want"), [
    (True, False, {"max_iter": 0, "stalled": 0}),
    (False, True, {"max_iter": 0, "stalled": 1}),
    (True, True, {"max_iter": 0, "stalled": 0}),  # a stalled search at a converged point is no failure
    (False, False, {"max_iter": 1, "stalled": 0}),
])  # fmt: skip
def test_each_solve_outcome_is_counted_once(tmp_path, monkeypatch, converged, stalled, want) -> None:
    outcome = lambda r: r._replace(converged=torch.tensor([converged]), stalled=torch.tensor([stalled]))  # noqa: E731
    task, state, _, policy = _planner(tmp_path, monkeypatch, agents=1, corrupt=outcome)
    policy._replan(task, state)
    assert policy.counts == {**want, "non_finite": 0}
    policy._replan(task, state._replace(time_s=state.time_s + 0.05))
    assert policy.counts == {**{k: 2 * v for k, v in want.items()}, "non_finite": 0}  # summed over replans


def test_a_replan_records_its_latency_iterations_and_evaluations(tmp_path, monkeypatch) -> None:
    task, state, spy, policy = _planner(tmp_path, monkeypatch)
    policy._replan(task, state)
    res = spy.calls[0]["res"]
    assert torch.equal(policy.iterations[0], res.iterations) and torch.equal(policy.agent_evaluations[0],
                                                                            res.agent_evaluations)  # fmt: skip
    assert policy.evaluations == [res.evaluations]
    assert (policy.agent_latency_s[0] >= res.finished_s).all()  # the set-up before the solve is added
    assert (policy.agent_latency_s[0] < res.finished_s + 1.0).all()
    assert float(policy.agent_latency_s[0].max()) <= policy.latency_s[0] < 10.0  # seconds of this replan


# ------------------------------------------------------------------- control
def test_the_yaw_turns_at_most_its_rate_the_short_way_and_feeds_it_forward(tmp_path) -> None:
    task, state, _ = _task(tmp_path)
    policy = PlannerPolicy()
    policy.reset(task, state)
    rel = policy._plan.target_pos_w - state.quad.pos_w.double()
    facing = torch.atan2(rel[:, 1], rel[:, 0])
    step = 2.0 * task.dt_s  # 2 rad/s for one 30 ms step
    for offset, want in ((0.5, facing + 0.5 - step), (-0.5, facing - 0.5 + step), (0.02, facing),
                         (2 * math.pi - 0.02, facing)):  # fmt: skip
        policy._yaw_cmd = _wrap(facing + offset)
        yaw_before = policy._yaw_cmd.clone()
        action = policy._control(task, state)
        assert _wrap(policy._yaw_cmd - want).abs().max() < 1e-9, offset
        dyaw = _wrap(policy._yaw_cmd - yaw_before)
        pos = state.quad.pos_w
        zeros = torch.zeros_like(pos)
        expected = so3_ctbr(task.quad, state.quad, pos, zeros, zeros, policy._yaw_cmd.float(), policy.cfg.gains,
                            yaw_rate_ff_radps=(dyaw / task.dt_s).float())  # fmt: skip
        assert torch.allclose(action, expected, atol=1e-6), offset
    # Agent 0's target right at the plan's point, agent 1's straight above it: no bearing to turn
    # to, their yaw commands hold; a target 0.5 m off (agent 1 below) is turned to as any other.
    here = state.quad.pos_w.double()
    for above_m, holds in ((0.0, [True, False]), (2.0, [True, True])):
        target = torch.stack((here[0], here[1] + torch.tensor([0.0, 0.0, above_m], **F64)))
        if not above_m:
            target[1] = here[1] + torch.tensor([0.5, 0.0, 0.0], **F64)  # 0.5 m along +x: yaw 0
        policy._plan = policy._plan._replace(target_pos_w=target)
        policy._yaw_cmd = torch.full((2,), 0.03, **F64)
        policy._control(task, state)
        want = [0.03 if h else 0.0 for h in holds]
        assert policy._yaw_cmd.tolist() == pytest.approx(want, abs=1e-12), above_m


def test_the_aim_leads_the_target_by_its_velocity_over_the_plans_age(tmp_path) -> None:
    task, state, _ = _task(tmp_path, agents=1)
    policy = PlannerPolicy(PlannerConfig(max_yaw_rate_radps=1e3))  # no rate limit in one step
    policy.reset(task, state)
    # The plan was made 1 s ago with the target 3 m to the drone's side, moving +y at 3 m/s.
    p = state.quad.pos_w.double()
    policy._plan = policy._plan._replace(t0_s=policy._plan.t0_s - 1.0,
                                         target_pos_w=p + torch.tensor([[3.0, 0.0, 0.0]], **F64),
                                         target_vel_w=torch.tensor([[0.0, 3.0, 0.0]], **F64))  # fmt: skip
    policy._control(task, state)
    assert float(policy._yaw_cmd[0]) == pytest.approx(math.pi / 4)  # aimed at (3, 3) m from the drone


# ------------------------------------------------------------------- statistics
def test_the_statistics_by_hand() -> None:
    policy = PlannerPolicy()
    policy._warm = torch.zeros(2, dtype=torch.bool)
    policy._clear_stats(2)
    policy.latency_s = [0.001, 0.003, 0.002]
    policy.iterations = [torch.tensor([1, 3]), torch.tensor([5, 7]), torch.tensor([9, 11])]
    policy.agent_evaluations = [torch.tensor([2, 4]), torch.tensor([6, 8]), torch.tensor([10, 12])]
    policy.agent_latency_s = [torch.tensor([0.001, 0.0005], **F64), torch.tensor([0.002, 0.003], **F64),
                              torch.tensor([0.004, 0.001], **F64)]  # fmt: skip
    policy.evaluations = [10, 20, 60]
    policy._agent_counts = {"max_iter": torch.tensor([2, 0]), "stalled": torch.tensor([0, 3]),
                            "non_finite": torch.tensor([1, 4])}  # fmt: skip
    s = policy.stats()
    pct = np.percentile
    assert s["replans"] == 3 and s["agents"] == 2 and s["solves"] == 6
    assert s["latency_ms"] == pytest.approx({"median": 2.0, "p99": pct([1, 3, 2], 99), "max": 3.0})
    assert s["latency_per_agent_ms"] == pytest.approx(1.0)
    its = [1, 3, 5, 7, 9, 11]
    assert s["iterations"] == pytest.approx({"median": 6.0, "p99": pct(its, 99), "max": 11.0})
    assert s["evaluations_per_replan"] == pytest.approx(30.0)
    assert s["failures"] == {"not_converged": 2, "non_finite": 5} and s["stalled"] == 3
    run0, run1 = s["per_run"]
    assert run0["latency_ms"] == pytest.approx({"median": 2.0, "p99": pct([1, 2, 4], 99), "max": 4.0})
    assert run1["latency_ms"] == pytest.approx({"median": 1.0, "p99": pct([0.5, 3, 1], 99), "max": 3.0})
    assert (run0["iterations_median"], run0["iterations_p99"], run0["iterations_max"]) == pytest.approx(
        (5.0, pct([1, 5, 9], 99), 9.0))  # fmt: skip
    assert (run1["evaluations_median"], run1["evaluations_max"]) == (8.0, 12.0)
    assert (run0["not_converged"], run0["non_finite"], run0["stalled"]) == (2, 1, 0)
    assert (run1["not_converged"], run1["non_finite"], run1["stalled"]) == (0, 4, 3)


def test_the_statistics_of_one_agent() -> None:
    policy = PlannerPolicy()
    policy._warm = torch.zeros(1, dtype=torch.bool)
    policy._clear_stats(1)
    policy.latency_s, policy.evaluations = [0.004], [7]
    policy.iterations, policy.agent_evaluations = [torch.tensor([3])], [torch.tensor([8])]
    policy.agent_latency_s = [torch.tensor([0.004], **F64)]
    s = policy.stats()
    assert s["agents"] == 1 and s["latency_per_agent_ms"] == pytest.approx(4.0) and len(s["per_run"]) == 1


def test_the_statistics_of_no_replan() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "mean of an empty slice": nothing is averaged
        s = PlannerPolicy().stats()
    assert s["replans"] == 0 and s["agents"] == 0 and s["solves"] == 0 and s["per_run"] == []
    assert all(math.isnan(v) for v in s["latency_ms"].values()) and math.isnan(s["evaluations_per_replan"])
    assert math.isnan(s["latency_per_agent_ms"]) and s["failures"] == {"not_converged": 0, "non_finite": 0}
    assert s["stalled"] == 0
