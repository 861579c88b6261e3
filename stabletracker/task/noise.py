"""Counter-based random numbers per agent: the observation noise of agent i at step t is a pure
function of (its key, t, stream), so a run draws the same noise whether it is simulated alone or
inside any batch, and a step needs no generator state beyond the counters in ``TaskState``.

The generator is SplitMix64's finaliser (Steele, Lea and Flood 2014) applied to
``mix(key) + ((4 t + stream) 8 + lane) * golden_gamma``: the key is scrambled first so that
neighbouring keys (agents i and i + 1) do not share counters, then every (step, stream, lane)
of one key is its own point of the Weyl sequence SplitMix64 walks. Uniforms take the top 53
bits; normals come from Box-Muller on pairs of lanes. Integer arithmetic in torch wraps modulo
2^64, which is what the mix needs; right shifts are made logical with a mask (torch shifts int64
arithmetically).
"""

from __future__ import annotations

import hashlib
import math

import torch
from torch import Tensor

# SplitMix64 constants, written as signed int64 (torch has no uint64 arithmetic on CPU).
_GOLDEN_GAMMA = 0x9E3779B97F4A7C15 - (1 << 64)
_MIX1 = 0xBF58476D1CE4E5B9 - (1 << 64)
_MIX2 = 0x94D049BB133111EB - (1 << 64)
# Draws per agent and step: 0 = the step's observation, 1 = a reset's observation, 2 = the target
# sensor (task/sensing.py), 3 = the own-state estimate (task/estimator.py). Fixed at 4: it is part
# of every counter, so changing it would change every existing stream's numbers; more families of
# streams come from :func:`fork`.
_STREAMS = 4
_LANES = 8  # numbers per draw at most


def _shr(x: Tensor, k: int) -> Tensor:
    """Logical right shift of int64 by ``k`` bits."""
    return torch.bitwise_and(torch.bitwise_right_shift(x, k), (1 << (64 - k)) - 1)


def _mix(x: Tensor) -> Tensor:
    x = torch.bitwise_xor(x, _shr(x, 30)) * _MIX1
    x = torch.bitwise_xor(x, _shr(x, 27)) * _MIX2
    return torch.bitwise_xor(x, _shr(x, 31))


def uniform(key: Tensor, step: Tensor, stream: int, lanes: int) -> Tensor:
    """(N, lanes) float64 uniforms in (0, 1) for agents with int64 ``key`` (N,) at ``step`` (N,)."""
    if not (0 <= stream < _STREAMS and 0 < lanes <= _LANES):
        raise ValueError(f"need 0 <= stream < {_STREAMS} and 0 < lanes <= {_LANES}")
    lane = torch.arange(lanes, device=key.device, dtype=torch.int64)
    counter = ((step * _STREAMS + stream) * _LANES).unsqueeze(-1) + lane
    x = _mix(_mix(key).unsqueeze(-1) + counter * _GOLDEN_GAMMA)
    # Top 53 bits -> [0, 1), then half a unit in the last place up: never exactly 0 (log in Box-Muller).
    return (_shr(x, 11).double() + 0.5) * 2.0**-53


def normal(key: Tensor, step: Tensor, stream: int, count: int) -> Tensor:
    """(N, count) float64 standard normals (Box-Muller on pairs of uniform lanes)."""
    pairs = (count + 1) // 2
    u = uniform(key, step, stream, 2 * pairs)
    r = torch.sqrt(-2.0 * torch.log(u[:, :pairs]))
    theta = 2.0 * math.pi * u[:, pairs:]
    return torch.cat((r * torch.cos(theta), r * torch.sin(theta)), dim=-1)[:, :count]


def fork(key: Tensor, branch: int) -> Tensor:
    """(N,) int64 keys of an independent family of streams (``branch`` >= 1): every stream of
    ``fork(key, b)`` is a fresh sequence, and ``key``'s own streams keep their numbers. For draws
    that need more lanes or streams than one key offers (the estimator's start, its attitude and
    gyro noise)."""
    if branch < 1:
        raise ValueError("fork branch must be >= 1")
    # Scrambling key + branch * MIX2 (odd) lands far from key's own Weyl points for every branch.
    offset = (branch * _MIX2) % (1 << 64)
    return _mix(key + (offset - (1 << 64) if offset >= 1 << 63 else offset))  # as a signed int64


def key_of(*parts: object) -> int:
    """A stable int64 key from any printable parts (e.g. an evaluation seed and a run's spec):
    the same parts give the same key in every process and Python version."""
    digest = hashlib.blake2b(repr(parts).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little", signed=True)
