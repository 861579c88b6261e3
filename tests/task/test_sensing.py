"""The target sensor: visibility gating, exact latency, dropout and burst rates, batch
independence of its noise, and one-line errors for bad values."""

import math

import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.task.camera import CameraConfig
from stabletracker.task.perception import PerceptionConfig
from stabletracker.task.sensing import SensorConfig, detect, initial_sensor_state, measure, visible

CAM = CameraConfig()  # 640 x 480, hfov 90 deg: fx = fy = 320 px
LEVEL = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64)


def _poses(n: int) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.zeros(n, 3, dtype=torch.float64), LEVEL.expand(n, 4)


def test_visibility_gating_front_behind_margin_and_range() -> None:
    cfg = SensorConfig(kind="realistic", edge_margin_px=8.0, max_range_m=10.0)
    # Body FLU, camera looking along +x: u = 320 - 320 y / x, v = 240 - 320 z / x.
    # At x = 3 m: y = -3 * 308 / 320 gives u = 628 (12 px inside: seen); y = -3 * 316 / 320, u = 636
    # (4 px inside the edge, within the margin: missed); z = 3 * 236 / 320 gives v = 4 (missed).
    targets = torch.tensor(
        [
            [3.0, 0.0, 0.0],  # straight ahead: seen
            [-3.0, 0.0, 0.0],  # behind the camera
            [3.0, -3.0 * 308 / 320, 0.0],  # u = 628 px: seen
            [3.0, -3.0 * 316 / 320, 0.0],  # u = 636 px: inside the image but within the margin
            [3.0, 0.0, 3.0 * 236 / 320],  # v = 4 px: within the margin at the top
            [3.0, 4.0, 0.0],  # outside the field of view (u < 0)
            [9.9, 0.0, 0.0],  # just within range
            [10.1, 0.0, 0.0],  # beyond max_range_m
        ],
        dtype=torch.float64,
    )
    pos, quat = _poses(len(targets))
    seen = visible(cfg, CAM, pos, quat, targets)
    assert seen.tolist() == [True, False, True, False, False, False, True, False]
    # Without dropouts no visible target is missed and no invisible one detected.
    clean = SensorConfig(kind="realistic", dropout_prob=0.0, burst_start_prob=0.0)
    key, step = torch.arange(len(targets)), torch.ones(len(targets), dtype=torch.long)
    det, _ = measure(clean, CAM, pos, quat, targets, key, step, torch.zeros(len(targets), dtype=torch.long))
    assert torch.equal(det.valid, visible(clean, CAM, pos, quat, targets))
    assert torch.isfinite(det.uv_px).all() and (det.range_m[~det.valid] == 0).all()  # placeholders, no NaN


def test_a_noiseless_detection_is_the_pinhole_pixel_and_the_range() -> None:
    cfg = SensorConfig(kind="realistic", pixel_noise_px=0.0, range_noise_frac=0.0, dropout_prob=0.0,
                       burst_start_prob=0.0)  # fmt: skip
    pos, quat = _poses(1)
    one, zero = torch.ones(1, dtype=torch.long), torch.zeros(1, dtype=torch.long)
    det, _ = measure(cfg, CAM, pos, quat, torch.tensor([[4.0, 1.0, -0.5]], dtype=torch.float64), zero, one, zero)
    assert det.uv_px[0].tolist() == pytest.approx([320 - 320 * 1.0 / 4.0, 240 + 320 * 0.5 / 4.0])
    assert det.range_m.item() == pytest.approx(math.sqrt(16 + 1 + 0.25))


def _target(t: int, idx: torch.Tensor) -> torch.Tensor:
    """(n, 3) m: agent ``idx``'s target at step ``t``, in view and moving."""
    idx = idx.double()
    return torch.stack((3.0 + 0.02 * t + 0.001 * idx, torch.full_like(idx, 0.2 * math.sin(0.3 * t)), 0 * idx), -1)


def _frames(cfg: SensorConfig, steps: int, n: int = 5):
    """Detections delivered over ``steps`` steps of a target moving in view, and those measured."""
    pos, quat = _poses(n)
    key = torch.arange(n) * 7 + 1
    state = initial_sensor_state(cfg, n, pos)
    delivered, measured = [], []
    for t in range(1, steps + 1):
        tgt = _target(t, torch.arange(n))
        est_pos = pos + 0.001 * t  # the believed pose travels with the frame
        step = torch.full((n,), t, dtype=torch.long)
        burst = state.burst_left
        state, out = detect(cfg, CAM, state, pos, quat, tgt, est_pos, quat, key, step)
        now, _ = measure(cfg, CAM, pos, quat, tgt, key, step, burst)
        delivered.append(out)
        measured.append(now._replace(pose_pos_w=est_pos, pose_quat_wxyz=quat))
    return delivered, measured


