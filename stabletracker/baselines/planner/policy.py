"""The planning baseline: an Elastic-Tracker-style MINCO planner + SO(3) controller (CTBR out).

Every ``replan_period_s`` (20 Hz) the planner predicts the target at constant velocity over 3 s,
fixes the start (the previous plan's p, v, a at the current time, or the measured p, v with zero
acceleration on the first plan and when the drone is farther than ``max_plan_deviation_m`` from
the plan) and the end (the point of the circle of radius d around the last predicted target at
the start's current horizontal bearing from the target, at the planned height, with the target's
velocity and zero acceleration: the nearest point of that circle to the start would, for a target
faster than d / 3 s, lie behind it and drag a drone in front into a 3.5 m compromise),
and minimises the cost of :mod:`.cost` over waypoints and durations with the batched L-BFGS of
:mod:`.optimizer`, warm-started from the previous plan shifted in time. All N agents are planned
in one batch; the solver's curvature memory is carried over from one replan to the next too.
The control step (30 ms) is not a multiple of 50 ms: a replan is due on the first
control step at or after each multiple of 50 ms, so replans come 60 or 30 ms apart and average
20 Hz. Between replans the SO(3) controller tracks the plan; yaw is the heading from the planned
position to the predicted target, rate-limited to 2 rad/s (Elastic's command stream does this at
100 Hz; here at the control rate). Elastic's controller outputs attitude + thrust; turning the
attitude error into a body-rate command (:mod:`stabletracker.baselines.so3`) is our addition.
The planner reads the true target state (privileged), as the paper's baselines do.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from stabletracker.baselines.planner.cost import CostConfig, PlanProblem, cost_and_grad, pack, trajectory_of, unpack
from stabletracker.baselines.planner.minco import MincoTrajectory
from stabletracker.baselines.planner.optimizer import History, LbfgsConfig, LbfgsResult, lbfgs
from stabletracker.baselines.planner.prediction import predict_constant_velocity
from stabletracker.baselines.so3 import SO3Gains, so3_ctbr
from stabletracker.dynamics.rotations import yaw_of
from stabletracker.errors import ConfigError
from stabletracker.task import TaskState, TrackingTask

# Elastic Tracker's SO(3) gains, Kx = diag(5.7, 5.7, 6.2) N/m and Kv = diag(3.4, 3.4, 4.0) N s/m
# on a 0.98 kg vehicle, as accelerations per metre (per m/s): K / 0.98 kg. Attitude gains: ours.
_ELASTIC_MASS_KG = 0.98
ELASTIC_GAINS = SO3Gains(
    kp_per_s2=tuple(k / _ELASTIC_MASS_KG for k in (5.7, 5.7, 6.2)),
    kv_per_s=tuple(k / _ELASTIC_MASS_KG for k in (3.4, 3.4, 4.0)),
)


@dataclass(frozen=True)
class PlannerConfig:
    replan_period_s: float = 0.05  # 20 Hz
    horizon_s: float = 3.0  # prediction horizon (the end state is on the circle around its end)
    prediction_dt_s: float = 0.2
    num_pieces: int = 5  # MINCO pieces per plan
    height_offset_m: float = 1.0  # planned height above the target (Elastic: 1.0 m)
    max_yaw_rate_radps: float = 2.0
    max_plan_deviation_m: float = 1.0  # replan from the measured state beyond this
    # Seed each solve with the last solve's L-BFGS curvature pairs. Off: Elastic (lbfgs-lite)
    # starts every solve with an empty memory, and on the hard replans (a band that cannot be
    # kept on the 8's tight lobes) the old pairs misled the solver: 3122 instead of 1224
    # iterations for one run over 2 s, the slowest agent of each replan 2.3x slower in all.
    seed_history: bool = False
    cost: CostConfig = field(default_factory=CostConfig)
    lbfgs: LbfgsConfig = field(default_factory=LbfgsConfig)
    gains: SO3Gains = ELASTIC_GAINS

    def __post_init__(self) -> None:
        for name in ("replan_period_s", "horizon_s", "prediction_dt_s", "max_yaw_rate_radps",
                     "max_plan_deviation_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"planner {name} must be > 0 and finite, got {value}")
        if self.num_pieces < 1:
            raise ConfigError(f"planner num_pieces must be >= 1, got {self.num_pieces}")
        if not math.isfinite(self.height_offset_m):
            raise ConfigError(f"planner height_offset_m must be finite, got {self.height_offset_m}")
        k = self.cost.tracking_samples
        if (k - 1) * self.cost.tracking_dt_s > self.horizon_s + 1e-9:
            raise ConfigError("planner tracking samples reach beyond the prediction horizon")
        # The cost reads prediction k as the target at k * tracking_dt_s (cost.PlanProblem).
        if abs(self.prediction_dt_s - self.cost.tracking_dt_s) > 1e-9:
            raise ConfigError(f"planner prediction_dt_s must equal cost.tracking_dt_s (the cost reads prediction k "
                              f"at k * tracking_dt_s), got {self.prediction_dt_s} and {self.cost.tracking_dt_s}")


class Plan(NamedTuple):
    """The current plan of every agent (float64)."""

    traj: MincoTrajectory  # (N, M, 6, 3), (N, M)
    x: Tensor  # (N, 4M - 3) its decision variables (for the warm start)
    t0_s: Tensor  # (N,) scene time the plan starts at
    target_pos_w: Tensor  # (N, 3) target state at t0 (the yaw looks at its prediction)
    target_vel_w: Tensor  # (N, 3)
    history: History  # L-BFGS curvature pairs of the solve that made it (seed the next solve)


def _select(mask: Tensor, new: Tensor, old: Tensor) -> Tensor:
    return torch.where(mask.view(-1, *([1] * (new.dim() - 1))), new, old)


def _wrap(angle_rad: Tensor) -> Tensor:
    return torch.atan2(torch.sin(angle_rad), torch.cos(angle_rad))


class PlannerPolicy:
    """``act(task, state, obs) -> (N, 4)`` CTBR action. After a run, :meth:`stats` gives the
    replanning latency (wall time of each batched replan) and solver failures."""

    name = "planner"
    obs_keys: Mapping[str, Any] = MappingProxyType({})  # reads the true state, not the observation
    batch_block = 1  # not padded: the runs agree alone and batched to round-off (evaluation/rollout.py)

    def __init__(self, cfg: PlannerConfig | None = None) -> None:
        self.cfg = cfg or PlannerConfig()
        self._plan: Plan | None = None
        self._warm = torch.zeros(0, dtype=torch.bool)
        self._yaw_cmd = torch.zeros(0)
        self._next_due_s = 0.0
        self._clear_stats(0)

    def _clear_stats(self, n: int) -> None:
        self.latency_s: list[float] = []  # wall time of each batched replan, s
        self.iterations: list[Tensor] = []  # (N,) L-BFGS iterations of each agent, per replan
        self.agent_evaluations: list[Tensor] = []  # (N,) cost evaluations of each agent, per replan
        self.agent_latency_s: list[Tensor] = []  # (N,) s until each agent's plan was solved, per replan
        self.evaluations: list[int] = []  # batched cost evaluations, per replan
        self._agent_counts = {k: torch.zeros(n, dtype=torch.long) for k in ("max_iter", "stalled", "non_finite")}

    @property
    def counts(self) -> dict[str, int]:
        """Solver failures summed over agents and replans."""
        return {k: int(v.sum()) for k, v in self._agent_counts.items()}

    # ----------------------------------------------------------------- protocol
    def reset(self, task: TrackingTask, state: TaskState) -> None:
        q = state.quad
        n, m = q.pos_w.shape[0], self.cfg.num_pieces
        opts = dict(dtype=torch.float64, device=q.pos_w.device)
        hold = torch.cat((q.pos_w.double().view(n, 1, 1, 3).expand(n, m, 1, 3),
                          torch.zeros(n, m, 5, 3, **opts)), 2)  # hover where the drone is
        durations = torch.full((n, m), self.cfg.horizon_s / m, **opts)
        waypoints = q.pos_w.double().unsqueeze(1).expand(n, m - 1, 3)
        now = state.time_s[task.scene_of_agent].double()
        tgt = task.target_state(state.time_s)
        k, mem = 4 * m - 3, self.cfg.lbfgs.memory
        empty = History(torch.zeros(n, mem, k, **opts), torch.zeros(n, mem, k, **opts), torch.zeros(n, mem, **opts))
        self._plan = Plan(MincoTrajectory(hold, durations), pack(waypoints, durations), now,
                          tgt.pos_w.double(), tgt.vel_w.double(), empty)
        self._warm = torch.zeros(n, dtype=torch.bool, device=q.pos_w.device)
        self._yaw_cmd = yaw_of(q.quat_wxyz).double()
        self._next_due_s = float(state.time_s.min())
        self._clear_stats(n)

    @torch.no_grad()
    def act(self, task: TrackingTask, state: TaskState, obs: Tensor) -> Tensor:  # noqa: ARG002
        if self._plan is None or self._plan.t0_s.shape[0] != state.quad.pos_w.shape[0]:
            self.reset(task, state)
        now_s = float(state.time_s.max())  # evaluation clocks run in lock-step
        if now_s >= self._next_due_s - 1e-4:  # 0.1 ms slack: scene clocks are float32 sums
            self._replan(task, state)
            self._next_due_s += self.cfg.replan_period_s
            if self._next_due_s <= now_s:  # never fall behind by more than one period
                self._next_due_s = now_s + self.cfg.replan_period_s
        return self._control(task, state)

    # ----------------------------------------------------------------- control
    def _control(self, task: TrackingTask, state: TaskState) -> Tensor:
        plan = self._plan
        assert plan is not None
        t_rel = (state.time_s[task.scene_of_agent].double() - plan.t0_s).unsqueeze(-1)
        pos, vel, acc = (plan.traj.derivative(t_rel, k)[:, 0] for k in range(3))
        aim = plan.target_pos_w + plan.target_vel_w * t_rel - pos
        yaw_des = torch.where(aim[:, :2].norm(dim=-1) > 1e-3, torch.atan2(aim[:, 1], aim[:, 0]), self._yaw_cmd)
        step = self.cfg.max_yaw_rate_radps * task.dt_s
        dyaw = _wrap(yaw_des - self._yaw_cmd).clamp(-step, step)
        self._yaw_cmd = _wrap(self._yaw_cmd + dyaw)
        dt = task.dtype
        return so3_ctbr(task.quad, state.quad, pos.to(dt), vel.to(dt), acc.to(dt), self._yaw_cmd.to(dt),
                        self.cfg.gains, yaw_rate_ff_radps=(dyaw / task.dt_s).to(dt))

    # ----------------------------------------------------------------- planning
    def _replan(self, task: TrackingTask, state: TaskState) -> None:
        cfg, plan = self.cfg, self._plan
        assert plan is not None
        now_s = state.time_s[task.scene_of_agent].double()
        tic = time.perf_counter()
        tgt = task.target_state(state.time_s)
        tgt_p, tgt_v = tgt.pos_w.double(), tgt.vel_w.double()
        meas_p, meas_v = state.quad.pos_w.double(), state.quad.vel_w.double()
        elapsed = now_s - plan.t0_s
        p, v, a = (plan.traj.derivative(elapsed.unsqueeze(-1), k)[:, 0] for k in range(3))
        near = (p - meas_p).norm(dim=-1) <= cfg.max_plan_deviation_m
        warm = self._warm & near & torch.isfinite(p).all(-1)
        start = torch.where(warm.view(-1, 1, 1), torch.stack((p, v, a), 1),
                            torch.stack((meas_p, meas_v, torch.zeros_like(meas_p)), 1))
        problem = plan_problem(cfg, tgt_p, tgt_v, start, state.distance_m.double())
        x0 = torch.where(warm.unsqueeze(-1), shifted_guess(plan, elapsed, cfg.num_pieces),
                         cold_guess(problem, cfg))
        old = plan.history
        seed = History(*(_select(warm, h, torch.zeros_like(h)) for h in old)) if cfg.seed_history else None
        setup_s = time.perf_counter() - tic
        res = solve(problem, x0, cfg, seed)
        traj = trajectory_of(res.x, problem, cfg.num_pieces)
        ok = torch.isfinite(res.f) & torch.isfinite(traj.coeffs).flatten(1).all(-1) & torch.isfinite(res.x).all(-1)
        # Where the solve failed, keep flying the previous plan.
        self._plan = Plan(
            MincoTrajectory(_select(ok, traj.coeffs, plan.traj.coeffs),
                            _select(ok, traj.durations_s, plan.traj.durations_s)),
            _select(ok, res.x, plan.x), _select(ok, now_s, plan.t0_s),
            _select(ok, tgt_p, plan.target_pos_w), _select(ok, tgt_v, plan.target_vel_w),
            History(*(_select(ok, new, h) for new, h in zip(res.history, old, strict=True))))
        self._warm = self._warm | ok
        self.latency_s.append(time.perf_counter() - tic)
        self.agent_latency_s.append(setup_s + res.finished_s)
        self.iterations.append(res.iterations.cpu())
        self.agent_evaluations.append(res.agent_evaluations.cpu())
        self.evaluations.append(res.evaluations)
        self._agent_counts["non_finite"] += (~ok).long().cpu()
        self._agent_counts["max_iter"] += (ok & ~res.converged & ~res.stalled).long().cpu()
        self._agent_counts["stalled"] += (ok & res.stalled & ~res.converged).long().cpu()

    # ----------------------------------------------------------------- statistics
    def stats(self) -> dict:
        """Replanning figures of the last run: latency of each batched replan (all agents at once),
        L-BFGS iterations per agent and solve, and solver failures (counted per agent and solve).
        ``per_run`` has the same per agent (run order): iterations and cost evaluations per replan,
        failure counts, and the latency from the start of the batched replan until that agent's
        solve stopped (the agents are solved together, so this is the agent's time inside the
        batch, an upper bound on what it would take alone; the batch's latency is its slowest's)."""
        lat = np.array(self.latency_s) * 1e3
        its2 = torch.stack(self.iterations).numpy() if self.iterations else np.zeros((0, 0))
        evs2 = torch.stack(self.agent_evaluations).numpy() if self.agent_evaluations else np.zeros((0, 0))
        lat2 = torch.stack(self.agent_latency_s).numpy() * 1e3 if self.agent_latency_s else np.zeros((0, 0))
        its = its2.reshape(-1)
        agents = int(self._warm.shape[0])
        pct = lambda a, q: float(np.percentile(a, q)) if a.size else float("nan")  # noqa: E731
        counts = self.counts
        per_run = [
            {
                "latency_ms": {"median": pct(lat2[:, i], 50), "p99": pct(lat2[:, i], 99), "max": pct(lat2[:, i], 100)},
                "iterations_median": pct(its2[:, i], 50),
                "iterations_p99": pct(its2[:, i], 99),
                "iterations_max": pct(its2[:, i], 100),
                "evaluations_median": pct(evs2[:, i], 50),
                "evaluations_max": pct(evs2[:, i], 100),
                "not_converged": int(self._agent_counts["max_iter"][i]),
                "non_finite": int(self._agent_counts["non_finite"][i]),
                "stalled": int(self._agent_counts["stalled"][i]),
            }
            for i in range(its2.shape[1] if its2.ndim == 2 else 0)
        ]
        return {
            "replans": len(self.latency_s),
            "agents": agents,
            "solves": int(its.size),
            "latency_ms": {"median": pct(lat, 50), "p99": pct(lat, 99), "max": pct(lat, 100)},
            "latency_per_agent_ms": pct(lat, 50) / max(agents, 1),
            "iterations": {"median": pct(its, 50), "p99": pct(its, 99), "max": pct(its, 100)},
            "evaluations_per_replan": float(np.mean(self.evaluations)) if self.evaluations else float("nan"),
            "failures": {"not_converged": counts["max_iter"], "non_finite": counts["non_finite"]},
            "stalled": counts["stalled"],
            "per_run": per_run,
        }


# --------------------------------------------------------------------- planning steps
def plan_problem(cfg: PlannerConfig, target_pos_w: Tensor, target_vel_w: Tensor, start_pva: Tensor,
                 distance_m: Tensor) -> PlanProblem:
    """The planning problem (float64) of N agents: target state (N, 3), start p, v, a (N, 3, 3),
    desired distance (N,). The end lies on the circle of radius d around the last predicted
    target at the start's current bearing from the target, at the planned height."""
    pred = predict_constant_velocity(target_pos_w, target_vel_w, cfg.horizon_s, cfg.prediction_dt_s)
    last = pred[:, -1]
    away = start_pva[:, 0, :2] - target_pos_w[:, :2]
    norm = away.norm(dim=-1, keepdim=True)
    behind = -target_vel_w[:, :2]  # degenerate (start right above the target): behind it
    behind = torch.where(behind.norm(dim=-1, keepdim=True) > 1e-6, behind, torch.ones_like(behind))
    away = torch.where(norm > 1e-6, away / norm.clamp(min=1e-12), behind / behind.norm(dim=-1, keepdim=True))
    d = distance_m.unsqueeze(-1)
    end_p = torch.cat((last[:, :2] + d * away, last[:, 2:] + cfg.height_offset_m), -1)
    end = torch.stack((end_p, target_vel_w, torch.zeros_like(end_p)), 1)
    return PlanProblem(start_pva, end, pred, pred[..., 2] + cfg.height_offset_m, distance_m)


