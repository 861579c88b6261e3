"""``eval --perturb``: each key changes the simulated quantity and nothing the policy was told, the
delay shifts the response by exactly k steps, the camera error moves only the image, gusts are the
same alone or batched, and bad keys or values are one-line errors."""

import json

import numpy as np
import pytest
import torch

from stabletracker.cli import main
from stabletracker.errors import ConfigError
from stabletracker.evaluation.perturb import Perturbation
from stabletracker.evaluation.policies import load_policy
from stabletracker.evaluation.rollout import _eval_task, evaluate
from stabletracker.evaluation.spec import RunSpec
from stabletracker.task import CameraConfig, TaskConfig
from stabletracker.task.perception import PerceptionConfig
from stabletracker.task.wind import WindConfig, wind_velocity

SHIPPED = "checkpoints/shac_quick"
SPECS = [RunSpec("8", 1.5, 3.0, 0.0, 0.5), RunSpec("D", 3.0, 3.0, 180.0, 0.5)]


class _Scripted:
    """Hover until step ``at``, then a roll-rate command: when the drone first turns shows the delay."""

    name = "scripted"
    obs_keys: dict = {}  # noqa: RUF012 - the Policy protocol (never mutated)
    batch_block = 1

    def __init__(self, at: int) -> None:
        self.at, self.k = at, 0

    def reset(self, task, state) -> None:
        self.hover, self.k = task.quad.hover_action, 0

    def act(self, task, state, obs):
        self.k += 1
        roll = torch.tensor([0.0, 0.2, 0.0, 0.0]) if self.k > self.at else torch.zeros(4)
        return (self.hover + roll).expand(obs.shape[0], 4)


def test_each_key_changes_the_simulated_quantity_and_not_the_controllers_model() -> None:
    policy = load_policy("follower")
    nominal, *_ = _eval_task(policy, SPECS, TaskConfig(), 10, 0, "cpu")
    cases = {
        "mass_scale=1.2": lambda t: t.quad.body_mass_kg == pytest.approx(1.2 * nominal.quad.mass_kg),
        "inertia_scale=0.7": lambda t: t.quad.body_inertia_kgm2 == pytest.approx(
            [0.7 * j for j in nominal.quad.inertia_kgm2]),
        "thrust_scale=0.8": lambda t: t.quad.thrust_gain == 0.8,
        "motor_time_constant_s=0.06": lambda t: t.quad.motor_alpha == pytest.approx(1 - np.exp(-0.005 / 0.06)),
        "command_delay_steps=3": lambda t: t.cfg.sim.command_delay_steps == 3,
        "camera_pitch_deg=-5": lambda t: t.cfg.camera.mount_pitch_deg == -5.0,
        "wind_mps=3": lambda t: t.wind == WindConfig(3.0, 0.0, 0.0),
    }  # fmt: skip
    for item, check in cases.items():
        task, *_ = _eval_task(policy, SPECS, TaskConfig(), 10, 0, "cpu", Perturbation.from_items([item]))
        assert check(task), item
        # What the controllers read stays the airframe's: the SO(3) baselines' thrust map and hover.
        assert task.quad.mass_kg == nominal.quad.mass_kg and task.quad.inertia_kgm2 == nominal.quad.inertia_kgm2
        assert torch.equal(task.quad.hover_action, nominal.quad.hover_action)
    assert nominal.wind is None and nominal.quad.thrust_gain == 1.0


@pytest.mark.parametrize("k", [1, 3])
def test_command_delay_shifts_the_response_by_exactly_k_steps(k: int) -> None:
    spec = [RunSpec("8", 1.5, 3.0, 0.0, 0.5)]
    first_turn = []
    for delay in (0, k):
        res = evaluate(_Scripted(at=4), spec, perturbation=Perturbation(command_delay_steps=delay))
        quat = res.drone_quat_wxyz[0]
        first_turn.append(int(np.argmax(np.any(quat != quat[0], axis=-1))))
    # Commanded at step 5 (sample index 4 is after the 5th step), applied k steps later.
    assert first_turn == [4, 4 + k]


def test_camera_pitch_error_moves_the_image_not_the_flight() -> None:
    policy = load_policy(SHIPPED)
    plain = evaluate(policy, SPECS)
    tilted = evaluate(policy, SPECS, perturbation=Perturbation.from_items(["camera_pitch_deg=5"]))
    assert np.array_equal(plain.drone_pos_w, tilted.drone_pos_w) and np.array_equal(plain.actions, tilted.actions)
    # Tilted up, the camera sees the target lower in the image: e_V grows (v grows down).
    assert (tilted.e_v - plain.e_v).mean() > 0.05


