"""Every number a user types is checked against its range before any work: one line naming the
key and the limit, exit 2 (issue #23, "Nothing a user types breaks it")."""

from pathlib import Path

import pytest

from stabletracker.errors import ConfigError
from stabletracker.evaluation.perturb import Perturbation
from stabletracker.training import plan_training

SHIPPED = str(Path(__file__).resolve().parent.parent / "checkpoints" / "shac_quick" / "policy.pt")


@pytest.fixture(autouse=True)
def _process_flags_untouched(monkeypatch):
    """fly/train in process would set the thread count and flush subnormals for the whole test
    process (runtime.configure_process); what these tests check comes before either matters."""
    monkeypatch.setattr("stabletracker.runtime.configure_process", lambda *a, **k: None)

TRAIN_OVERRIDES = {  # override: what the one line says
    "actor_lr=-1": "actor_lr must be >= 0 and finite (0: frozen), got -1",
    "critic_lr=-1e-3": "critic_lr must be >= 0 and finite",
    "actor_lr=.inf": "actor_lr must be >= 0 and finite (0: frozen), got inf",
    "critic_lr=.nan": "critic_lr: expected a number, got nan",
    "betas=[1.0,0.9]": "betas must each lie in [0, 1)",
    "betas=[-0.1,0.9]": "betas must each lie in [0, 1)",
    "checkpoint_every_steps=0": "checkpoint_every_steps must be >= 1, got 0",
    "test_every_steps=0": "test_every_steps must be >= 1, got 0",
    "weight_decay=-1": "weight_decay must be >= 0 and finite",
    "actor_grad_clip=.inf": "actor_grad_clip must be > 0 and finite",
    "lr_final_fraction=2": "lr_final_fraction must lie in [0, 1]",
    "target_polyak=0": "target_polyak must lie in (0, 1]",
    "init_std=0": "init_std must be > 0 and finite",
    "task.reward.perception=.inf": "reward perception must be finite, got inf",
    "task.reward.distance=-.inf": "reward distance must be finite, got -inf",
    "task.perception.sensor.latency_steps=1000000": "sensor.latency_steps must be an integer in 0..100 (3 s)",
    "task.sim.command_delay_steps=1000000": "command_delay_steps must lie in 0..100 control steps",
    "task.reward.relative_velocity_slow=-1": "reward relative_velocity_slow must be >= 0",
    # the tiny preset has no trim: a range trim alone would be silently ignored
    "trim_range=true": "trim_range=true needs trim=true",
}


def test_a_range_trim_of_a_policy_that_observes_no_distance_is_refused(tmp_path):
    # the tiny preset observes no d: trained for the whole budget, the range trim would be skipped
    with pytest.raises(ConfigError, match="trim_range=true needs task.obs_distance=true and a task.distance_range_m"):
        plan_training("shac", "tiny", tmp_path / "run", 0, "train", None, ["trim=true", "trim_range=true"])
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("item", sorted(TRAIN_OVERRIDES))
def test_a_train_override_out_of_range_is_refused_before_training(tmp_path, item):
    with pytest.raises(ConfigError) as info:
        plan_training("shac", "tiny", tmp_path / "run", 0, "stabletracker train", None, [item])
    assert TRAIN_OVERRIDES[item] in str(info.value) and "\n" not in str(info.value)
    assert not (tmp_path / "run").exists()  # nothing written


PERTURBATIONS = {
    "wind_mps=1e6": "wind_mps must lie in [0, 20] m/s, got 1000000.0",
    "gust_mps=21": "gust_mps must lie in [0, 20] m/s",
    "mass_scale=1e-9": "mass_scale must lie in [0.25, 4], got 1e-09",
    "inertia_scale=5": "inertia_scale must lie in [0.25, 4]",
    "thrust_scale=4.5": "thrust_scale must lie in [0.25, 4]",
    "motor_time_constant_s=3": "motor_time_constant_s must lie in [0, 0.5] s",
    "command_delay_steps=11": "command_delay_steps must lie in 0..10 control steps",
    "wind_dir_deg=.inf": "wind_dir_deg must be a finite angle",
}


@pytest.mark.parametrize("item", sorted(PERTURBATIONS))
def test_a_perturbation_beyond_the_physical_bounds_is_refused(item):
    with pytest.raises(ConfigError, match="^--perturb: ") as info:
        Perturbation.from_items([item])
    assert PERTURBATIONS[item] in str(info.value)


def test_the_bounds_themselves_are_accepted():
    p = Perturbation.from_items(["wind_mps=20", "mass_scale=0.8", "inertia_scale=4", "command_delay_steps=10"])
    assert p.wind_mps == 20 and p.command_delay_steps == 10


CLI_ERRORS = {  # argv: what the one line says
    ("eval", "--duration", "0.01"): "0.01 s is outside 1..3600 s",
    ("eval", "--duration", "1e9"): "1e+09 s is outside 1..3600 s",
    ("eval", "--seed", "-1"): "seed -1 is outside 0 to 2**63-1",
    ("eval", "--seed", str(2**64)): f"seed {2**64} is outside 0 to 2**63-1",
    ("train", "--preset", "tiny", "--seed", str(2**63)): "is outside 0 to 2**63-1",
    ("sweep", "--preset", "tiny", "--duration", "0.5", "--out", "OUT"): "0.5 s is outside 1..3600 s",
    ("sim-vehicle", "--duration-s", "nan"): "'nan' is not a finite number of seconds",
    ("fly", "--policy", SHIPPED, "--connect", "udpin:127.0.0.1:14540", "--origin", "nan,0,0"):
        "--origin must be LAT,LON,ALT, three finite numbers",
    ("fly", "--policy", SHIPPED, "--connect", "udpin:127.0.0.1:14540", "--origin", "91,0,0"):
        "need -90 <= LAT <= 90 deg",
    ("fly", "--policy", SHIPPED, "--connect", "udpin:127.0.0.1:99999"): "port 99999 is outside 1..65535",
    ("fly", "--policy", SHIPPED, "--connect", "udpin:127.0.0.1:0"): "port 0 is outside 1..65535",
    ("fly", "--policy", SHIPPED, "--connect", "udpin:127.0.0.1:14540", "--target", "udp:0.0.0.0:0"):
        "bad target source 'udp:0.0.0.0:0'",
}


@pytest.mark.parametrize("argv", sorted(CLI_ERRORS), ids=" ".join)
def test_a_number_out_of_range_on_the_command_line_is_one_line_exit_2(tmp_path, cli, argv):
    code, out, err = cli([str(tmp_path / "out") if a == "OUT" else a for a in argv])
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1, err
    assert CLI_ERRORS[argv] in err and "Traceback" not in err
