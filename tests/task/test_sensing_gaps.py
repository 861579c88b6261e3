"""The target sensor (task/sensing.py), what its own tests left open: each one-line refusal of
``SensorConfig`` by its text and each limit accepted at its edge; the documented dtypes of an
empty frame and of the burst counter; the visibility gate inclusive at the margin and at the
range limit; the noise of a detection (zero mean, the configured spread, independent of the
misses) and the independence of dropouts and bursts; the zero pose fields of :func:`measure`;
and a latency-0 sensor keeping its (empty) frame buffer. Mutation gaps of the sensing group."""

from __future__ import annotations

import math

import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.records import select_rows
from stabletracker.task import TaskConfig, TrackingTask
from stabletracker.task.camera import CameraConfig, project, target_in_camera
from stabletracker.task.perception import PerceptionConfig
from stabletracker.task.sensing import (
    SensorConfig,
    detect,
    initial_sensor_state,
    measure,
    no_detection,
    visible,
)

CAM = CameraConfig()  # 640 x 480, hfov 90 deg, level mount
F64 = torch.float64
LEVEL = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=F64)


def _poses(n: int) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.zeros(n, 3, dtype=F64), LEVEL.expand(n, 4)


# --- SensorConfig: one-line refusals by their text, limits accepted at the edge ---------------


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"kind": "lidar"}, "sensor kind must be one of ideal, realistic, got 'lidar'"),
        ({"latency_steps": True}, "sensor.latency_steps must be an integer in 0..100 (3 s), got True"),
        ({"latency_steps": 1.5}, "sensor.latency_steps must be an integer in 0..100 (3 s), got 1.5"),
        ({"burst_steps": 2.0}, "sensor.burst_steps must be an integer in 0..100 (3 s), got 2.0"),
        ({"burst_steps": 101}, "sensor.burst_steps must be an integer in 0..100 (3 s), got 101"),
        ({"pixel_noise_px": math.inf}, "sensor.pixel_noise_px must be >= 0 and finite, got inf"),
        ({"range_noise_frac": -0.1}, "sensor.range_noise_frac must be >= 0 and finite, got -0.1"),
        ({"edge_margin_px": math.inf}, "sensor.edge_margin_px must be >= 0 and finite, got inf"),
        ({"max_range_m": math.inf}, "sensor.max_range_m must be > 0 and finite, got inf"),
        ({"max_range_m": 0.0}, "sensor.max_range_m must be > 0 and finite, got 0.0"),
        ({"dropout_prob": 1.5}, "sensor.dropout_prob must lie in [0, 1], got 1.5"),
        ({"burst_start_prob": -0.5}, "sensor.burst_start_prob must lie in [0, 1], got -0.5"),
    ],
)
def test_sensor_config_refusals_name_the_field_and_the_limit(kw: dict, message: str) -> None:
    """Built directly (not through ``--sensor``, whose parser refuses some of these first)."""
    with pytest.raises(ConfigError) as info:
        SensorConfig(**{"kind": "realistic", **kw})
    assert str(info.value) == message


def test_sensor_config_limits_are_accepted_at_their_edges() -> None:
    top = SensorConfig(kind="realistic", latency_steps=100, burst_steps=100)  # 0..100 inclusive
    assert (top.latency_steps, top.burst_steps) == (100, 100)
    # Any positive finite range, also under 1 m; probabilities 0 and 1 both allowed.
    assert SensorConfig(kind="realistic", max_range_m=0.5).max_range_m == 0.5
    certain = SensorConfig(kind="realistic", dropout_prob=1.0, burst_start_prob=1.0)
    assert (certain.dropout_prob, certain.burst_start_prob) == (1.0, 1.0)
    zero = SensorConfig(kind="realistic", latency_steps=0, burst_steps=0, dropout_prob=0.0, pixel_noise_px=0.0)
    assert zero.latency_steps == 0 and zero.pixel_noise_px == 0.0


# --- dtypes of an empty frame and of the sensor state ------------------------------------------


def test_an_empty_frame_and_the_start_state_have_the_documented_dtypes() -> None:
    """``no_detection`` and ``initial_sensor_state``: fields in the dtype of ``like`` (float64
    here), ``valid`` bool, the burst counter long (and still long after a frame)."""
    like = torch.zeros(3, 3, dtype=F64)
    none = no_detection(3, like)
    assert none.valid.dtype == torch.bool and not none.valid.any()
    for f, shape in zip(none[1:], [(3, 2), (3,), (3, 3), (3, 4)], strict=True):
        assert f.dtype == F64 and f.shape == shape and not f.any()
    cfg = SensorConfig(kind="realistic", latency_steps=2)
    state = initial_sensor_state(cfg, 3, like)
    assert all(f.dtype == F64 for f in state.pending[1:]) and state.pending.uv_px.shape == (3, 2, 2)
    assert state.burst_left.dtype == torch.long and state.burst_left.tolist() == [0, 0, 0]
    pos, quat = _poses(3)
    tgt = torch.tensor([[3.0, 0.0, 0.0]], dtype=F64).expand(3, 3)
    key, step = torch.arange(3), torch.ones(3, dtype=torch.long)
    nxt, _ = detect(cfg, CAM, state, pos, quat, tgt, pos, quat, key, step)
    assert nxt.burst_left.dtype == torch.long
    assert all(f.dtype == F64 for f in nxt.pending[1:])


