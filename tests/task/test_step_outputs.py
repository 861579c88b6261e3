"""What one task step returns and what it feeds its parts, each against a reference built by hand
from the pieces the step is documented to call: the observation's noise stream, the wind passed
to the dynamics, the image term of the reward, the re-draw counter, the fields of the result,
the gradient isolation of a failed agent (with and without the sensor), the believed camera,
slow mid-episode distance changes, and the projection's checks and clamps."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from line_paths import line_target

from stabletracker.records import map_tensors, tensors
from stabletracker.task import RewardWeights, TaskConfig, TrackingTask
from stabletracker.task.camera import CameraConfig, project, target_in_camera
from stabletracker.task.observation import observation
from stabletracker.task.perception import PerceptionConfig
from stabletracker.task.reward import reward_terms
from stabletracker.task.wind import WindConfig, wind_velocity

H = 1.5
REAL = PerceptionConfig.from_spec("realistic")


def _line_task(n: int, **cfg) -> TrackingTask:
    """n scenes, one agent each, on the line p(t) = (0, 0, 1.5) + (1, 0, 0) t (40 s at 10 ms)."""
    wind = cfg.pop("wind", None)
    believed = cfg.pop("believed_camera", None)
    c = TaskConfig(num_scenes=n, agents_per_scene=1, **cfg)
    return TrackingTask(c, target=line_target(n), generator=torch.Generator().manual_seed(0),
                        wind=wind, believed_camera=believed)  # fmt: skip


def _start(task: TrackingTask):
    n = task.num_agents
    return task.reset_at(torch.linspace(0.0, 270.0, n), torch.full((n,), 3.0))


def _act(task: TrackingTask, k: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(10 + k)
    return task.quad.hover_action + 0.2 * (2 * torch.rand(task.num_agents, 4, generator=g) - 1)


def test_the_step_observation_carries_stream_0_noise_at_the_new_step() -> None:
    task = _line_task(3)
    state, _ = _start(task)
    res = task.step(state, _act(task))
    s = res.state
    tgt = task.target_state(s.time_s)
    assert torch.equal(res.obs, observation(s.quad, tgt.pos_w, tgt.vel_w, task._noise(s.noise_key, s.noise_step, 0)))
    assert not torch.allclose(res.obs, observation(s.quad, tgt.pos_w, tgt.vel_w), atol=1e-4)


def test_the_wind_reaches_the_dynamics_at_each_agents_own_gusts() -> None:
    wind = WindConfig(speed_mps=3.0, direction_deg=30.0, gust_mps=1.0)
    task = _line_task(3, wind=wind)
    state, _ = _start(task)
    a = _act(task)
    res = task.step(state, a)
    air = wind_velocity(wind, state.noise_key, state.time_s[task.scene_of_agent])
    assert torch.equal(res.state.quad.pos_w, task.quad.step_ctbr(state.quad, a, air).pos_w)
    assert not torch.equal(res.state.quad.pos_w, task.quad.step_ctbr(state.quad, a).pos_w)


def test_the_image_term_is_the_reward_of_the_target_in_the_camera() -> None:
    w = RewardWeights(image=0.45, relative_velocity=0.02)
    task = _line_task(3, reward=w)
    state, _ = _start(task)
    a = _act(task)
    res = task.step(state, a, auto_reset=False)
    q, tgt = res.state.quad, task.target_state(res.state.time_s)
    cam = target_in_camera(task.cfg.camera, q.pos_w, q.quat_wxyz, tgt.pos_w)
    ref = reward_terms(w, res.state.distance_m, q.pos_w, q.quat_wxyz, q.vel_w, q.omega_b, tgt.pos_w, a,
                       state.prev_action, cam, tgt.vel_w)  # fmt: skip
    assert all(torch.equal(x, y) for x, y in zip(res.terms, ref, strict=True))
    assert (res.terms.image < 0).all()


def test_the_result_without_reset_holds_every_field() -> None:
    task = _line_task(3, episode_steps=1)
    state, _ = _start(task)
    res = task.step(state, _act(task), auto_reset=False)
    assert res.truncated.dtype == torch.bool and res.truncated.all()  # the 1-step limit
    assert torch.equal(res.final_obs, res.obs) and res.terms.total().shape == (3,) and res.perceived is None
    assert (res.state.episode_step == 1).all()  # not reset
    assert res.state.redraw_step == 0 and isinstance(res.state.redraw_step, int)
    real = _line_task(3, perception=REAL)
    state, _ = _start(real)
    res = real.step(state, _act(real), auto_reset=False)
    assert res.perceived is not None and res.perceived.tgt_pos_w.shape == (3, 3)


def test_the_redraw_counter_counts_resets_and_survives_a_cut() -> None:
    cfg = TaskConfig(num_scenes=2, agents_per_scene=2, redraw_every_steps=3)
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(3))
    state, _ = task.reset()
    seen = []
    for _ in range(4):
        state = task.step(state, task.quad.hover_action.expand(4, 4)).state
        seen.append(state.redraw_step)
        state = task.cut(state)
        assert state.redraw_step == seen[-1]
    assert seen == [1, 2, 0, 1]


@pytest.mark.parametrize("poisoned", ["vel_w", "action"])
@pytest.mark.parametrize("perception", [PerceptionConfig(), REAL])
def test_a_failed_agent_sends_no_gradient_into_any_input(perception: PerceptionConfig, poisoned: str) -> None:
    """Agent 1's velocity (or its action) is NaN: its step is non-finite. The gradient of every
    reward and observation, agent 1's final one included, w.r.t. every input of the step (action,
    previous action, every drone state field, the perception state) is finite, and agent 1's
    rows are exactly zero."""
    task = _line_task(3, perception=perception)
    state, _ = _start(task)
    state = task.step(state, _act(task)).state  # a perception state with frames in flight
    leaves = {"action": _act(task, 1).requires_grad_(), "prev_action": state.prev_action.clone().requires_grad_()}
    quad = {k: v.clone().requires_grad_() for k, v in state.quad._asdict().items()}
    with torch.no_grad():
        (quad["vel_w"] if poisoned == "vel_w" else leaves["action"])[1] = float("nan")
    state = state._replace(quad=state.quad._replace(**quad), prev_action=leaves["prev_action"])
    if state.perception is not None:
        leaf = lambda t: t.clone().requires_grad_() if t.is_floating_point() else t  # noqa: E731
        state = state._replace(perception=map_tensors(leaf, state.perception))
        leaves.update({f"perception{i}": t for i, t in enumerate(tensors(state.perception)) if t.requires_grad})
    leaves.update(quad)
    res = task.step(state, leaves["action"])
    loss = res.reward.sum() + res.obs[[0, 2]].sum() + res.final_obs.sum()
    grads = torch.autograd.grad(loss, list(leaves.values()), allow_unused=True)
    for (name, _), g in zip(leaves.items(), grads, strict=True):
        if g is None:
            continue
        assert torch.isfinite(g).all(), name
        assert (g[1] == 0).all(), name
    assert grads[0] is not None and grads[0][[0, 2]].abs().sum() > 0  # the others' actions do get one


def test_the_estimator_uses_the_believed_camera() -> None:
    """A camera mounted 5 deg more pitched than believed: the same flight, other believed target
    positions (evaluation's camera-mount error)."""
    true_cam = dataclasses.replace(CameraConfig(), mount_pitch_deg=CameraConfig().mount_pitch_deg + 5.0)
    plain = _line_task(2, perception=REAL, camera=true_cam)
    wrong = _line_task(2, perception=REAL, camera=true_cam, believed_camera=CameraConfig())
    s_p, _ = _start(plain)
    s_w, _ = _start(wrong)
    for k in range(4):  # frames arrive after the 2-step latency
        a = _act(plain, k)
        r_p, r_w = plain.step(s_p, a), wrong.step(s_w, a)
        s_p, s_w = r_p.state, r_w.state
    assert torch.equal(s_p.quad.pos_w, s_w.quad.pos_w)
    assert not torch.allclose(r_p.obs, r_w.obs, atol=1e-4)


def test_slow_mid_episode_distance_changes_happen_at_their_rate() -> None:
    # 0.5 /s at 30 ms: probability 0.015 per agent and step; 1024 agents x 20 steps -> 307 +- 17.
    cfg = TaskConfig(num_scenes=128, agents_per_scene=8, distance_range_m=(1.0, 6.0), distance_changes_per_s=0.5,
                     episode_steps=10_000)  # fmt: skip
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(4))
    state, _ = task.reset()
    changes = 0
    for _ in range(20):
        nxt = task.step(state, task.quad.hover_action.expand(1024, 4)).state
        changes += int(((nxt.distance_m != state.distance_m) & (nxt.episode_step > 0)).sum())
        state = nxt
    assert abs(changes - 307) < 4 * 17


def test_project_checks_its_shapes_and_clamps_both_image_errors() -> None:
    cam = CameraConfig()
    pos, quat = torch.zeros(1, 3), torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    msg = r"^project expects \(B,3\), \(B,4\), \(B,3\); got \(1, 3\), \(1, 3\), \(1, 3\)$"
    with pytest.raises(ValueError, match=msg):
        project(cam, pos, quat[:, :3], torch.zeros(1, 3))
    with pytest.raises(ValueError, match=r"got \(1, 3\), \(1, 4\), \(1, 2\)$"):
        project(cam, pos, quat, torch.zeros(1, 2))
    # Far below and far to the side, in front: both errors clamp to the edge and the target is lost.
    below = project(cam, pos, quat, torch.tensor([[5.0, 0.0, -50.0]]))
    side = project(cam, pos, quat, torch.tensor([[5.0, -50.0, 0.0]]))
    assert float(below.e_v) == 1.0 and bool(below.lost) and bool(below.in_front)
    assert abs(float(side.e_h)) == 1.0 and bool(side.lost)
