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

:func:`cost_and_grad` computes the gradient by hand (the partials of every term in the
coefficients and durations, then one adjoint solve through MINCO): a few dozen batched ops, where
autograd's tape of the same cost took 2.4x as long for 1 agent and 1.4x for 216 (on one thread;
:func:`cost_and_grad_autograd` is kept as the reference the tests compare against). torch.compile
was tried (torch 2.13, CPU, dynamic batch): 144 s to compile, no faster, and its gradients at
batch 216 were far from the eager ones (not investigated further), so it is not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import torch
from torch import Tensor

from stabletracker.baselines.planner.minco import (
    NCOEF,
    MincoTrajectory,
    jerk_energy,
    minco_adjoint,
    minco_jerk,
    minco_jerk_factored,
    poly_derivative,
)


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


def cost_and_grad_autograd(x: Tensor, problem: PlanProblem, cfg: CostConfig,
                           num_pieces: int) -> tuple[Tensor, Tensor]:
    """(B,) cost and its exact gradient (B, 4M - 3) by autograd (agents are independent, so the
    gradient of the summed cost is every agent's own gradient)."""
    with torch.enable_grad():
        xg = x.detach().requires_grad_(True)
        f = total_cost(xg, problem, cfg, num_pieces)
        (g,) = torch.autograd.grad(f.sum(), xg)
    return f.detach(), g


def _tau_derivative(tau: Tensor) -> Tensor:
    """dT/dtau of :func:`tau_to_duration`: tau + 1 for tau > 0, (1 - tau) / h^2 with
    h = (tau/2 - 1) tau + 1 otherwise."""
    h = (0.5 * tau - 1.0) * tau + 1.0
    return torch.where(tau > 0, tau + 1.0, (1.0 - tau) / (h * h))


@lru_cache(maxsize=16)
def _grad_constants(cfg: CostConfig, num_pieces: int, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, ...]:
    """Constants of the hand-written gradient.

    - jerk energy as a quadratic form sum_ab Q_ab(T) c_a.c_b in (c3, c4, c5): Q = sum_p K_p T^p,
      K (6, 3, 3); its T-derivative K' (6, 3, 3);
    - exponent index and factor of the derivative bases d = 1, 2, 3 (3, 6): the d-th derivative of
      t^k is falling(k, d) t^(k - d);
    - the trapezoid factors trap / (n - 1) (n,);
    - exponents 0..5, piece numbers 0..M-1 and the indicator of the last piece (M,).
    """
    opts = dict(dtype=dtype, device=device)
    k = torch.zeros(NCOEF, 3, 3, **opts)
    for power, a, b, value in ((1, 0, 0, 36.0), (2, 0, 1, 72.0), (3, 1, 1, 192.0), (3, 0, 2, 120.0),
                               (4, 1, 2, 360.0), (5, 2, 2, 720.0)):
        k[power, a, b] = k[power, b, a] = value
    k_dot = torch.zeros_like(k)
    k_dot[:-1] = k[1:] * torch.arange(1, NCOEF, **opts).view(-1, 1, 1)
    idx = torch.tensor([[max(j - d, 0) for j in range(NCOEF)] for d in (0, 1, 2, 3)], device=device)
    fac = torch.tensor([[float(math.perm(j, d)) if j >= d else 0.0 for j in range(NCOEF)] for d in (0, 1, 2, 3)],
                       **opts)
    n = cfg.samples_per_piece
    trap = torch.tensor([0.5 if j in (0, n - 1) else 1.0 for j in range(n)], **opts) / (n - 1)
    pieces = torch.arange(num_pieces, device=device)
    last = (pieces == num_pieces - 1).to(dtype)
    return k.view(NCOEF, 9), k_dot.view(NCOEF, 9), idx, fac, trap, torch.arange(NCOEF, **opts), pieces, last


def _cubed_excess_and_slope(sq: Tensor, limit_sq: float) -> tuple[Tensor, Tensor]:
    """max(0, sq - limit)^3 and its derivative in sq."""
    r = (sq - limit_sq).clamp(min=0.0)
    r2 = r * r
    return r2 * r, 3.0 * r2


