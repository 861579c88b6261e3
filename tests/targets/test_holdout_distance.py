"""The held-out shape check of the random loops: its left-out variants change no decision.

``holdout_distance(xy, exact_below)`` compares the full outlines only for the mirror / rotation
variants of B and D whose cheap lower bound lies below ``exact_below``. These tests hold it to
the full comparison (``exact_below=inf`` leaves nothing out), and hold the training draws to
the accept / reject decisions they had before the bound existed.
"""

import math

import numpy as np
import pytest
import torch

import stabletracker.targets.random_paths as random_paths
from stabletracker.targets import RandomPathConfig, random_closed_splines
from stabletracker.targets.random_paths import holdout_distance
from stabletracker.targets.shapes import SplineLoop, shape_curve


def _candidates(count: int) -> list[np.ndarray]:
    """Outlines of unfiltered random loop draws (a sixth of them closer than 0.15 to B or D),
    and mirrored, rotated, scaled copies of B and D themselves (distance < 0.05)."""
    gen, cfg = torch.Generator().manual_seed(3), RandomPathConfig()
    u = np.linspace(0.0, 1.0, 513)[:-1]
    out = []
    for _ in range(count):
        loop = SplineLoop(random_paths._draw(gen, cfg)[0])
        out.append(loop(u * loop.period)[:, :2])
    for name, deg, mirror in (("B", 33.0, -1.0), ("D", -71.0, 1.0)):
        curve = shape_curve(name)
        xy = curve(np.linspace(0.0, curve.period, 601)[:-1])[:, :2]
        c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
        out.append(1.7 * (xy * [mirror, 1.0]) @ np.array([[c, s], [-s, c]]) + [4.0, -2.0])
    return out


@pytest.fixture(scope="module")
def candidates() -> list[tuple[np.ndarray, float]]:
    return [(xy, holdout_distance(xy, math.inf)) for xy in _candidates(60)]


def _hausdorff_float64(xy: np.ndarray) -> float:
    """The same quantity by brute force in float64: every variant, every point pair, no bound."""
    refs = random_paths._holdout_variants().astype(np.float64)
    cand = random_paths.normalised_outline(xy)
    d = np.linalg.norm(refs[:, :, None, :] - cand[None, None, :, :], axis=-1)  # [v, j, i]
    return float(np.maximum(d.min(axis=1).max(axis=1), d.min(axis=2).max(axis=1)).min())


def test_the_full_comparison_is_the_hausdorff_distance(candidates):
    full = np.array([d for _, d in candidates])
    brute = np.array([_hausdorff_float64(xy) for xy, _ in candidates])
    exact = brute < 0.3  # above 0.3 the radius bound may answer instead (the docstring says so)
    np.testing.assert_allclose(full[exact], brute[exact], atol=2e-5)
    assert (full[~exact] <= brute[~exact] + 2e-5).all()
    # the copies of B and D are recognised, the random loops spread over both sides of 0.15
    assert full[-2:].max() < 0.05  # off the 5 deg grid by 2 and 1 deg
    assert (full[:-2] < 0.15).sum() >= 3 and (full[:-2] >= 0.15).sum() >= 30


@pytest.mark.parametrize("exact_below", [0.1, 0.15, 0.2, 0.3])
def test_left_out_variants_change_no_decision_and_no_value_below_the_bound(candidates, exact_below):
    for xy, full in candidates:
        fast = holdout_distance(xy, exact_below)
        assert (fast >= exact_below) == (full >= exact_below)
        if full < exact_below:
            assert fast == full  # bit for bit: the same float32 numbers, a subset of them
        else:
            assert fast <= full  # what it returns instead is a lower bound


def test_a_matmul_element_does_not_depend_on_the_matrix_around_it():
    # holdout_distance builds the dot products of the variants it keeps from smaller matmuls
    # than the whole (V * n, 2) @ (2, n); that gives the same numbers only if BLAS computes each
    # element alike whatever the shapes (true of OpenBLAS's kernels; checked here).
    rng = np.random.default_rng(0)
    refs = rng.normal(size=(288, 64, 2)).astype(np.float32)
    cand = rng.normal(size=(64, 2)).astype(np.float32)
    full = (refs.reshape(-1, 2) @ cand.T).reshape(288, 64, 64)  # [v, j, i]
    keep = rng.random(288) < 0.05
    assert np.array_equal((refs[keep].reshape(-1, 2) @ cand.T).reshape(-1, 64, 64), full[keep])
    assert np.array_equal((refs[:, ::16].reshape(-1, 2) @ cand.T).reshape(288, -1, 64), full[:, ::16])
    swapped = (cand[::16] @ refs.reshape(-1, 2).T).reshape(-1, 288, 64)  # [i, v, j]
    assert np.array_equal(swapped, full[:, :, ::16].transpose(2, 0, 1))


def test_the_training_draws_keep_their_decisions(monkeypatch):
    # Candidate loops drawn per scene for seed 0 (default ranges), recorded on 2026-12-25 with the
    # comparison of every variant: the bound must not move any loop across the 0.15 line.
    tries: list[int] = []
    draw, draw_loop = random_paths._draw, random_paths._draw_loop

    def counting_draw(*args):
        tries[-1] += 1
        return draw(*args)

    def counting_draw_loop(*args):
        tries.append(0)
        return draw_loop(*args)

    monkeypatch.setattr(random_paths, "_draw", counting_draw)
    monkeypatch.setattr(random_paths, "_draw_loop", counting_draw_loop)
    random_closed_splines(32, torch.Generator().manual_seed(0), RandomPathConfig(dt_s=0.1))
    assert tries == [1, 1, 1, 1, 2, 1, 1, 1, 5, 1, 2, 1, 1, 1, 1, 1, 1, 1, 2, 1, 3, 3, 3, 2, 2, 2, 1, 1, 5, 2, 1, 2]
