"""Perception as one step (task/perception.py), what its own tests left open: the ``--sensor``
spec refusing the kind as an option and splitting an option at its first '='; the locked-track
start carried back by the latency, independent per agent, with no detection point; the coast
limit applied by the step's prediction and by the extrapolation to now; ``perceived_now`` equal
to the step's belief for agents of different latencies; and the own-pose error in the filter's
update. Mutation gaps of the sensing group."""

from __future__ import annotations

import dataclasses
import functools

import pytest
import torch

from stabletracker.errors import ConfigError
from stabletracker.task import TaskConfig, TrackingTask
from stabletracker.task.camera import CameraConfig
from stabletracker.task.estimator import detection_to_world, predict, update
from stabletracker.task.perception import PerceptionConfig, perceived_now, perception_reset, perception_step
from stabletracker.task.sensing import SensorDraw

DT_S = 0.03
CAM = CameraConfig()
VALID = (
    "accel_noise_mps2, burst_start_prob, burst_steps, coast_limit_s, dropout_prob, edge_margin_px, init_pos_std_m, "
    "init_vel_std_mps, latency_steps, max_range_m, own_att_noise_deg, own_gyro_noise_radps, own_pos_noise_m, "
    "own_vel_noise_mps, pixel_noise_px, range_noise_frac"
)


# --- the --sensor spec -------------------------------------------------------------------------


def test_the_kind_is_not_an_option_and_the_refusal_lists_the_valid_ones() -> None:
    """``realistic,kind=ideal`` would silently turn the sensor off: refused like any unknown
    option, with every valid option listed (sorted, comma-separated, ``kind`` not among them)."""
    for spec, name in (("realistic,kind=ideal", "kind"), ("realistic,no_such=1", "no_such")):
        with pytest.raises(ConfigError) as info:
            PerceptionConfig.from_spec(spec)
        assert str(info.value) == f"--sensor: unknown option '{name}' (valid: {VALID})"


def test_an_option_is_split_at_its_first_equals_sign() -> None:
    """``latency_steps=3=4`` names the option latency_steps (whose value '3=4' is then refused),
    not an option 'latency_steps=3'."""
    with pytest.raises(ConfigError) as info:
        PerceptionConfig.from_spec("realistic,latency_steps=3=4")
    assert str(info.value) == "sensor.latency_steps: expected an integer, got '3=4'"


# --- helpers -----------------------------------------------------------------------------------


@functools.cache
def _template():
    return TrackingTask(TaskConfig(num_scenes=1, agents_per_scene=1), dtype=torch.float64).reset()[0].quad


def _quad(n: int):
    """A level drone at (0, 0, 1.5) m, camera along world x, for ``n`` agents (float64)."""
    template, dtype = _template(), torch.float64
    quad = template._replace(
        pos_w=torch.tensor([[0.0, 0.0, 1.5]], dtype=dtype), quat_wxyz=torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=dtype)
    )
    return type(quad)(*(f.expand(n, *f.shape[1:]).clone() if isinstance(f, torch.Tensor) else f for f in quad))


def _cfg(**kw) -> PerceptionConfig:
    """Realistic, latency 2, no dropouts or bursts (every visible frame arrives)."""
    spec = "realistic,latency_steps=2,dropout_prob=0,burst_start_prob=0"
    cfg = PerceptionConfig.from_spec(spec)
    return dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, **kw))


TGT = torch.tensor([[3.0, 0.2, 1.5]], dtype=torch.float64)
VEL = torch.tensor([[0.6, -0.9, 0.3]], dtype=torch.float64)


# --- the start -----------------------------------------------------------------------------------


def test_the_start_is_the_target_carried_back_by_the_latency() -> None:
    """With no start error the filter sits at the target L steps ago (p - L dt v, v) and the
    belief now, extrapolated L steps, is the target now; no detection point yet (zeros)."""
    cfg = _cfg(init_pos_std_m=0.0, init_vel_std_mps=0.0)
    n = 2
    state, seen = perception_reset(cfg, DT_S, _quad(n), TGT.expand(n, 3), VEL.expand(n, 3), torch.arange(n))
    lag = 2 * DT_S
    assert torch.allclose(state.kalman.x[:, :3], (TGT - lag * VEL).expand(n, 3), rtol=0, atol=1e-12)
    assert torch.allclose(state.kalman.x[:, 3:], VEL.expand(n, 3), rtol=0, atol=0)
    assert torch.allclose(seen.tgt_pos_w, TGT.expand(n, 3), rtol=0, atol=1e-12)
    assert torch.equal(seen.detection_pos_w, torch.zeros(n, 3, dtype=torch.float64))
    assert not seen.detection.valid.any()


def test_each_agent_draws_its_own_start_error_at_a_run_start() -> None:
    """Agents with identical targets at noise step 0 start with different filter errors (each
    from its own key), and an agent's error does not depend on its batch."""
    cfg = _cfg()
    n = 3
    key = torch.tensor([5, 6, 7])
    state, _ = perception_reset(cfg, DT_S, _quad(n), TGT.expand(n, 3), VEL.expand(n, 3), key)
    x = state.kalman.x
    assert not torch.equal(x[0], x[1]) and not torch.equal(x[1], x[2]) and not torch.equal(x[0], x[2])
    alone, _ = perception_reset(cfg, DT_S, _quad(1), TGT, VEL, key[1:2])
    assert torch.equal(alone.kalman.x[0], x[1])