def test_a_frame_taken_at_step_t_is_delivered_at_t_plus_latency_bit_exactly() -> None:
    latency = 3
    cfg = SensorConfig(kind="realistic", latency_steps=latency, dropout_prob=0.2)
    delivered, measured = _frames(cfg, 12)
    for t in range(latency):  # nothing in flight yet
        assert not delivered[t].valid.any()
    for t in range(latency, 12):
        for got, want in zip(delivered[t], measured[t - latency], strict=True):
            assert torch.equal(got, want), t
    # Latency 0: the frame of this step.
    d0, m0 = _frames(SensorConfig(kind="realistic", latency_steps=0), 4)
    assert all(torch.equal(a, b) for x, y in zip(d0, m0, strict=True) for a, b in zip(x, y, strict=True))


def test_dropout_rate_within_binomial_tolerance() -> None:
    p, n, steps = 0.1, 4000, 5
    cfg = SensorConfig(kind="realistic", latency_steps=0, dropout_prob=p, burst_start_prob=0.0)
    delivered, _ = _frames(cfg, steps, n)
    missed = torch.stack([~d.valid for d in delivered]).double()
    trials = missed.numel()
    assert abs(missed.mean().item() - p) < 4 * math.sqrt(p * (1 - p) / trials)  # 4 sigma: 0.0067


def test_bursts_miss_whole_runs_of_frames_at_the_configured_start_rate() -> None:
    burst, start = 6, 0.02
    cfg = SensorConfig(kind="realistic", latency_steps=0, dropout_prob=0.0, burst_start_prob=start, burst_steps=burst)
    delivered, _ = _frames(cfg, 120, 400)
    missed = torch.stack([~d.valid for d in delivered], 1)  # (N, T)
    starts = 0
    for row in missed.tolist():  # check the runs of misses of each agent (a test, not the model)
        runs, length = [], 0
        for m in row + [False]:
            if m:
                length += 1
            elif length:
                runs.append(length)
                length = 0
        last_cut = row[-1]
        full = runs[:-1] if last_cut else runs
        assert all(r % burst == 0 for r in full)  # back-to-back bursts chain, whole bursts only
        starts += sum(r // burst for r in full)
    # A burst starts with probability `start` on each step not inside one.
    free = (~missed).sum().item()
    assert abs(starts / free - start) < 4 * math.sqrt(start / free)


def test_the_detections_of_a_run_do_not_depend_on_its_batch() -> None:
    cfg = SensorConfig(kind="realistic", latency_steps=1)
    all_runs, _ = _frames(cfg, 6, 5)
    pos, quat = _poses(1)
    # Agent 3 alone: same key, same target.
    state = initial_sensor_state(cfg, 1, pos)
    for t in range(1, 7):
        tgt = _target(t, torch.tensor([3]))
        state, out = detect(cfg, CAM, state, pos, quat, tgt, pos + 0.001 * t, quat, torch.tensor([22]),
                            torch.tensor([t]))  # fmt: skip
        for got, want in zip(out, all_runs[t - 1], strict=True):
            assert torch.equal(got[0], want[3]), t


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("foo", "--sensor: must be one of ideal, realistic"),
        ("realistic,latency_steps=-1", "latency_steps must be an integer in 0..100"),
        ("realistic,latency_steps=1.5", "sensor.latency_steps: expected an integer, got 1.5"),
        ("realistic,dropout_prob=1.5", "dropout_prob must lie in [0, 1]"),
        ("realistic,pixel_noise_px=nan", "pixel_noise_px: expected a finite number"),
        ("realistic,max_range_m=0", "max_range_m must be > 0"),
        ("realistic,own_att_noise_deg=-1", "own_att_noise_deg must be >= 0"),
        ("realistic,no_such=1", "--sensor: unknown option 'no_such'"),
        ("realistic,latency_steps", "--sensor: option 'latency_steps' is not KEY=VALUE"),
        ("ideal,latency_steps=2", "--sensor: 'ideal' takes no options"),
    ],
)
def test_bad_sensor_values_are_one_line_errors(spec: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        PerceptionConfig.from_spec(spec)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_spec_sets_sensor_and_estimator_fields() -> None:
    cfg = PerceptionConfig.from_spec("realistic, latency_steps=4,own_pos_noise_m=0.1")
    assert cfg.realistic and cfg.sensor.latency_steps == 4 and cfg.estimator.own_pos_noise_m == 0.1
    assert not PerceptionConfig.from_spec("ideal").realistic
