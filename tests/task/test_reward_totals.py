"""The reward's sum and the image terms' edges, by hand: every term enters the total with its own
sign, the slow-target fade divides by its span (a span other than the default's 1 m/s), a target
in the lens plane is 90 deg off, and the missing-input errors name what is missing."""

from __future__ import annotations

import math

import pytest
import torch

from stabletracker.task.reward import RewardTerms, RewardWeights, reward_terms, smooth_abs


def test_the_total_adds_every_term_once_with_its_sign() -> None:
    # Powers of two: any term dropped, doubled or subtracted changes the sum to another number.
    terms = RewardTerms(*(torch.tensor([2.0**k]) for k in range(len(RewardTerms._fields))))
    assert float(terms.total()) == 2.0 ** len(RewardTerms._fields) - 1


def _image_terms(w: RewardWeights, target_cam: torch.Tensor, target_vel: torch.Tensor) -> RewardTerms:
    n = target_cam.shape[0]
    z = torch.zeros(n, 3, dtype=torch.float64)
    quat = torch.tensor([[1.0, 0.0, 0.0, 0.0]] * n, dtype=torch.float64)
    tgt = torch.tensor([[3.0, 0.0, 0.0]] * n, dtype=torch.float64)
    act = torch.zeros(n, 4, dtype=torch.float64)
    return reward_terms(w, 3.0, z, quat, z, z, tgt, act, act, target_cam, target_vel)


def test_the_slow_target_pull_fades_over_its_own_span() -> None:
    """Full below 1 m/s, none above 3 m/s (span 2): at 2 m/s half, at 2.5 m/s a quarter. The
    target 0.3 m below the optical axis at 3 m depth: vertical offset atan(0.1)."""
    w = RewardWeights(image=0.45, image_smooth_rad=0.02, image_slow_vertical=0.5, image_slow_speed_mps=1.0,
                      image_fast_speed_mps=3.0)  # fmt: skip
    speeds = torch.tensor([0.5, 2.0, 2.5, 3.5], dtype=torch.float64)
    vel = torch.stack((speeds, torch.zeros(4, dtype=torch.float64), torch.zeros(4, dtype=torch.float64)), -1)
    cam = torch.tensor([[0.0, 0.3, 3.0]] * 4, dtype=torch.float64)
    off = float(smooth_abs(torch.tensor(math.atan(0.1), dtype=torch.float64), 0.02))
    base = -0.45 * (float(smooth_abs(torch.tensor(0.0, dtype=torch.float64), 0.02)) + off)
    image = _image_terms(w, cam, vel).image
    expected = [base - 0.5 * f * off for f in (1.0, 0.5, 0.25, 0.0)]
    assert image.tolist() == pytest.approx(expected, rel=1e-7)  # (safe_norm's 1e-12 under the root)


def test_a_target_in_the_lens_plane_is_a_quarter_turn_off() -> None:
    w = RewardWeights(image=1.0, image_smooth_rad=0.02)
    cam = torch.tensor([[0.0, 1.0, 0.0]], dtype=torch.float64)  # straight below the lens, depth 0
    image = _image_terms(w, cam, torch.zeros(1, 3, dtype=torch.float64)).image
    quarter = float(smooth_abs(torch.tensor(math.pi / 2 - 1e-6, dtype=torch.float64), 0.02))
    assert float(image) == pytest.approx(-quarter, abs=1e-9)


@pytest.mark.parametrize(
    ("weights", "needs"),
    [
        (RewardWeights(image=0.1), "^reward image > 0 needs target_cam$"),
        (RewardWeights(image=0.1, image_slow_vertical=0.1), "^reward image_slow_vertical > 0 needs target_vel_w$"),
        (RewardWeights(relative_velocity=0.1), "^reward relative_velocity > 0 needs target_vel_w$"),
        (RewardWeights(relative_velocity_slow=0.1), "^reward relative_velocity_slow > 0 needs target_vel_w$"),
    ],
)
def test_a_term_without_its_input_names_it(weights: RewardWeights, needs: str) -> None:
    z = torch.zeros(1, 3)
    quat = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    cam = None if needs.endswith("target_cam$") else torch.tensor([[0.0, 0.0, 3.0]])
    with pytest.raises(ValueError, match=needs):
        reward_terms(weights, 3.0, z, quat, z, z, z + 3.0, torch.zeros(1, 4), torch.zeros(1, 4), cam, None)