def cold_guess(problem: PlanProblem, cfg: PlannerConfig) -> Tensor:
    """Decision variables (N, 4M - 3) of a straight line from start to end in equal times."""
    m = cfg.num_pieces
    n = problem.start_pva.shape[0]
    opts = dict(dtype=problem.start_pva.dtype, device=problem.start_pva.device)
    frac = (torch.arange(1, m, **opts) / m).view(1, m - 1, 1)
    p0, p1 = problem.start_pva[:, 0:1], problem.end_pva[:, 0:1]
    return pack(p0 + frac * (p1 - p0), torch.full((n, m), cfg.horizon_s / m, **opts))


def shifted_guess(plan: Plan, elapsed_s: Tensor, num_pieces: int) -> Tensor:
    """The previous plan ``elapsed_s`` (N,) later: same durations, waypoints read off the old
    trajectory at the shifted joint times (beyond its end, continued at its end velocity)."""
    _, dur = unpack(plan.x, num_pieces)
    times = elapsed_s.unsqueeze(-1) + dur.cumsum(-1)[:, :-1]
    total = plan.traj.total_duration_s.unsqueeze(-1)
    end_vel = plan.traj.derivative(total, 1)
    shifted = plan.traj.derivative(times, 0) + (times - total).clamp(min=0).unsqueeze(-1) * end_vel
    return pack(shifted, dur)


def solve(problem: PlanProblem, x0: Tensor, cfg: PlannerConfig, history: History | None = None) -> LbfgsResult:
    """Batched L-BFGS on the planning cost from ``x0`` (N, 4M - 3), optionally seeded with the
    curvature ``history`` of the previous solve."""
    def fun(x: Tensor, idx: Tensor) -> tuple[Tensor, Tensor]:
        sub = problem if idx.shape[0] == x0.shape[0] else PlanProblem(*(part[idx] for part in problem))
        return cost_and_grad(x, sub, cfg.cost, cfg.num_pieces)

    threads = torch.get_num_threads()
    # The solve is hundreds of tiny ops: intra-op threads only add synchronisation (a batched
    # 3 x 30 x 30 solve took 12 ms with 2 threads, 0.07 ms with 1, on the loaded 2-core CPU).
    torch.set_num_threads(1)
    try:
        return lbfgs(fun, x0, cfg.lbfgs, history)
    finally:
        torch.set_num_threads(threads)