def test_gusts_are_the_same_alone_or_batched_and_have_the_stated_rms() -> None:
    cfg = WindConfig(speed_mps=3.0, direction_deg=90.0, gust_mps=1.5)
    keys = torch.tensor([11, -5, 2**40], dtype=torch.long)
    t = torch.full((3,), 12.34, dtype=torch.float32)
    batched = wind_velocity(cfg, keys, t)
    assert torch.equal(batched[1:2], wind_velocity(cfg, keys[1:2], t[1:2]))
    # 2000 s at 10 Hz: mean = the constant wind (towards +y), RMS of the gust = 1.5 m/s per axis.
    time_s = torch.arange(0, 2000, 0.1, dtype=torch.float64)
    w = wind_velocity(cfg, torch.full_like(time_s, 7, dtype=torch.long), time_s)
    assert torch.allclose(w.mean(0), torch.tensor([0.0, 3.0, 0.0], dtype=torch.float64), atol=0.02)
    assert torch.allclose((w - w.mean(0)).pow(2).mean(0).sqrt(), torch.full((3,), 1.5, dtype=torch.float64), rtol=0.01)


def test_a_windy_run_is_the_same_alone_or_batched_and_differs_from_still_air() -> None:
    policy = load_policy(SHIPPED)
    windy = Perturbation.from_items(["wind_mps=3", "gust_mps=1.5"])
    both = evaluate(policy, SPECS, perturbation=windy)
    alone = evaluate(policy, SPECS[1:], perturbation=windy)
    assert np.array_equal(both.drone_pos_w[1:], alone.drone_pos_w)
    assert not np.array_equal(both.drone_pos_w, evaluate(policy, SPECS).drone_pos_w)


def test_bad_perturbations_are_one_line_errors(capsys) -> None:
    for items, message in (
        (["mass_scal=1.2"], "unknown key 'mass_scal'"),
        (["mass_scale=-1"], "mass_scale must be positive"),
        (["command_delay_steps=1.5"], "command_delay_steps: expected an integer"),
        (["gust_mps=nan"], "gust_mps"),
        (["camera_pitch_deg=95"], "camera_pitch_deg"),
        (["wind_mps"], "not of the form key=value"),
        (["thrust_scale=0.2"], "thrust_scale must lie in [0.25, 4], got 0.2"),  # was "cannot hover" at the task
        (["mass_scale=1.2", "wind_mps=2", "mass_scale=1.5"],  # was the last one, 1.5, without a word
         "--perturb: key 'mass_scale' is given twice (mass_scale=1.2 and mass_scale=1.5); give it once"),
    ):
        argv = ["eval", "--duration", "1"] + [a for i in items for a in ("--perturb", i)]
        assert main(argv) == 2, items
        out, err = capsys.readouterr()
        assert out == "" and err.startswith("error: ") and message in err and err.count("\n") == 1, err
    with pytest.raises(ConfigError, match="mount_pitch_deg"):  # the error with the configured pitch added
        Perturbation(camera_pitch_deg=60).task_config(TaskConfig(camera=CameraConfig(mount_pitch_deg=40)))


def test_eval_perturb_on_a_short_grid_records_the_perturbation(tmp_path, capsys) -> None:
    argv = ["eval", "--policy", SHIPPED, "--policy", "follower", "--trajectory", "8", "--speed", "1.5", "3",
            "--duration", "1", "--perturb", "mass_scale=1.2", "--perturb", "command_delay_steps=2",
            "--out", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    doc = json.loads((tmp_path / "eval.json").read_text())
    assert doc["perturbation"] == {"mass_scale": 1.2, "command_delay_steps": 2}
    assert [len(p["runs"]) for p in doc["policies"]] == [2, 2]


def test_camera_pitch_error_biases_the_realistic_sensors_estimate() -> None:
    # The image comes from the tilted camera, the estimator back-projects through the configured
    # one: the target seems 5 deg higher, ~3 m * tan(5 deg) = 0.26 m at d = 3 m.
    policy, realistic = load_policy("follower"), PerceptionConfig.from_spec("realistic")
    err = []
    for pitch in (0.0, 5.0):
        res = evaluate(policy, SPECS[:1], perception=realistic, perturbation=Perturbation(camera_pitch_deg=pitch))
        err.append(res.summary()[0]["perception"]["est_pos_err_m"])
    assert err[1] > err[0] + 0.1
