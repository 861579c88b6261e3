"""A batched L-BFGS: B independent problems minimised in lock-step, one per agent.

Every agent keeps its own curvature history (memory 16), step length and stopping state; a
stopped agent's variables are frozen while the others go on (their cost is still evaluated,
which costs little: the work is Python-dispatch bound, not arithmetic bound). The line search is
a backtracking Armijo search (halving, up to ``max_linesearch`` trials); a curvature pair with
s.y <= 0 is skipped, so the inverse-Hessian estimate stays positive definite.

Stopping, per agent (the tolerances are ours, set for costs of order 1..100):
- converged: |g|_inf <= ``grad_tol``, or the relative decrease over the last ``past`` iterations
  is below ``delta`` ((f_{k-past} - f_k) / max(1, |f_k|) < delta), as in lbfgs-lite;
- stalled: no Armijo step found (usually round-off at the optimum); the iterate is kept;
- max_iter: ``max_iterations`` reached; the last iterate is kept.
An agent whose cost is non-finite at the start is not optimised at all.
"""

from __future__ import annotations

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
    armijo_c1: float = 1e-4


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


def _evaluate(fun: ValueAndGrad, x: Tensor, mask: Tensor, f: Tensor, g: Tensor) -> tuple[Tensor, Tensor]:
    """Cost and gradient of the agents in ``mask`` only (the others keep ``f``, ``g``): once most
    agents have stopped, the stragglers are solved on a small batch."""
    idx = mask.nonzero().squeeze(-1)
    f_sub, g_sub = fun(x[idx], idx)
    return f.index_put((idx,), f_sub), g.index_put((idx,), g_sub)


def lbfgs(fun: ValueAndGrad, x0: Tensor, cfg: LbfgsConfig | None = None,
          history: History | None = None) -> LbfgsResult:
    """Minimise B independent costs from ``x0`` (B, n); ``fun(x_sub, idx)`` returns the costs
    (b,) and gradients (b, n) of the agents ``idx`` (b,) at their variables ``x_sub`` (b, n).

    ``history`` (from a previous result on a nearby problem) seeds the inverse-Hessian estimate:
    a replan differs from the last one by 50 ms, so its curvature is nearly the same."""
    cfg = cfg or LbfgsConfig()
    b, n = x0.shape
    x = x0.detach()
    f, g = fun(x, torch.arange(b, device=x.device))
    evals = 1
    if history is None:
        history = History(x.new_zeros(b, cfg.memory, n), x.new_zeros(b, cfg.memory, n), x.new_zeros(b, cfg.memory))
    s_hist, y_hist, rho = history
    f_past = f.unsqueeze(-1).expand(b, cfg.past).clone()  # f at the last `past` iterations
    iterations = torch.zeros(b, dtype=torch.long, device=x.device)
    converged = torch.isfinite(f) & (g.abs().amax(-1) <= cfg.grad_tol)
    stalled = torch.zeros(b, dtype=torch.bool, device=x.device)
    active = torch.isfinite(f) & torch.isfinite(g).all(-1) & ~converged
    filled = int((rho > 0).sum(-1).max()) if b else 0  # newest slots that may hold pairs
    while bool(active.any()) and int(iterations.max()) < cfg.max_iterations:
        d = _two_loop(g, s_hist, y_hist, rho, filled)
        slope = (g * d).sum(-1)
        bad = ~(slope < 0)  # not a descent direction (round-off): restart from -g
        d = torch.where(bad.unsqueeze(-1), -g / g.norm(dim=-1, keepdim=True).clamp(min=1.0), d)
        slope = (g * d).sum(-1)
        step = torch.ones(b, dtype=x.dtype, device=x.device)
        pending = active.clone()
        x_new, f_new, g_new = x, f, g
        for _ in range(cfg.max_linesearch):
            x_try = x + step.unsqueeze(-1) * d
            f_try, g_try = _evaluate(fun, x_try, pending, f, g)
            evals += 1
            ok = pending & torch.isfinite(f_try) & (f_try <= f + cfg.armijo_c1 * step * slope)
            x_new = torch.where(ok.unsqueeze(-1), x_try, x_new)
            f_new = torch.where(ok, f_try, f_new)
            g_new = torch.where(ok.unsqueeze(-1), g_try, g_new)
            pending = pending & ~ok
            if not bool(pending.any()):
                break
            step = torch.where(pending, 0.5 * step, step)
        moved = active & ~pending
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
        active = moved & ~done & (iterations < cfg.max_iterations)
    return LbfgsResult(x, f, iterations, converged, stalled, evals, History(s_hist, y_hist, rho))
