"""Minimum-jerk MINCO trajectories (Wang et al. 2022), batched over agents in torch.

A trajectory of M quintic pieces ``p_i(t) = sum_k c_ik t^k`` (local time t in [0, T_i]) through
M - 1 interior waypoints q_j, with fixed start and end position, velocity and acceleration. For
the jerk (s = 3) case, the minimum-energy spline has pieces of degree 2s - 1 = 5 that are
continuous up to the 2s - 2 = 4th derivative at every interior waypoint; these conditions and the
boundary conditions form a square linear system of 6M equations in the 6M coefficients:

    rows 0..2          c_0 derivatives 0, 1, 2 at t = 0            = start p, v, a
    joint j (6 rows)   p_j(T_j)                                    = q_j
                       p_j^(d)(T_j) - p_{j+1}^(d)(0), d = 0..4     = 0
    last 3 rows        p_{M-1}^(d)(T_{M-1}), d = 0, 1, 2           = end p, v, a

The matrix is banded (each row touches at most two neighbouring pieces). For the handful of pieces
a planner uses (6M = 30 for M = 5), a batched dense LU solve in torch is faster than a Python
banded solver and gives exact gradients with respect to waypoints and durations through autograd.
Coefficient tensors are (B, M, 6, 3): agent, piece, power (ascending), axis.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import torch
from torch import Tensor

DEGREE = 5
NCOEF = DEGREE + 1


def _falling(k: int, d: int) -> float:
    """k! / (k - d)!: the factor of t^(k-d) in the d-th derivative of t^k (0 when d > k)."""
    return float(math.perm(k, d)) if d <= k else 0.0


@lru_cache(maxsize=16)
def _layout(num_pieces: int) -> tuple[list[int], list[tuple[int, int, int]], list[int], list[float]]:
    """Sparsity of the MINCO matrix for M pieces (flat indices into the 6M x 6M matrix).

    Returns (duration-dependent flat indices, their (piece, derivative, power) sources,
    constant flat indices, constant values).
    """
    m = num_pieces
    n = NCOEF * m
    var_idx: list[int] = []
    var_src: list[tuple[int, int, int]] = []
    const_idx: list[int] = []
    const_val: list[float] = []

    def at_end(row: int, piece: int, d: int) -> None:
        for k in range(d, NCOEF):
            var_idx.append(row * n + NCOEF * piece + k)
            var_src.append((piece, d, k))

    def at_start(row: int, piece: int, d: int, sign: float) -> None:
        const_idx.append(row * n + NCOEF * piece + d)
        const_val.append(sign * math.factorial(d))

    for d in range(3):
        at_start(d, 0, d, 1.0)
    for j in range(m - 1):
        base = 3 + 6 * j
        at_end(base, j, 0)  # waypoint
        for d in range(5):  # C0..C4 continuity
            at_end(base + 1 + d, j, d)
            at_start(base + 1 + d, j + 1, d, -1.0)
    for d in range(3):
        at_end(n - 3 + d, m - 1, d)
    return var_idx, var_src, const_idx, const_val


class MincoTrajectory(NamedTuple):
    """A batch of piecewise-quintic trajectories."""

    coeffs: Tensor  # (B, M, 6, 3), ascending powers, m / s^k
    durations_s: Tensor  # (B, M), s

    @property
    def total_duration_s(self) -> Tensor:
        """(B,) s."""
        return self.durations_s.sum(-1)

    def derivative(self, time_s: Tensor, order: int) -> Tensor:
        """Derivative ``order`` (0 = position) at global times ``time_s`` (B, K) -> (B, K, 3).

        Times are clamped to [0, total duration]; the piece lookup is discrete, the local time
        is differentiable in the durations.
        """
        durations = self.durations_s
        ends = durations.cumsum(-1)
        t = torch.minimum(time_s.clamp(min=0.0), ends[:, -1:])
        piece = torch.searchsorted(ends.detach().contiguous(), t.detach().contiguous())
        piece = piece.clamp(max=durations.shape[1] - 1)
        starts = ends - durations
        local = t - torch.gather(starts, 1, piece)
        b, k = t.shape
        c = torch.gather(self.coeffs, 1, piece.view(b, k, 1, 1).expand(b, k, NCOEF, 3))
        return poly_derivative(c, local, order)


@lru_cache(maxsize=64)
def _derivative_basis(order: int, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, Tensor]:
    """Exponents k - order and factors k!/(k-order)! for k = order..5 (cached constants)."""
    powers = range(order, NCOEF)
    return (torch.tensor([float(k - order) for k in powers], dtype=dtype, device=device),
            torch.tensor([_falling(k, order) for k in powers], dtype=dtype, device=device))


def poly_derivative(coeffs: Tensor, local_s: Tensor, order: int) -> Tensor:
    """Derivative ``order`` of quintics ``coeffs`` (..., 6, 3) at local times (...) -> (..., 3)."""
    exps, factors = _derivative_basis(order, coeffs.dtype, coeffs.device)
    basis = local_s.unsqueeze(-1) ** exps * factors  # (..., 6 - order); d/dt t^0 is masked to 0
    return (basis.unsqueeze(-1) * coeffs[..., order:, :]).sum(-2)


@lru_cache(maxsize=16)
def _system(num_pieces: int, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, ...]:
    """Cached tensors of the MINCO layout: flat indices and sources of the duration-dependent
    entries, their factorial factors, the constant part of the flattened matrix, and exponents."""
    var_idx, var_src, const_idx, const_val = _layout(num_pieces)
    n = NCOEF * num_pieces
    src = torch.tensor(var_src, device=device)
    fact = torch.tensor([_falling(k, d) for _, d, k in var_src], dtype=dtype, device=device)
    flat_const = torch.zeros(n * n, dtype=dtype, device=device).index_put(
        (torch.tensor(const_idx, device=device),), torch.tensor(const_val, dtype=dtype, device=device))
    exps = torch.arange(NCOEF, dtype=dtype, device=device)
    return torch.tensor(var_idx, device=device), src[:, 0], src[:, 2] - src[:, 1], fact, flat_const, exps


def _matrix(durations_s: Tensor) -> Tensor:
    """(B, 6M, 6M) MINCO matrix of durations (B, M)."""
    b, m = durations_s.shape
    n = NCOEF * m
    var_idx, piece, power, fact, flat_const, exps = _system(m, durations_s.dtype, durations_s.device)
    # The entry of piece i, derivative d, power k is k!/(k-d)! T_i^(k-d) (derivative d of t^k at T_i).
    t_pow = durations_s.unsqueeze(-1) ** exps  # (B, M, 6)
    values = t_pow[:, piece, power] * fact  # (B, L)
    return torch.scatter(flat_const.expand(b, -1), 1, var_idx.expand(b, -1), values).view(b, n, n)


def _rhs(start_pva: Tensor, end_pva: Tensor, waypoints_w: Tensor) -> Tensor:
    b, m1 = waypoints_w.shape[:2]
    joints = torch.cat((waypoints_w.unsqueeze(2), waypoints_w.new_zeros(b, m1, 5, 3)), 2)
    return torch.cat((start_pva, joints.reshape(b, 6 * m1, 3), end_pva), 1)


def minco_jerk(start_pva: Tensor, end_pva: Tensor, waypoints_w: Tensor, durations_s: Tensor) -> MincoTrajectory:
    """The minimum-jerk trajectory through the waypoints.

    Args:
        start_pva: (B, 3, 3) start position, velocity, acceleration (rows), m, m/s, m/s^2.
        end_pva: (B, 3, 3) end position, velocity, acceleration.
        waypoints_w: (B, M - 1, 3) interior waypoints, m (M - 1 may be 0).
        durations_s: (B, M) positive piece durations, s.
    """
    b, m = durations_s.shape
    coeffs = torch.linalg.solve(_matrix(durations_s), _rhs(start_pva, end_pva, waypoints_w))
    return MincoTrajectory(coeffs.view(b, m, NCOEF, 3), durations_s)


class MincoFactors(NamedTuple):
    """The LU factors of a batch of MINCO matrices, kept for the adjoint solve of the gradient."""

    lu: Tensor  # (B, 6M, 6M)
    pivots: Tensor  # (B, 6M)


def minco_jerk_factored(start_pva: Tensor, end_pva: Tensor, waypoints_w: Tensor,
                        durations_s: Tensor) -> tuple[MincoTrajectory, MincoFactors]:
    """:func:`minco_jerk` (no autograd needed) that also returns the LU factors of its matrix."""
    b, m = durations_s.shape
    lu, pivots = torch.linalg.lu_factor(_matrix(durations_s))
    coeffs = torch.linalg.lu_solve(lu, pivots, _rhs(start_pva, end_pva, waypoints_w))
    return MincoTrajectory(coeffs.view(b, m, NCOEF, 3), durations_s), MincoFactors(lu, pivots)


def minco_adjoint(traj: MincoTrajectory, factors: MincoFactors, grad_coeffs: Tensor) -> tuple[Tensor, Tensor]:
    """Gradient of a cost through the MINCO map, given its partial ``grad_coeffs`` (B, M, 6, 3).

    With A(T) c = b(q) (Wang et al. 2022, sec. V): G = A^-T dJ/dc, dJ/dq_j = G at the waypoint
    row of joint j, dJ/dT_i = -G^T (dA/dT_i) c; dA/dT_i has the entries k!/(k-d)! (k-d) T_i^(k-d-1)
    where A has k!/(k-d)! T_i^(k-d). Returns dJ/dq (B, M - 1, 3) and the implicit dJ/dT (B, M).
    """
    b, m = traj.durations_s.shape
    n = NCOEF * m
    var_idx, piece, power, fact, _, exps = _system(m, traj.durations_s.dtype, traj.durations_s.device)
    g = torch.linalg.lu_solve(factors.lu, factors.pivots, grad_coeffs.reshape(b, n, 3), adjoint=True)
    d_wp = g[:, 3 : 3 + 6 * (m - 1) : 6]
    rows, cols = var_idx // n, var_idx % n
    t_pow = traj.durations_s.unsqueeze(-1) ** (exps - 1).clamp(min=0)  # T^(p-1); p = 0 gets factor 0
    d_values = t_pow[:, piece, power] * (fact * power)  # (B, L)
    gc = (g[:, rows] * traj.coeffs.reshape(b, n, 3)[:, cols]).sum(-1)  # (B, L)
    d_dur = -torch.zeros_like(traj.durations_s).index_add(1, piece, d_values * gc)
    return d_wp, d_dur


def jerk_energy(traj: MincoTrajectory) -> Tensor:
    """(B,) integral of |jerk|^2 over the whole trajectory, m^2/s^5.

    With jerk 6 c3 + 24 c4 t + 60 c5 t^2 on a piece of duration T the integral is
    36 c3^2 T + 144 c3.c4 T^2 + (192 c4^2 + 240 c3.c5) T^3 + 720 c4.c5 T^4 + 720 c5^2 T^5.
    """
    c3, c4, c5 = traj.coeffs[:, :, 3], traj.coeffs[:, :, 4], traj.coeffs[:, :, 5]
    t = traj.durations_s
    dot = lambda a, b: (a * b).sum(-1)  # noqa: E731
    per_piece = (36 * dot(c3, c3) * t + 144 * dot(c3, c4) * t**2
                 + (192 * dot(c4, c4) + 240 * dot(c3, c5)) * t**3
                 + 720 * dot(c4, c5) * t**4 + 720 * dot(c5, c5) * t**5)
    return per_piece.sum(-1)


def quintic_hermite(start_pva: Tensor, end_pva: Tensor, duration_s: Tensor) -> Tensor:
    """The unique quintic (..., 6, 3) with the given start/end p, v, a (..., 3, 3) over T (...).

    Closed form with dp = p1 - p0 - v0 T - a0 T^2 / 2, dv = v1 - v0 - a0 T, da = a1 - a0:
    c3 = (10 dp - 4 dv T + da T^2 / 2) / T^3, c4 = (-15 dp + 7 dv T - da T^2) / T^4,
    c5 = (6 dp - 3 dv T + da T^2 / 2) / T^5.
    """
    p0, v0, a0 = start_pva.unbind(-2)
    p1, v1, a1 = end_pva.unbind(-2)
    t = duration_s.unsqueeze(-1)
    dp = p1 - p0 - v0 * t - 0.5 * a0 * t**2
    dv = v1 - v0 - a0 * t
    da = a1 - a0
    c3 = (10 * dp - 4 * dv * t + 0.5 * da * t**2) / t**3
    c4 = (-15 * dp + 7 * dv * t - da * t**2) / t**4
    c5 = (6 * dp - 3 * dv * t + 0.5 * da * t**2) / t**5
    return torch.stack((p0, v0, 0.5 * a0, c3, c4, c5), -2)