# --- the coast limit in the step and in the belief now -----------------------------------------


def _coasting(n: int = 1):
    """A state whose track has gone exactly ``coast_limit`` steps without a detection, moving."""
    cfg = _cfg(init_pos_std_m=0.0, init_vel_std_mps=0.0, coast_limit_s=0.3)  # 10 steps of 0.03 s
    limit = cfg.estimator.coast_limit_steps(DT_S)
    assert limit == 10
    state, _ = perception_reset(cfg, DT_S, _quad(n), TGT.expand(n, 3), VEL.expand(n, 3), torch.arange(n))
    kalman = state.kalman._replace(since_detection_steps=torch.full((n,), limit, dtype=torch.long))
    return cfg, state._replace(kalman=kalman), limit


def test_the_belief_now_holds_a_track_past_the_coast_limit() -> None:
    """Extrapolating a track already at its limit: held where it is, zero velocity."""
    cfg, state, _ = _coasting()
    _, pos, vel = perceived_now(cfg, DT_S, state, _quad(1), torch.arange(1), torch.ones(1, dtype=torch.long))
    assert torch.equal(pos, state.kalman.x[:, :3]) and torch.equal(vel, torch.zeros(1, 3, dtype=torch.float64))


def test_the_step_holds_a_track_past_the_coast_limit_with_the_model_covariance() -> None:
    """No frame arrives (none in flight, the target behind the drone): the step's prediction
    holds the track (position kept, velocity zero) and grows the covariance with the model's
    acceleration noise."""
    cfg, state, limit = _coasting()
    behind = torch.tensor([[-3.0, 0.0, 1.5]], dtype=torch.float64)
    nxt, seen = perception_step(cfg, CAM, DT_S, state, _quad(1), behind, torch.arange(1),
                                torch.ones(1, dtype=torch.long))  # fmt: skip
    assert not seen.detection.valid.any()
    assert torch.equal(nxt.kalman.x[:, :3], state.kalman.x[:, :3]) and not nxt.kalman.x[:, 3:].any()
    want = predict(state.kalman, DT_S, cfg.estimator.accel_noise_mps2, limit)
    assert torch.equal(nxt.kalman.cov, want.cov) and nxt.kalman.since_detection_steps.tolist() == [limit + 1]


# --- perceived_now with per-agent latencies ----------------------------------------------------


def test_perceived_now_equals_the_belief_of_agents_with_their_own_latency() -> None:
    """A draw with latencies 0 and 2 (buffer 2): the belief ``perceived_now`` rebuilds from the
    state is the one the reset and each step reported, agent by agent."""
    cfg = _cfg()
    n = 2
    draw = SensorDraw(torch.tensor([0, 2]), torch.full((n,), 2.0, dtype=torch.float64),
                      torch.full((n,), 0.05, dtype=torch.float64), torch.zeros(n, dtype=torch.float64))  # fmt: skip
    key, quad = torch.arange(n), _quad(n)
    state, seen = perception_reset(cfg, DT_S, quad, TGT.expand(n, 3), VEL.expand(n, 3), key, draw=draw)
    for k in range(4):
        step = torch.full((n,), k, dtype=torch.long)
        if k:
            tgt = (TGT + k * DT_S * VEL).expand(n, 3)
            state, seen = perception_step(cfg, CAM, DT_S, state, quad, tgt, key, step)
        est, pos, vel = perceived_now(cfg, DT_S, state, quad, key, step)
        assert torch.equal(pos, seen.tgt_pos_w) and torch.equal(vel, seen.tgt_vel_w), k
        assert torch.equal(est.pos_w, seen.quad.pos_w), k
    assert seen.detection.valid.tolist() == [True, True]  # both agents' frames were delivered


# --- the update uses the own-pose error -------------------------------------------------------


def test_the_update_weighs_a_detection_with_the_own_pose_error() -> None:
    """Latency 0: the frame of this step updates the filter with the covariance of
    ``detection_to_world`` *with* the estimator's own-pose error (the default 0.5 deg, 2 cm)."""
    cfg = dataclasses.replace(_cfg(), sensor=dataclasses.replace(_cfg().sensor, latency_steps=0))
    n = 2
    key, quad = torch.arange(n), _quad(n)
    state, _ = perception_reset(cfg, DT_S, quad, TGT.expand(n, 3), VEL.expand(n, 3), key)
    step = torch.ones(n, dtype=torch.long)
    nxt, seen = perception_step(cfg, CAM, DT_S, state, quad, (TGT + DT_S * VEL).expand(n, 3), key, step)
    det = seen.detection
    assert det.valid.all()
    prior = predict(state.kalman, DT_S, cfg.estimator.accel_noise_mps2, cfg.estimator.coast_limit_steps(DT_S))
    z_w, r_cov = detection_to_world(cfg.sensor, CAM, det, cfg.estimator)
    want = update(prior, z_w, r_cov, det.valid)
    assert torch.equal(nxt.kalman.x, want.x) and torch.equal(nxt.kalman.cov, want.cov)
    # The own-pose error matters here: the sensor's covariance alone gives another filter.
    _, bare = detection_to_world(cfg.sensor, CAM, det)
    assert not torch.allclose(update(prior, z_w, bare, det.valid).cov, want.cov, rtol=1e-3)
    assert cfg.estimator.own_att_noise_deg == 0.5 and cfg.estimator.own_pos_noise_m == 0.02