# --- the visibility gate: inclusive at the margin and the range --------------------------------


def _at_edge(edge: str) -> tuple[torch.Tensor, float]:
    """A target whose box centre lies exactly on the margin of ``edge``, and that margin."""
    tgt = {"left": [2.0, 1.0, 0.0], "right": [2.0, -1.0, 0.0], "top": [4.0, 0.0, 1.0], "bottom": [4.0, 0.0, -1.0]}
    t = torch.tensor([tgt[edge]], dtype=F64)
    pos, quat = _poses(1)
    proj = project(CAM, pos, quat, t)
    u, v = proj.u_px.item(), proj.v_px.item()
    margin = {"left": u, "right": CAM.width_px - u, "top": v, "bottom": CAM.height_px - v}[edge]
    bound = {"left": margin, "right": CAM.width_px - margin, "top": margin, "bottom": CAM.height_px - margin}[edge]
    assert bound == (u if edge in ("left", "right") else v)  # exactly on it (the premise of the test)
    assert 100 < margin < 200  # about 160 px: the other axis is well inside
    return t, margin


@pytest.mark.parametrize("edge", ["left", "right", "top", "bottom"])
def test_a_target_exactly_at_the_margin_is_seen_and_one_beyond_it_is_not(edge: str) -> None:
    """The docstring: the centre must lie *at least* ``edge_margin_px`` inside every edge."""
    t, margin = _at_edge(edge)
    pos, quat = _poses(1)
    at = SensorConfig(kind="realistic", edge_margin_px=margin)
    beyond = SensorConfig(kind="realistic", edge_margin_px=margin + 1e-9)  # a nanopixel more
    assert visible(at, CAM, pos, quat, t).tolist() == [True]
    assert visible(beyond, CAM, pos, quat, t).tolist() == [False]


def test_a_target_inside_the_image_but_within_the_bottom_margin_is_not_seen() -> None:
    # v = 240 + 320 z / x = 476 px: 4 px above the bottom edge, inside the 8 px margin.
    cfg = SensorConfig(kind="realistic", edge_margin_px=8.0)
    pos, quat = _poses(2)
    t = torch.tensor([[3.0, 0.0, -3.0 * 236 / 320], [3.0, 0.0, -3.0 * 228 / 320]], dtype=F64)  # v = 476, 468
    v = project(CAM, pos, quat, t).v_px
    assert 472 < v[0] < 480 and v[1] < 472
    assert visible(cfg, CAM, pos, quat, t).tolist() == [False, True]


def test_a_target_exactly_at_the_range_limit_is_seen() -> None:
    """*No farther than* ``max_range_m``: 10 m away with a 10 m limit is a detection."""
    cfg = SensorConfig(kind="realistic", max_range_m=10.0)
    pos, quat = _poses(2)
    t = torch.tensor([[10.0, 0.0, 0.0], [6.0, 0.0, 8.0 + 1e-9]], dtype=F64)  # 10 m; just over 10 m
    assert (t - pos).norm(dim=-1)[0].item() == 10.0
    cam = CameraConfig(hfov_deg=170.0)  # wide, so that the second one is in the image
    assert visible(cfg, cam, pos, quat, t).tolist() == [True, False]


# --- the noise of a detection, dropouts and bursts ---------------------------------------------

N = 20_000
PD, PB = 0.25, 0.25  # dropout and burst start: a quarter of the frames each


def _many(pixel_px: float = 2.0, range_frac: float = 0.2):
    """One frame of N agents (keys 0..N-1) looking at the same target, bursts of one frame."""
    cfg = SensorConfig(kind="realistic", pixel_noise_px=pixel_px, range_noise_frac=range_frac, dropout_prob=PD,
                       burst_start_prob=PB, burst_steps=1)  # fmt: skip
    pos, quat = _poses(N)
    tgt = torch.tensor([[4.0, 0.5, -0.3]], dtype=F64).expand(N, 3)
    key, step = torch.arange(N), torch.full((N,), 5, dtype=torch.long)
    det, burst = measure(cfg, CAM, pos, quat, tgt, key, step, torch.zeros(N, dtype=torch.long))
    proj = project(CAM, pos, quat, tgt)
    uv = torch.stack((proj.u_px, proj.v_px), -1)
    rng = target_in_camera(CAM, pos, quat, tgt).norm(dim=-1)
    return det, burst, uv, rng


