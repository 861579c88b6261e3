"""What evaluate() puts between the policy and the world, by hand: a perturbed vehicle, wind and
camera mount, the realistic sensor and its series, the RotorPy simulator, and the two recorders
(a terminated run's worst image errors and frozen record; the estimate's position std). The
mutation survivors of evaluation/rollout.py (docs/testing.md).

Runs are short (at most 0.6 s = 20 control steps) and flown by a hand-made hovering policy.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import rotorpy  # noqa: F401  (pinned in requirements.lock: a missing package fails these tests, never skips them)
import torch

from stabletracker.dynamics.rotorpy_sim import RotorPyConfig, RotorPyQuadrotor
from stabletracker.evaluation.perturb import Perturbation
from stabletracker.evaluation.rollout import _PerceptionRecorder, _Recorder, evaluate
from stabletracker.evaluation.spec import RunSpec
from stabletracker.task import CameraConfig, TaskConfig
from stabletracker.task.perception import Perceived, PerceptionConfig

REALISTIC = PerceptionConfig.from_spec("realistic")  # latency 2 steps, 5 % dropouts
PERCEPTION_KEYS = {"detected", "detection_pos_w", "est_target_pos_w", "est_target_vel_w", "est_pos_std_m",
                   "since_detection_s"}  # fmt: skip


class Hover:
    """Holds the hover command (no body rates); records the task and the rows it is handed."""

    name = "hover"
    obs_keys: dict = {}  # noqa: RUF012 - the Policy protocol (never mutated)

    def __init__(self, batch_block: int = 1) -> None:
        self.batch_block = batch_block
        self.task, self.start, self.rows = None, None, set()

    def reset(self, task, state) -> None:
        self.task, self.start = task, state

    def act(self, task, state, obs: torch.Tensor) -> torch.Tensor:
        self.rows.add(obs.shape[0])
        return task.quad.hover_action.expand(obs.shape[0], 4)


class Drop(Hover):
    """Zero thrust, no body rates: the drone falls and crashes."""

    name = "drop"

    def act(self, task, state, obs: torch.Tensor) -> torch.Tensor:
        return torch.tensor([[-1.0, 0.0, 0.0, 0.0]]).expand(obs.shape[0], 4)


@pytest.fixture
def line(tmp_path) -> str:
    """A target flying along +x at 1 m/s from (2, 1, 1.2); the runs start behind it, level."""
    path = tmp_path / "line.csv"
    path.write_text("t,x,y,z\n" + "".join(f"{t},{2.0 + t},1.0,1.2\n" for t in range(6)))
    return str(path)


def test_the_perturbed_thrust_and_wind_reach_the_vehicle(line) -> None:
    """Hovering 0.3 s: nominally the drone holds its height and flies straight. With 80 % thrust
    it sinks by 70-100 % of the free deficit 0.5 (0.2 g) t^2 = 0.088 m (the rotors lag into it);
    in a 3 m/s wind from the side (towards +y) its drag, (k_lin 3 + k_quad 3^2) / m = 0.093 m/s^2,
    gives it 0.3 s x 0.093 = 0.028 m/s sideways."""
    spec = RunSpec(line, 1.0, 3.0, 180.0, 0.3)
    nominal = evaluate(Hover(), [spec]).drone_pos_w[0]
    assert np.abs(nominal[:, 2] - 1.2).max() < 1e-4 and np.abs(nominal[:, 1] - 1.0).max() < 1e-6
    sunk = 1.2 - evaluate(Hover(), [spec], perturbation=Perturbation(thrust_scale=0.8)).drone_pos_w[0, -1, 2]
    free = 0.5 * 0.2 * 9.81 * 0.3**2
    assert 0.7 * free < sunk < free, sunk
    windy = evaluate(Hover(), [spec], perturbation=Perturbation(wind_mps=3.0, wind_dir_deg=90.0))
    accel = (0.005 * 3.0 + 0.0031 * 3.0**2) / 0.46  # the visfly airframe's drag and mass
    assert windy.drone_vel_w[0, -1, 1] == pytest.approx(0.3 * accel, rel=0.02)


def test_the_detector_sees_the_true_camera_and_the_estimator_believes_the_configured_one() -> None:
    """A camera mounted 10 deg more pitched up than configured: the frames come from the true
    camera, the estimator places them with the configured one, so a target level with the drone
    3 m ahead lands 3 sin(10 deg) = 0.52 m low. Without the mount error it lands on it. (A
    slow circle: the range stays near 3 m; a named path, so the runs' noise keys are fixed.)"""
    spec = RunSpec("circle", 0.5, 3.0, 180.0, 0.6)
    for pitch, drop in ((0.0, 0.0), (10.0, 3.0 * math.sin(math.radians(10.0)))):
        r = evaluate(Hover(), [spec], perception=REALISTIC, perturbation=Perturbation(camera_pitch_deg=pitch))
        seen = r.perception["detected"][0]
        z = r.perception["detection_pos_w"][0, seen, 2]
        assert len(z) >= 3 and abs((r.target_pos_w[0, seen, 2] - z).mean() - drop) < 0.08, (pitch, z)


def test_the_realistic_sensor_is_flown_and_recorded() -> None:
    """``perception=`` realistic: the perception series come back, one row per run and step.
    Latency 2: no frame is delivered in the first two steps (0.03 and 0.06 s since the last
    one); from then on the time since a detection is 0 at a detection and grows by dt
    otherwise."""
    result = evaluate(Hover(), [RunSpec("circle", 1.0, 3.0, 180.0, 0.6)], perception=REALISTIC)
    p = result.perception
    assert p is not None and set(p) == PERCEPTION_KEYS
    assert all(v.shape[:2] == (1, 20) for v in p.values()) and p["detected"].dtype == np.bool_
    since, seen = p["since_detection_s"][0], p["detected"][0]
    assert since[:2] == pytest.approx([0.03, 0.06]) and not seen[:2].any() and seen.any()
    for k in range(1, 20):
        assert since[k] == pytest.approx(0.0 if seen[k] else since[k - 1] + 0.03), k
    assert evaluate(Hover(), [RunSpec("circle", 1.0, 3.0, 180.0, 0.06)]).perception is None  # ideal: none


def test_every_run_senses_through_the_sensor_asked_for() -> None:
    """A policy trained on a mix (perception_fraction 0: every agent on the true state) is
    evaluated with every run observing through the realistic sensor."""
    probe = Hover()
    evaluate(probe, [RunSpec("circle", 1.0, 3.0, 0.0, 0.03), RunSpec("8", 1.0, 3.0, 90.0, 0.03)],
             task_cfg=TaskConfig(perception_fraction=0.0), perception=REALISTIC)  # fmt: skip
    assert probe.start.perception is not None and probe.start.perception.active.tolist() == [True, True]


def test_padded_runs_are_dropped_from_the_perception_series() -> None:
    """One run flown in a block of 4 rows: every series, the perception ones too, has 1 row."""
    probe = Hover(batch_block=4)
    result = evaluate(probe, [RunSpec("circle", 1.0, 3.0, 0.0, 0.09)], perception=REALISTIC)
    assert probe.rows == {4} and result.e_h.shape == (1, 3)
    assert {k: v.shape[0] for k, v in result.perception.items()} == dict.fromkeys(PERCEPTION_KEYS, 1)


def test_rotorpy_flies_the_runs_with_its_configuration_unpadded() -> None:
    """``sim``: the task's quadrotor is RotorPy's, built around ours with the given configuration
    (not its default), and the batch is not padded (a padded RotorPy run costs seconds)."""
    sim = RotorPyConfig(aero=False, rates="rotorpy")
    probe = Hover(batch_block=4)
    result = evaluate(probe, [RunSpec("circle", 1.0, 3.0, 0.0, 0.06)], sim=sim)
    quad = probe.task.quad
    assert isinstance(quad, RotorPyQuadrotor) and quad.cfg == sim and quad.base.airframe.name == "visfly"
    assert probe.rows == {1} and result.e_h.shape == (1, 2)
    evaluate(probe, [RunSpec("circle", 1.0, 3.0, 0.0, 0.03)])
    assert not isinstance(probe.task.quad, RotorPyQuadrotor)  # without ``sim``: our simulator


def _stub_task(e_h, e_v, e_d) -> SimpleNamespace:
    """What _Recorder reads of a task, with hand-made image metrics (nothing lost but by death)."""
    n = len(e_h)
    metrics = (torch.tensor(e_h), torch.tensor(e_v), torch.tensor(e_d), torch.zeros(n, dtype=torch.bool))
    target = SimpleNamespace(pos_w=torch.tensor([[5.0, 0.0, 1.0]]).expand(n, 3), vel_w=torch.zeros(n, 3))
    return SimpleNamespace(
        metrics=lambda state: metrics,
        target_state=lambda t: target,
        cfg=SimpleNamespace(camera=CameraConfig()),
        target=SimpleNamespace(curvature=lambda t: torch.zeros(n)),
    )


def _stub_step(pos_z: float, terminated: list[bool]) -> SimpleNamespace:
    n = len(terminated)
    quad = SimpleNamespace(pos_w=torch.tensor([[0.0, 0.0, pos_z]]).repeat(n, 1), vel_w=torch.full((n, 3), -pos_z),
                           quat_wxyz=torch.tensor([[1.0, 0.0, 0.0, 0.0]]).repeat(n, 1))  # fmt: skip
    state = SimpleNamespace(quad=quad, time_s=torch.zeros(1), distance_m=torch.full((n,), 3.0))
    return SimpleNamespace(state=state, terminated=torch.tensor(terminated))


def test_a_terminated_runs_image_errors_are_the_worst_with_their_sign() -> None:
    """By hand, four runs; runs 1-3 terminate at the first step. A dead run's e is +-1 with the
    sign of its image error, +1 where that is exactly 0 (target on the centre line); a live
    run's is its own. From then on a dead run's drone record and e_d stay those of its terminal
    state while the live run's follow it."""
    rec = _Recorder(4, torch.device("cpu"))
    action = torch.zeros(4, 4)
    rec.add(_stub_task([0.25, -0.5, 0.0, 0.75], [-0.125, 0.0, -0.625, 0.375], [0.125, 0.25, 0.375, 0.5]),
            _stub_step(1.0, [False, True, True, True]), action)  # fmt: skip
    rec.add(_stub_task([0.5, 0.25, 0.375, -0.625], [0.5, -0.5, 0.0, 0.0], [1.125, 1.25, 1.375, 1.5]),
            _stub_step(2.0, [False, False, False, False]), action)  # fmt: skip
    a = rec.arrays(4)
    assert a["e_h"].tolist() == [[0.25, 0.5], [-1.0, 1.0], [1.0, 1.0], [1.0, -1.0]]
    assert a["e_v"].tolist() == [[-0.125, 0.5], [1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]]
    assert a["lost"].tolist() == [[False, False], [True, True], [True, True], [True, True]]
    assert a["e_d"].tolist() == [[0.125, 1.125], [0.25, 0.25], [0.375, 0.375], [0.5, 0.5]]
    assert a["drone_pos_w"][:, :, 2].tolist() == [[1.0, 2.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0]]
    assert a["drone_vel_w"][:, :, 2].tolist() == [[-1.0, -2.0], [-1.0, -1.0], [-1.0, -1.0], [-1.0, -1.0]]


def test_a_crashed_run_keeps_its_terminal_state(line) -> None:
    """Zero thrust from 1.2 m: the run terminates below the floor (z < 0) and its recorded drone
    position, velocity, attitude and e_d stay those of that step, not a free fall on."""
    result = evaluate(Drop(), [RunSpec(line, 1.0, 3.0, 90.0, 1.0)])
    z = result.drone_pos_w[0, :, 2]
    k = int(np.argmax(z < 0.0))
    assert 10 < k < 25 and result.lost[0, k:].all() and not result.lost[0, :k].any()
    for name in ("drone_pos_w", "drone_vel_w", "drone_quat_wxyz", "e_d"):
        series = getattr(result, name)[0]
        assert (series[k:] == series[k]).all(), name
    assert result.drone_vel_w[0, k, 2] < -4.0 < z[k]  # fell at > 4 m/s; the record is the position
    # Falling at 90 deg beside the target, it sees it to the left and above: both errors negative.
    assert (result.e_h[0, k:] == -1.0).all() and (result.e_v[0, k:] == -1.0).all()


def test_a_run_lost_at_its_first_step_level_with_the_target(line) -> None:
    """Started 13 m behind the target (beyond max_distance_m = 12): it terminates at the first
    step. Level with the target and the camera unpitched, its vertical image error is exactly 0;
    recorded is the worst, +1, for every step (not a perfectly centred 0)."""
    result = evaluate(Hover(), [RunSpec(line, 1.0, 13.0, 180.0, 0.09)])
    assert result.lost.tolist() == [[True] * 3]
    assert result.e_v.tolist() == [[1.0] * 3] and np.abs(result.e_h).tolist() == [[1.0] * 3]


def test_the_estimates_position_std_by_hand() -> None:
    """est_pos_std_m is the square root of the trace of the estimate's 3x3 position covariance,
    per run: (1 + 4 + 4) -> 3 m and (0.25 + 0.25 + 0.5) -> 1 m; the off-diagonal and velocity
    entries do not count."""
    cov = torch.zeros(2, 6, 6)
    cov[0, :3, :3] = torch.tensor([[1.0, 0.5, 0.2], [0.5, 4.0, 0.3], [0.2, 0.3, 4.0]])
    cov[1, :3, :3] = torch.diag(torch.tensor([0.25, 0.25, 0.5]))
    cov[:, 3:, 3:] = 100.0 * torch.eye(3)
    seen = Perceived(None, torch.ones(2, 3), torch.zeros(2, 3), cov, SimpleNamespace(valid=torch.tensor([True, False])),
                     torch.ones(2, 3))  # fmt: skip
    rec = _PerceptionRecorder()
    rec.add(seen, torch.tensor([0.0, 0.03]))
    rec.add(seen, torch.tensor([0.0, 0.06]))
    a = rec.arrays(2)
    assert a["est_pos_std_m"].tolist() == [[3.0, 3.0], [1.0, 1.0]]
    assert a["detected"].tolist() == [[True, True], [False, False]] and a["detected"].dtype == np.bool_
    np.testing.assert_allclose(a["since_detection_s"], [[0.0, 0.0], [0.03, 0.06]])
