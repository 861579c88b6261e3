"""A batched L-BFGS: B independent problems minimised in lock-step, one per agent.

Every agent keeps its own curvature history (memory 16), step length and stopping state; a
stopped agent's variables are frozen while the others go on (only the agents still searching
are evaluated, so the stragglers run on a small batch). The search direction -H g comes from the
compact representation of the L-BFGS matrix (:func:`_compact_direction`, a dozen batched ops);
the two-loop recursion (:func:`_two_loop`) gives the same matrix and is kept as the reference.

The line search is the one of lbfgs-lite, which Elastic Tracker uses: Lewis & Overton's weak-Wolfe
bracketing (2013). From step 1, a step that fails the sufficient decrease (Armijo) test
``f(x + a d) <= f + c1 a g.d`` (or gives a non-finite cost) becomes the bracket's upper end ``nu``; a
step that passes it but fails the curvature test ``g(x + a d).d >= c2 g.d`` its lower end ``mu``; the
next trial is (mu + nu) / 2 once an upper end exists, 2 a before. A step passing both is taken.
Curvature pairs from weak-Wolfe steps have s.y >= (c2 - 1) a g.d > 0, which the halving search
(Armijo only) did not guarantee. A pair with s.y <= 0 (possible only after the fallback step
below) is still skipped, so the inverse-Hessian estimate stays positive definite. Where
``max_linesearch`` trials pass without a Wolfe step, the last Armijo step (``mu``) is taken if
there is one (lbfgs-lite would stop with an error there).

Stopping, per agent (the tolerances are ours, set for costs of order 1..100):
- converged: |g|_inf <= ``grad_tol``, or the relative decrease over the last ``past`` iterations
  is below ``delta`` ((f_{k-past} - f_k) / max(1, |f_k|) < delta), as in lbfgs-lite;
- stalled: no Armijo step found in ``max_linesearch`` trials (usually round-off at the optimum);
  the iterate is kept;
- max_iter: ``max_iterations`` reached; the last iterate is kept.
An agent whose cost is non-finite at the start is not optimised at all.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

ValueAndGrad = Callable[[Tensor, Tensor], tuple[Tensor, Tensor]]


@dataclass(frozen=True)
class LbfgsConfig:
    memory: int = 16
    max_iterations: int = 1000
    grad_tol: float = 1e-4
    delta: float = 1e-4
    past: int = 3
    max_linesearch: int = 30
    armijo_c1: float = 1e-4  # sufficient decrease (lbfgs-lite's f_dec_coeff)
    wolfe_c2: float = 0.9  # curvature (lbfgs-lite's s_curv_coeff)
    max_step: float = 1e20  # largest trial step (lbfgs-lite's max_step)


class History(NamedTuple):
    """Curvature pairs per agent, newest last; rho = 1 / s.y, 0 marks an empty slot."""

    s: Tensor  # (B, m, n)
    y: Tensor  # (B, m, n)
    rho: Tensor  # (B, m)


class LbfgsResult(NamedTuple):
    x: Tensor  # (B, n) final iterate
    f: Tensor  # (B,) its cost
    iterations: Tensor  # (B,) long, iterations taken
    converged: Tensor  # (B,) bool, a convergence test passed
    stalled: Tensor  # (B,) bool, the line search found no decrease
    evaluations: int  # batched cost evaluations
    history: History  # the final curvature pairs (to warm-start a nearby problem)
    agent_evaluations: Tensor  # (B,) long, cost evaluations of each agent (the start included)
    finished_s: Tensor  # (B,) float64, wall time from the call until the agent stopped, s


def _two_loop(g: Tensor, s_hist: Tensor, y_hist: Tensor, rho: Tensor, filled: int) -> Tensor:
    """-H g by the two-loop recursion; history (B, m, n), newest last; rho = 0 marks empty.
    Only the newest ``filled`` slots can hold pairs (none older were ever written)."""
    q = g
    m = s_hist.shape[1]
    first = m - min(filled, m)
    alphas = []
    for i in range(m - 1, first - 1, -1):
        a = rho[:, i] * (s_hist[:, i] * q).sum(-1)
        alphas.append(a)
        q = q - a.unsqueeze(-1) * y_hist[:, i]
    sy = (s_hist[:, -1] * y_hist[:, -1]).sum(-1)
    yy = (y_hist[:, -1] ** 2).sum(-1)
    has = rho[:, -1] > 0
    # Initial scaling s.y / y.y (Nocedal & Wright 7.20); without history a unit-length step.
    gamma = torch.where(has, sy / yy.clamp(min=1e-300), 1.0 / g.norm(dim=-1).clamp(min=1.0))
    r = gamma.unsqueeze(-1) * q
    for i, a in zip(range(first, m), reversed(alphas), strict=True):
        beta = rho[:, i] * (y_hist[:, i] * r).sum(-1)
        r = r + (a - beta).unsqueeze(-1) * s_hist[:, i]
    return -r


def _initial_scale(g: Tensor) -> Tensor:
    """(B, 1) step scaling without history: a unit-length first step (for |g| >= 1)."""
    return 1.0 / g.norm(dim=-1, keepdim=True).clamp(min=1.0)


def _compact_direction(g: Tensor, s_hist: Tensor, y_hist: Tensor, rho: Tensor) -> Tensor:
    """-H g by the compact representation of Byrd, Nocedal & Schnabel (1994; Nocedal & Wright
    eq. 7.24): the same L-BFGS matrix as the two-loop recursion in a dozen batched ops instead of
    ~8 per stored pair (the recursion was ~30% of a straggler's iteration). With S, Y (m, n) the
    pairs (oldest first), R = triu(S Y^T), D = diag(s_i.y_i), gamma the initial scaling, p = R^-1 S g:

        H g = gamma g + S^T R^-T ((D + gamma Y Y^T) p - gamma Y g) - gamma Y^T p.

    An empty slot (zero s, y) gets R_ii = 1 and so contributes nothing."""
    empty = rho <= 0
    sy_all = s_hist @ y_hist.transpose(1, 2)  # (B, m, m): s_i . y_j
    r = torch.triu(sy_all) + torch.diag_embed(empty.to(g.dtype))
    diag = torch.diagonal(sy_all, dim1=1, dim2=2) * (~empty)
    sy = diag[:, -1]
    yy = (y_hist[:, -1] ** 2).sum(-1)
    has = ~empty[:, -1]
    # Initial scaling s.y / y.y (Nocedal & Wright 7.20); without history a unit-length step.
    gamma = torch.where(has, sy / yy.clamp(min=1e-300), 1.0 / g.norm(dim=-1).clamp(min=1.0)).view(-1, 1, 1)
    gv = g.unsqueeze(-1)  # (B, n, 1)
    sg, yg = s_hist @ gv, y_hist @ gv  # (B, m, 1)
    p = torch.linalg.solve_triangular(r, sg, upper=True)
    inner = diag.unsqueeze(-1) * p + gamma * (y_hist @ (y_hist.transpose(1, 2) @ p)) - gamma * yg
    top = torch.linalg.solve_triangular(r.transpose(1, 2), inner, upper=False)
    hg = gamma * gv + s_hist.transpose(1, 2) @ top - gamma * (y_hist.transpose(1, 2) @ p)
    return -hg.squeeze(-1)


def _evaluate(fun: ValueAndGrad, x: Tensor, mask: Tensor, f: Tensor, g: Tensor) -> tuple[Tensor, Tensor]:
    """Cost and gradient of the agents in ``mask`` only (the others keep ``f``, ``g``): once most
    agents have stopped, the stragglers are solved on a small batch."""
    if bool(mask.all()):
        return fun(x, torch.arange(x.shape[0], device=x.device))
    idx = mask.nonzero().squeeze(-1)
    f_sub, g_sub = fun(x[idx], idx)
    return f.index_put((idx,), f_sub), g.index_put((idx,), g_sub)


def _wolfe_search(fun: ValueAndGrad, x: Tensor, f: Tensor, g: Tensor, d: Tensor, slope: Tensor,
                  active: Tensor, cfg: LbfgsConfig) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, int]:
    """Batched Lewis-Overton weak-Wolfe search along ``d`` (B, n) from ``x`` with cost ``f``,
    gradient ``g`` and directional derivative ``slope`` = g.d < 0 (B,), for the ``active`` agents.
    Returns the new x, f, g (the old ones where no step was taken), which agents moved (B,) and
    how many evaluations each agent had (B,), and the number of batched evaluations."""
    b = x.shape[0]
    step = torch.ones(b, dtype=x.dtype, device=x.device)
    lo = torch.zeros_like(step)  # mu: largest step known to pass Armijo but not curvature
    hi = torch.full_like(step, torch.inf)  # nu: smallest step known to fail Armijo
    pending = active.clone()
    x_new, f_new, g_new = x, f, g
    accepted = torch.zeros_like(active)
    fallback = torch.zeros_like(active)  # holds an Armijo step (the lower end) in x_new
    evals = torch.zeros(b, dtype=torch.long, device=x.device)
    trials = 0
    for trials in range(1, cfg.max_linesearch + 1):  # noqa: B007 (the count is returned)
        x_try = x + step.unsqueeze(-1) * d
        f_try, g_try = _evaluate(fun, x_try, pending, f, g)
        evals = evals + pending.long()
        armijo = pending & torch.isfinite(f_try) & (f_try <= f + cfg.armijo_c1 * step * slope)
        curv = (g_try * d).sum(-1) >= cfg.wolfe_c2 * slope
        ok = armijo & curv
        low = armijo & ~curv
        take = armijo  # the last Armijo step: accepted, or the fallback if trials run out
        x_new = torch.where(take.unsqueeze(-1), x_try, x_new)
        f_new = torch.where(take, f_try, f_new)
        g_new = torch.where(take.unsqueeze(-1), g_try, g_new)
        accepted = accepted | ok
        fallback = fallback | low
        pending = pending & ~ok
        if not bool(pending.any()):
            break
        hi = torch.where(pending & ~armijo, step, hi)
        lo = torch.where(low, step, lo)
        bracketed = torch.isfinite(hi)
        nxt = torch.where(bracketed, 0.5 * (lo + hi), 2.0 * step).clamp(max=cfg.max_step)
        step = torch.where(pending, nxt, step)
    return x_new, f_new, g_new, active & (accepted | fallback), evals, trials


def lbfgs(fun: ValueAndGrad, x0: Tensor, cfg: LbfgsConfig | None = None,
          history: History | None = None) -> LbfgsResult:
    """Minimise B independent costs from ``x0`` (B, n); ``fun(x_sub, idx)`` returns the costs
    (b,) and gradients (b, n) of the agents ``idx`` (b,) at their variables ``x_sub`` (b, n).

    ``history`` (from a previous result on a nearby problem) seeds the inverse-Hessian estimate:
    a replan differs from the last one by 50 ms, so its curvature is nearly the same."""
    cfg = cfg or LbfgsConfig()
    tic = time.perf_counter()
    b, n = x0.shape
    x = x0.detach()
    f, g = fun(x, torch.arange(b, device=x.device))
    evals = 1
    agent_evals = torch.ones(b, dtype=torch.long, device=x.device)
    if history is None:
        history = History(x.new_zeros(b, cfg.memory, n), x.new_zeros(b, cfg.memory, n), x.new_zeros(b, cfg.memory))
    s_hist, y_hist, rho = history
    f_past = f.unsqueeze(-1).expand(b, cfg.past).clone()  # f at the last `past` iterations
    iterations = torch.zeros(b, dtype=torch.long, device=x.device)
    converged = torch.isfinite(f) & (g.abs().amax(-1) <= cfg.grad_tol)
    stalled = torch.zeros(b, dtype=torch.bool, device=x.device)
    active = torch.isfinite(f) & torch.isfinite(g).all(-1) & ~converged
    filled = int((rho > 0).sum(-1).max()) if b else 0  # newest slots that may hold pairs
    finished = torch.full((b,), time.perf_counter() - tic, dtype=torch.float64)
    while bool(active.any()) and int(iterations.max()) < cfg.max_iterations:
        d = _compact_direction(g, s_hist, y_hist, rho) if filled else -_initial_scale(g) * g
        slope = (g * d).sum(-1)
        bad = ~(slope < 0)  # not a descent direction (round-off): restart from -g
        d = torch.where(bad.unsqueeze(-1), -g / g.norm(dim=-1, keepdim=True).clamp(min=1.0), d)
        slope = (g * d).sum(-1)
        x_new, f_new, g_new, moved, used, trials = _wolfe_search(fun, x, f, g, d, slope, active, cfg)
        evals += trials
        agent_evals = agent_evals + used
        pending = active & ~moved
        stalled = stalled | (active & pending)
        s, y = x_new - x, g_new - g
        sy = (s * y).sum(-1)
        keep = moved & (sy > 1e-12 * (y**2).sum(-1).clamp(min=1e-300))
        shift = lambda h, new: torch.cat((h[:, 1:], new.unsqueeze(1)), 1)  # noqa: E731
        k3 = keep.view(b, 1, 1)
        s_hist = torch.where(k3, shift(s_hist, s), s_hist)
        y_hist = torch.where(k3, shift(y_hist, y), y_hist)
        rho = torch.where(keep.unsqueeze(-1), shift(rho, 1.0 / sy.where(keep, torch.ones_like(sy))), rho)
        x, f, g = x_new, f_new, g_new
        filled += int(bool(keep.any()))
        iterations = iterations + moved.long()
        decrease = (f_past[:, 0] - f) / f.abs().clamp(min=1.0)
        f_past = torch.where(moved.unsqueeze(-1), torch.cat((f_past[:, 1:], f.unsqueeze(-1)), 1), f_past)
        done = (g.abs().amax(-1) <= cfg.grad_tol) | ((iterations >= cfg.past) & (decrease < cfg.delta))
        converged = converged | (moved & done)
        stopped = active & ~(moved & ~done & (iterations < cfg.max_iterations))
        active = active & ~stopped
        finished = torch.where(stopped.cpu(), time.perf_counter() - tic, finished)
    return LbfgsResult(x, f, iterations, converged, stalled, evals, History(s_hist, y_hist, rho), agent_evals,
                       torch.where(active.cpu(), time.perf_counter() - tic, finished))
