"""The counter-based generator's exact numbers (task/noise.py): SplitMix64 as published, the
documented counter layout and uniform grid, Box-Muller on the documented lane pairs, the fork's
keys, the pinned keys of ``key_of``, and the one-line refusals. Every stream of every run is a
function of these numbers, so they may not change (the module says so); a pure-Python reference
(integers modulo 2^64, no torch) is the independent check. Mutation gaps of the sensing group."""

from __future__ import annotations

import hashlib
import math

import pytest
import torch

from stabletracker.task.noise import fork, key_of, normal, uniform

MASK = (1 << 64) - 1
GAMMA, MIX1, MIX2 = 0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB


def _signed(x: int) -> int:
    return x - (1 << 64) if x >= 1 << 63 else x


def _ref_mix(x: int) -> int:
    """SplitMix64's finaliser on an unsigned 64-bit integer."""
    x &= MASK
    x = ((x ^ (x >> 30)) * MIX1) & MASK
    x = ((x ^ (x >> 27)) * MIX2) & MASK
    return x ^ (x >> 31)


def _ref_uniform(key: int, step: int, stream: int, lane: int) -> float:
    """The module docstring's formula: mix(mix(key) + ((4 t + stream) 8 + lane) gamma), top 53
    bits, half a unit in the last place up."""
    counter = (step * 4 + stream) * 8 + lane
    x = _ref_mix((_ref_mix(key) + counter * GAMMA) & MASK)
    return (float(x >> 11) + 0.5) * 2.0**-53


def _ref_normal(key: int, step: int, stream: int, count: int) -> list[float]:
    pairs = (count + 1) // 2
    u = [_ref_uniform(key, step, stream, lane) for lane in range(2 * pairs)]
    r = [math.sqrt(-2.0 * math.log(u[i])) for i in range(pairs)]
    theta = [2.0 * math.pi * u[pairs + i] for i in range(pairs)]
    return ([r[i] * math.cos(theta[i]) for i in range(pairs)] + [r[i] * math.sin(theta[i]) for i in range(pairs)])[
        :count
    ]


# Keys across the int64 range (negative, zero, large) and steps past zero.
KEYS = [0, 1, -1, 123456789, -(2**63), 2**63 - 1, key_of("test")]
STEPS = [0, 1, 7, 1000, 3, 0, 12345]


def test_the_mix_is_splitmix64_as_published() -> None:
    # SplitMix64 seeded with 0 (Steele, Lea and Flood 2014; Vigna's splitmix64.c) outputs
    # mix(1 gamma), mix(2 gamma), mix(3 gamma) first. fork(key, 1) is mix(key + MIX2), so the keys
    # i gamma - MIX2 reach exactly those points.
    published = [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F]
    keys = torch.tensor([_signed((i * GAMMA - MIX2) & MASK) for i in (1, 2, 3)], dtype=torch.int64)
    assert fork(keys, 1).tolist() == [_signed(p) for p in published]


def test_uniforms_are_the_documented_formula_bit_for_bit() -> None:
    key, step = torch.tensor(KEYS, dtype=torch.int64), torch.tensor(STEPS, dtype=torch.int64)
    for stream in range(4):
        got = uniform(key, step, stream, 8)
        want = [
            [_ref_uniform(k & MASK, t, stream, lane) for lane in range(8)] for k, t in zip(KEYS, STEPS, strict=True)
        ]
        assert got.dtype == torch.float64 and got.tolist() == want, stream
    # Fewer lanes are the first lanes of the same numbers (a lane does not depend on how many are drawn).
    assert torch.equal(uniform(key, step, 2, 3), uniform(key, step, 2, 8)[:, :3])


def test_the_uniform_grid_is_53_bits_and_never_reaches_0_or_1() -> None:
    # Values are (k + 1/2) 2^-53 for a 53-bit integer k: exactly so below 1/2, with odd k among them
    # (the lowest of the 53 bits is used), and never 0 or 1.
    key = torch.tensor(KEYS, dtype=torch.int64)
    u = uniform(key, torch.tensor(STEPS), 0, 8)
    grid = u * 2.0**53 - 0.5  # an integer where u < 0.5 (exact there: no rounding below 2^52)
    low = u < 0.5
    assert low.any() and torch.equal(grid[low], grid[low].round())
    assert (grid[low] % 2 == 1).any()  # odd grid points occur: all 53 bits are used
    assert 0 < u.min() and u.max() < 1


@pytest.mark.parametrize("count", [1, 2, 3, 4, 6, 8])
def test_normals_are_box_muller_on_the_documented_lane_pairs(count: int) -> None:
    """Normal i (i < pairs) is r_i cos(theta_i), normal pairs + i is r_i sin(theta_i), with r from
    lane i and theta from lane pairs + i; 8 normals use all 8 lanes."""
    key, step = torch.tensor(KEYS, dtype=torch.int64), torch.tensor(STEPS, dtype=torch.int64)
    got = normal(key, step, 3, count)
    assert got.shape == (len(KEYS), count)
    for row, k, t in zip(got.tolist(), KEYS, STEPS, strict=True):
        assert row == pytest.approx(_ref_normal(k & MASK, t, 3, count), rel=1e-12, abs=1e-12)


def test_a_fork_is_mix_of_key_plus_branch_times_mix2() -> None:
    key = torch.tensor(KEYS, dtype=torch.int64)
    for branch in (1, 2, 3, 7, 11, 12, 13, 2**63, 2**64 + 5):
        want = [_signed(_ref_mix((k + branch * MIX2) & MASK)) for k in KEYS]
        assert fork(key, branch).tolist() == want, branch
    # A forked family's numbers are not the key's own.
    assert not torch.equal(
        uniform(fork(key, 1), torch.zeros_like(key), 0, 8), uniform(key, torch.zeros_like(key), 0, 8)
    )


def test_keys_of_parts_are_pinned() -> None:
    """``key_of`` promises the same key in every process and Python version: blake2b-64 of the
    parts' repr, little-endian, signed. The literals are the keys every past run used."""
    assert key_of("eval", 0, "spec") == 7818494876497597145
    assert key_of(1) == 3390214401120528442
    digest = hashlib.blake2b(repr(("test",)).encode(), digest_size=8).digest()
    assert key_of("test") == int.from_bytes(digest, "little", signed=True)


@pytest.mark.parametrize(("stream", "lanes"), [(4, 2), (-1, 2), (0, 0), (0, 9), (4, 0), (5, 8)])
def test_out_of_range_streams_and_lanes_are_one_line_errors(stream: int, lanes: int) -> None:
    key = torch.zeros(2, dtype=torch.int64)
    with pytest.raises(ValueError) as info:
        uniform(key, key, stream, lanes)
    assert str(info.value) == "need 0 <= stream < 4 and 0 < lanes <= 8"


def test_the_edges_of_the_ranges_are_accepted() -> None:
    key = torch.zeros(2, dtype=torch.int64)
    assert uniform(key, key, 3, 8).shape == (2, 8) and uniform(key, key, 0, 1).shape == (2, 1)
    assert normal(key, key, 3, 8).shape == (2, 8)


def test_a_fork_branch_below_1_is_refused_by_name() -> None:
    for branch in (0, -3):
        with pytest.raises(ValueError) as info:
            fork(torch.zeros(2, dtype=torch.int64), branch)
        assert str(info.value) == "fork branch must be >= 1"