def test_detection_noise_has_zero_mean_and_the_configured_spread_whatever_the_misses() -> None:
    """Over the frames delivered (a quarter dropped, a quarter in bursts), the pixel error is
    ``pixel_noise_px`` x a standard normal on each axis and the range's relative error is
    ``range_noise_frac`` x one: zero mean and unit spread after scaling. ~11000 frames: the
    standard error of a mean is 0.0095 and of a std 0.0067, so 0.05 is a 5-sigma bound."""
    det, _, uv, rng = _many(pixel_px=2.0, range_frac=0.2)
    ok = det.valid
    e = torch.cat(((det.uv_px[ok] - uv[ok]) / 2.0, ((det.range_m[ok] / rng[ok] - 1.0) / 0.2).unsqueeze(-1)), -1)
    assert e.shape[0] > 10_000
    assert e.mean(0).abs().max().item() < 0.05, e.mean(0)
    assert (e.std(0) - 1.0).abs().max().item() < 0.05, e.std(0)
    # The three errors are uncorrelated (three distinct normals).
    c = torch.corrcoef(e.T)
    assert (c - torch.eye(3, dtype=c.dtype)).abs().max().item() < 0.05


def test_dropouts_and_burst_starts_are_independent() -> None:
    """A frame is delivered when neither a dropout (probability 0.25) nor a burst start (0.25)
    hits it: 0.75 x 0.75 = 0.5625 of visible frames (standard error 0.0035 over 20000 agents);
    the burst counter is that of the frames a burst started on."""
    det, burst, _, _ = _many()
    assert abs(det.valid.double().mean().item() - (1 - PD) * (1 - PB)) < 0.015
    assert burst.tolist() == [0] * N  # a burst of one frame is over after it


def test_measure_leaves_zero_pose_fields_of_its_batch() -> None:
    """``measure``'s detection has zero pose fields (N, 3) and (N, 4) in the pose's dtype, for
    any N (here 2, unlike the 3 of a position row); ``detect`` fills them."""
    cfg = SensorConfig(kind="realistic", dropout_prob=0.0, burst_start_prob=0.0)
    pos, quat = _poses(2)
    tgt = torch.tensor([[3.0, 0.0, 0.0], [4.0, 0.5, 0.0]], dtype=F64)
    det, _ = measure(cfg, CAM, pos, quat, tgt, torch.arange(2), torch.ones(2, dtype=torch.long),
                     torch.zeros(2, dtype=torch.long))  # fmt: skip
    assert det.valid.tolist() == [True, True]
    assert det.pose_pos_w.shape == (2, 3) and det.pose_quat_wxyz.shape == (2, 4)
    assert det.pose_pos_w.dtype == F64 and not det.pose_pos_w.any() and not det.pose_quat_wxyz.any()


# --- latency 0 --------------------------------------------------------------------------------


def test_a_latency_0_sensor_keeps_its_empty_frame_buffer() -> None:
    """Without latency the frame of this step is delivered and the state's buffer stays the
    empty (N, 0, ...) record, so states can still be selected row by row (a task's restart)."""
    cfg = SensorConfig(kind="realistic", latency_steps=0, dropout_prob=0.0, burst_start_prob=0.0)
    pos, quat = _poses(2)
    tgt = torch.tensor([[3.0, 0.0, 0.0], [4.0, 0.5, 0.0]], dtype=F64)
    start = initial_sensor_state(cfg, 2, pos)
    key, step = torch.arange(2), torch.ones(2, dtype=torch.long)
    state, out = detect(cfg, CAM, start, pos, quat, tgt, pos, quat, key, step)
    assert out.valid.tolist() == [True, True]
    assert state.pending is not None and state.pending.valid.shape == (2, 0) and state.pending.uv_px.shape == (2, 0, 2)
    mixed = select_rows(torch.tensor([True, False]), start, state)
    assert mixed.pending.uv_px.shape == (2, 0, 2) and mixed.burst_left.tolist() == [0, 0]


def test_a_task_with_a_latency_0_sensor_restarts_its_agents() -> None:
    perception = PerceptionConfig.from_spec("realistic,latency_steps=0")
    cfg = TaskConfig(num_scenes=1, agents_per_scene=2, episode_steps=2, perception=perception)
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(1))
    state, _ = task.reset()
    for _ in range(3):  # the 2nd step truncates both agents and restarts them
        res = task.step(state, task.quad.hover_action.expand(2, 4).clone())
        state = res.state
        assert torch.isfinite(res.obs).all()
    assert state.perception.sensor.pending.valid.shape == (2, 0)
