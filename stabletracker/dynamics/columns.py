"""Helpers the batched step is written with: vectors as tuples of (N,) component columns
(``Parts``), constant small matrices applied as weighted sums, and the straight-through clamp."""

from __future__ import annotations

import torch
from torch import Tensor

from stabletracker.dynamics.rotations import Parts


def clamp_straight_through(x: Tensor, lo: Tensor | float, hi: Tensor | float) -> Tensor:
    """Clamp in the forward pass, identity in the backward pass.

    Written as clamp + (x - x.detach()) rather than x + (clamp - x).detach(): the latter rounds
    for large |x| (float32 1e9 clamped to [0, 5] gave 0.0); here the forward value is exact.
    """
    return torch.clamp(x.detach(), lo, hi) + (x - x.detach())


def const_matvec(matrix: list[list[float]], cols: Parts) -> Parts:
    """``matrix @ vec`` for a small constant matrix (Python floats) and a vector given as parts.

    Written as explicit weighted sums rather than a matmul so that torch.compile fuses the
    whole control step into one loop (a matmul is an opaque library call that splits fusion).
    """
    out = []
    for row in matrix:
        acc = None
        for w, c in zip(row, cols, strict=True):
            if w != 0.0:
                acc = c * w if acc is None else acc + c * w
        out.append(acc if acc is not None else torch.zeros_like(cols[0]))
    return tuple(out)


def columns(parts: Parts) -> Tensor:
    """Stack (N,) parts into an (N, k) tensor stored column-major (strides (1, N)).

    Why: the step reads each component as a contiguous (N,) column, which lets the compiled
    kernel use SIMD loads; with row-major (N, 3) storage every load is strided and the loop
    stays scalar (measured 2-3x slower). To callers it is an ordinary (N, k) tensor.
    """
    return torch.stack(parts, dim=0).transpose(0, 1)