def cost_and_grad(x: Tensor, problem: PlanProblem, cfg: CostConfig, num_pieces: int) -> tuple[Tensor, Tensor]:
    """(B,) cost and its exact gradient (B, 4M - 3), by hand (the same cost as :func:`total_cost`).

    Every term's partial derivatives in the coefficients c (B, M, 6, 3) and durations T (B, M) are
    summed, then mapped to waypoints and durations by :func:`minco_adjoint`, then to tau."""
    b, m = x.shape[0], num_pieces
    kq = 3 * (m - 1)
    tau = x[:, kq:]
    dur = tau_to_duration(tau)
    traj, factors = minco_jerk_factored(problem.start_pva, problem.end_pva, x[:, :kq].view(b, m - 1, 3), dur)
    c = traj.coeffs
    frac, _, t_track, decay = _constants(cfg, dur.dtype, dur.device)
    k_jerk, k_jerk_dot, idx, fac, trap, exps, pieces, last = _grad_constants(cfg, m, dur.dtype, dur.device)

    # Jerk energy: E = sum_pieces c345^T Q(T) c345 per axis, dE/dc345 = 2 Q c345, dE/dT = c^T Q' c.
    t_pow = dur.unsqueeze(-1) ** exps  # (B, M, 6)
    q = (t_pow @ k_jerk).view(b, m, 3, 3)
    q_dot = (t_pow @ k_jerk_dot).view(b, m, 3, 3)
    c345 = c[:, :, 3:]  # (B, M, 3, 3): power, axis
    qc = q @ c345
    jerk = (c345 * qc).sum((1, 2, 3))
    g_c = torch.cat((torch.zeros_like(c[:, :, :3]), 2.0 * qc), 2)
    g_t = (c345 * (q_dot @ c345)).sum((2, 3))

    over = (dur.sum(-1) - cfg.nominal_duration_s).clamp(min=0.0)
    time = cfg.time_weight * over**2
    g_t = g_t + (2.0 * cfg.time_weight * over).unsqueeze(-1)

    # Speed and acceleration at n samples per piece: derivatives 1..3 by one batched matmul.
    n = frac.shape[0]
    local = dur.unsqueeze(-1) * frac  # (B, M, n)
    powers = local.unsqueeze(-1) ** exps  # (B, M, n, 6)
    basis = powers[..., idx[1:]] * fac[1:]  # (B, M, n, 3, 6): derivative 1, 2, 3 of t^k
    deriv = (basis.reshape(b, m, 3 * n, NCOEF) @ c).view(b, m, n, 3, 3)
    vel, acc, jrk = deriv.unbind(-2)
    weight = trap * dur.unsqueeze(-1)  # (B, M, n) trapezoid weights, s
    h_v, dh_v = _cubed_excess_and_slope((vel**2).sum(-1), cfg.max_speed_mps**2)
    h_a, dh_a = _cubed_excess_and_slope((acc**2).sum(-1), cfg.max_acc_mps2**2)
    speed = cfg.speed_weight * (weight * h_v).sum((1, 2))
    accel = cfg.acc_weight * (weight * h_a).sum((1, 2))
    g_vel = (2.0 * cfg.speed_weight * weight * dh_v).unsqueeze(-1) * vel  # (B, M, n, 3)
    g_acc = (2.0 * cfg.acc_weight * weight * dh_a).unsqueeze(-1) * acc
    g_va = torch.stack((g_vel, g_acc), 3)  # (B, M, n, 2, 3)
    g_c = g_c + basis[..., :2, :].reshape(b, m, 2 * n, NCOEF).transpose(-1, -2) @ g_va.reshape(b, m, 2 * n, 3)
    # dT: through the weights (explicit T) and through the sample times T * frac.
    g_t = g_t + (trap * (cfg.speed_weight * h_v + cfg.acc_weight * h_a)).sum(-1)
    g_t = g_t + (((g_vel * acc).sum(-1) + (g_acc * jrk).sum(-1)) * frac).sum(-1)

    # Tracking: position at the global times t_k (clamped to the end), piece by lookup.
    k = cfg.tracking_samples
    ends = dur.cumsum(-1)
    t = torch.minimum(t_track.expand(b, k), ends[:, -1:])
    piece = torch.searchsorted(ends.contiguous(), t.contiguous()).clamp(max=m - 1)  # (B, k)
    onehot = (piece.unsqueeze(-1) == pieces).to(dur.dtype)  # (B, k, M)
    loc = t - ((ends - dur).unsqueeze(1) * onehot).sum(-1)
    c_k = (onehot @ c.reshape(b, m, 6 * 3)).view(b, k, NCOEF, 3)
    pw = loc.unsqueeze(-1) ** exps  # (B, k, 6)
    b01 = pw[..., idx[:2]] * fac[:2]  # (B, k, 2, 6): t^k and its derivative
    pv = b01 @ c_k  # (B, k, 2, 3)
    pos, pvel = pv[:, :, 0], pv[:, :, 1]
    rel = pos[..., :2] - problem.target_w[:, :k, :2]
    rho = torch.sqrt((rel**2).sum(-1) + cfg.distance_smoothing_m**2)
    dist_err = rho - problem.distance_m.unsqueeze(-1)
    h_d, dh_d = _cubed_excess_and_slope(dist_err**2, cfg.distance_tol_m**2)
    z_err = pos[..., 2] - problem.focus_z_m[:, :k]
    h_z, dh_z = _cubed_excess_and_slope(z_err**2, cfg.height_tol_m**2)
    distance = cfg.distance_weight * (decay * h_d).sum(-1)
    height = cfg.height_weight * (decay * h_z).sum(-1)
    g_rho = cfg.distance_weight * decay * dh_d * 2.0 * dist_err / rho
    g_pos = torch.cat((g_rho.unsqueeze(-1) * rel, (cfg.height_weight * decay * dh_z * 2.0 * z_err).unsqueeze(-1)), -1)
    # dJ/dc of piece i: sum over the samples in piece i of t^k (x) dJ/dpos.
    w = onehot.unsqueeze(-1) * b01[:, :, 0].unsqueeze(2)  # (B, k, M, 6)
    g_c = g_c + (w.reshape(b, k, m * NCOEF).transpose(1, 2) @ g_pos).view(b, m, NCOEF, 3)
    # Local time t - sum_{l < piece} T_l (d/dT_l = -1), or T_last where clamped (d/dT_last = 1).
    g_loc = (g_pos * pvel).sum(-1)  # (B, k)
    lower = (pieces < piece.unsqueeze(-1)).to(dur.dtype)
    clamped = (t_track.expand(b, k) >= ends[:, -1:]).unsqueeze(-1)
    g_t = g_t + (g_loc.unsqueeze(-1) * torch.where(clamped, last, -lower)).sum(1)

    g_q, g_t_implicit = minco_adjoint(traj, factors, g_c)
    g_tau = (g_t + g_t_implicit) * _tau_derivative(tau)
    f = jerk + time + speed + accel + distance + height
    return f, torch.cat((g_q.reshape(b, kq), g_tau), -1)
