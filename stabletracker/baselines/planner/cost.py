"""The planner's cost: Elastic Tracker's terms for open space (no corridor, no field of view).

Decision variables per agent (unconstrained): the M - 1 interior waypoints (m) and M "virtual
times" tau mapped to positive durations by a C2 map (T = (tau/2 + 1) tau + 1 for tau > 0,
1 / ((tau/2 - 1) tau + 1) otherwise; T = 1 s at tau = 0). The cost of a trajectory is

    J = jerk energy + w_T max(0, T_total - T_nom)^2
        + sum_pieces sum_{9 samples} trapezoid weight * T_i / 8
              * (w_v max(0, |v|^2 - v_max^2)^3 + w_a max(0, |a|^2 - a_max^2)^3)
        + sum_{i = 0..11, t_i = 0.2 i} 2^(-3 i / 12) (w_d max(0, (rho_i - d)^2 - tol_d^2)^3
                                               + w_z max(0, (z_i - z*_i)^2 - tol_z^2)^3)

where rho_i is the horizontal distance to the predicted target at t_i (smoothed near 0 as
sqrt(dx^2 + dy^2 + eps^2) so it stays differentiable) and z*_i the planned height (target
z + height offset). Every penalty is a cube of a positive part: C2, as L-BFGS wants.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker.baselines.planner.minco import MincoTrajectory, jerk_energy, minco_jerk, poly_derivative


@dataclass(frozen=True)
class CostConfig:
    """Weights and limits (Elastic Tracker's defaults where it has one, REFERENCE sec. 4)."""

    time_weight: float = 100.0  # on max(0, T_total - nominal)^2, 1/s^2
    nominal_duration_s: float = 3.0
    max_speed_mps: float = 3.0
    max_acc_mps2: float = 6.0
    speed_weight: float = 1e3
    acc_weight: float = 1e3
    samples_per_piece: int = 9  # time-integrated penalties: trapezoid over 9 points per piece
    tracking_dt_s: float = 0.2  # tracking penalties at t = 0, 0.2, ..., 2.2 s
    tracking_samples: int = 12
    distance_weight: float = 1e3
    distance_tol_m: float = 0.3
    height_weight: float = 1e3
    height_tol_m: float = 0.3
    decay_per_sample: float = 3.0 / 12.0  # weight of sample i is 2^(-decay * i)
    distance_smoothing_m: float = 1e-3  # eps in the smoothed horizontal distance


class PlanProblem(NamedTuple):
    """Fixed data of one batched planning problem (float64 recommended)."""

    start_pva: Tensor  # (B, 3, 3) start p, v, a
    end_pva: Tensor  # (B, 3, 3) end p, v, a
    target_w: Tensor  # (B, K, 3) predicted target positions at t = k * tracking_dt_s, m
    focus_z_m: Tensor  # (B, K) planned heights at the same times, m
    distance_m: Tensor  # (B,) desired horizontal distance d


class CostTerms(NamedTuple):
    jerk: Tensor  # (B,)
    time: Tensor
    speed: Tensor
    acc: Tensor
    distance: Tensor
    height: Tensor

    def total(self) -> Tensor:
        return self.jerk + self.time + self.speed + self.acc + self.distance + self.height


def tau_to_duration(tau: Tensor) -> Tensor:
    """The C2 positive map tau -> T (s); both branches are finite everywhere."""
    pos = (0.5 * tau + 1.0) * tau + 1.0
    neg = 1.0 / ((0.5 * tau - 1.0) * tau + 1.0)
    return torch.where(tau > 0, pos, neg)


def duration_to_tau(duration_s: Tensor) -> Tensor:
    """Inverse of :func:`tau_to_duration` for T > 0."""
    big = torch.sqrt((2.0 * duration_s - 1.0).clamp(min=1.0)) - 1.0
    small = 1.0 - torch.sqrt((2.0 / duration_s.clamp(min=1e-9) - 1.0).clamp(min=1.0))
    return torch.where(duration_s >= 1.0, big, small)


def num_variables(num_pieces: int) -> int:
    return 3 * (num_pieces - 1) + num_pieces


def pack(waypoints_w: Tensor, durations_s: Tensor) -> Tensor:
    """(B, M-1, 3) waypoints and (B, M) durations -> (B, 4M - 3) decision variables."""
    return torch.cat((waypoints_w.flatten(1), duration_to_tau(durations_s)), -1)


def unpack(x: Tensor, num_pieces: int) -> tuple[Tensor, Tensor]:
    """Inverse of :func:`pack`: waypoints (B, M-1, 3) m and durations (B, M) s."""
    k = 3 * (num_pieces - 1)
    return x[:, :k].reshape(x.shape[0], num_pieces - 1, 3), tau_to_duration(x[:, k:])


def trajectory_of(x: Tensor, problem: PlanProblem, num_pieces: int) -> MincoTrajectory:
    waypoints, durations = unpack(x, num_pieces)
    return minco_jerk(problem.start_pva, problem.end_pva, waypoints, durations)


def _cubed_excess(sq: Tensor, limit_sq: float) -> Tensor:
    return (sq - limit_sq).clamp(min=0.0) ** 3


@lru_cache(maxsize=16)
def _constants(cfg: CostConfig, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, ...]:
    """Sample fractions and trapezoid weights per piece, tracking times and their decay weights."""
    opts = dict(dtype=dtype, device=device)
    n, k = cfg.samples_per_piece, cfg.tracking_samples
    frac = torch.linspace(0.0, 1.0, n, **opts)
    trap = torch.tensor([0.5 if j in (0, n - 1) else 1.0 for j in range(n)], **opts)
    steps = torch.arange(k, **opts)
    return frac, trap, steps * cfg.tracking_dt_s, 2.0 ** (-cfg.decay_per_sample * steps)


def cost_terms(traj: MincoTrajectory, problem: PlanProblem, cfg: CostConfig) -> CostTerms:
    """Every term of the cost, each (B,)."""
    dur = traj.durations_s
    frac, trap, t_track, decay = _constants(cfg, dur.dtype, dur.device)
    time = cfg.time_weight * (traj.total_duration_s - cfg.nominal_duration_s).clamp(min=0.0) ** 2

    n = cfg.samples_per_piece
    local = dur.unsqueeze(-1) * frac  # (B, M, n)
    coeffs = traj.coeffs.unsqueeze(2)  # (B, M, 1, 6, 3) broadcast over samples
    vel = poly_derivative(coeffs, local, 1)
    acc = poly_derivative(coeffs, local, 2)
    quad_w = trap * (dur / (n - 1)).unsqueeze(-1)  # (B, M, n) trapezoid weights, s
    speed = cfg.speed_weight * (quad_w * _cubed_excess((vel**2).sum(-1), cfg.max_speed_mps**2)).sum((1, 2))
    accel = cfg.acc_weight * (quad_w * _cubed_excess((acc**2).sum(-1), cfg.max_acc_mps2**2)).sum((1, 2))

    k = cfg.tracking_samples
    pos = traj.derivative(t_track.expand(dur.shape[0], k), 0)  # (B, k, 3)
    rel = pos[..., :2] - problem.target_w[:, :k, :2]
    rho = torch.sqrt((rel**2).sum(-1) + cfg.distance_smoothing_m**2)
    dist_err = rho - problem.distance_m.unsqueeze(-1)
    distance = cfg.distance_weight * (decay * _cubed_excess(dist_err**2, cfg.distance_tol_m**2)).sum(-1)
    z_err = pos[..., 2] - problem.focus_z_m[:, :k]
    height = cfg.height_weight * (decay * _cubed_excess(z_err**2, cfg.height_tol_m**2)).sum(-1)
    return CostTerms(jerk_energy(traj), time, speed, accel, distance, height)


def total_cost(x: Tensor, problem: PlanProblem, cfg: CostConfig, num_pieces: int) -> Tensor:
    """(B,) cost of decision variables ``x`` (B, 4M - 3)."""
    return cost_terms(trajectory_of(x, problem, num_pieces), problem, cfg).total()


def cost_and_grad(x: Tensor, problem: PlanProblem, cfg: CostConfig, num_pieces: int) -> tuple[Tensor, Tensor]:
    """(B,) cost and its exact gradient (B, 4M - 3) by autograd (agents are independent, so the
    gradient of the summed cost is every agent's own gradient)."""
    with torch.enable_grad():
        xg = x.detach().requires_grad_(True)
        f = total_cost(xg, problem, cfg, num_pieces)
        (g,) = torch.autograd.grad(f.sum(), xg)
    return f.detach(), g
