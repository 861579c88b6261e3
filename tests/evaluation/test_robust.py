"""The robustness bar (evaluation/robust.py): its checks on hand-made runs, one row per condition,
each row the plain `eval --perturb/--sensor` of the same runs, and a run the same alone or batched."""

import pytest
import torch

from stabletracker.evaluation.compare import evaluate_policies
from stabletracker.evaluation.perturb import Perturbation
from stabletracker.evaluation.policies import load_policy
from stabletracker.evaluation.robust import ROBUST_CONDITIONS, Condition, condition_checks, evaluate_robust
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec
from stabletracker.evaluation.suites import suite_specs
from stabletracker.task.perception import PerceptionConfig

SHIPPED = "checkpoints/shac_quick"


def _run(speed: float, e_h: float = 0.01, e_v: float = 0.02, e_d: float = 0.1, lost: float = 0.0) -> dict:
    return {"speed": speed, "mae": {"e_H": e_h, "e_V": e_v, "e_d": e_d}, "lost_fraction": lost}


def test_checks_by_hand() -> None:
    runs = [_run(0.5), _run(1.5, e_v=0.14), _run(2.0), _run(3.0, lost=0.03), _run(3.0, lost=0.0)]
    bar = condition_checks(runs, 0.02)["checks"]
    assert bar["slow (<=1.5 m/s) mean |e_V|"]["value"] == pytest.approx(0.08)  # (0.02 + 0.14) / 2
    fast = bar["mean lost fraction at 3.0 m/s"]
    assert fast["value"] == pytest.approx(0.015) and fast["pass"]
    assert condition_checks(runs, 0.01)["pass"] is False
    lost_slow = runs + [_run(2.0, lost=0.001)]
    assert not condition_checks(lost_slow, 0.02)["checks"]["max lost fraction at <=2.0 m/s"]["pass"]


def test_the_suite_is_the_bars_d3_grid_and_the_conditions_are_the_issues() -> None:
    specs = suite_specs("robust")
    assert len(specs) == 72 and {s.distance_m for s in specs} == {3.0}
    assert {s.trajectory for s in specs} == {"8", "B", "D"}
    assert sorted({s.speed_mps for s in specs}) == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    assert len(ROBUST_CONDITIONS) == 9 and ROBUST_CONDITIONS[-1].lost_fast_max == 0.05
    assert not any(s.trajectory in ("8", "B", "D") for s in suite_specs("robust_validation"))


def test_each_row_is_the_plain_perturbed_evaluation_of_the_same_runs() -> None:
    specs = [RunSpec("8", 3.0, 3.0, 0.0, 2.0), RunSpec("D", 1.0, 3.0, 90.0, 2.0)]
    cond = Condition("delay and sensor", ("command_delay_steps=1", "thrust_scale=0.9"), "realistic")
    doc = evaluate_robust([SHIPPED], specs, seed=3, conditions=(ROBUST_CONDITIONS[0], cond))
    plain = evaluate_policies([SHIPPED], specs, seed=3, sensor="realistic",
                              perturb=["command_delay_steps=1", "thrust_scale=0.9"])  # fmt: skip
    assert doc["conditions"][1]["policies"][0]["runs"] == plain["policies"][0]["runs"]
    assert doc["conditions"][1]["perturbation"] == {"command_delay_steps": 1, "thrust_scale": 0.9}
    assert doc["conditions"][0]["policies"][0]["runs"] != plain["policies"][0]["runs"]
    assert set(doc["pass"]) == {doc["conditions"][0]["policies"][0]["label"]}


def test_a_robust_run_is_the_same_alone_or_batched() -> None:
    policy = load_policy(SHIPPED)
    specs = [RunSpec(t, v, 3.0, p, 3.0) for t in ("B", "D") for v in (1.0, 3.0) for p in (0.0, 270.0)]
    perturbation = Perturbation.from_items(["command_delay_steps=2", "motor_time_constant_s=0.06", "wind_mps=3",
                                            "gust_mps=1.5"])  # fmt: skip
    sensor = PerceptionConfig.from_spec("realistic")
    batch = evaluate(policy, specs, seed=1, perception=sensor, perturbation=perturbation)
    alone = evaluate(policy, [specs[5]], seed=1, perception=sensor, perturbation=perturbation)
    assert torch.equal(torch.as_tensor(batch.e_v[5]), torch.as_tensor(alone.e_v[0]))
    assert torch.equal(torch.as_tensor(batch.drone_pos_w[5]), torch.as_tensor(alone.drone_pos_w[0]))


def test_evaluation_flies_the_runs_conditions_not_the_training_randomisation() -> None:
    # A policy trained with randomisation and drone-like paths stores them in its task; evaluation
    # must fly the nominal vehicle (or --perturb's) on the runs' own targets.
    from stabletracker.evaluation.rollout import _eval_task
    from stabletracker.task import TaskConfig
    from stabletracker.task.randomisation import RandomisationConfig

    trained = TaskConfig(randomisation=RandomisationConfig(mass_scale=(0.8, 1.2)), agile_fraction=0.5)
    task, state, _ = _eval_task(load_policy(SHIPPED), [RunSpec("8", 1.5)], trained, 10, 0, "cpu")
    assert task.randomisation is None and state.world is None and task.target.names == ("8",)


def test_another_airframe_reaches_the_simulator_and_the_record() -> None:
    """``eval --airframe`` flies the runs on that vehicle (its own mass, rotors and flight
    controller): the same runs as the rollout given a task on that airframe, unlike the policy's
    own; recorded in the doc and passed through each robustness condition; a bad name is refused
    before any run."""
    from dataclasses import replace

    from stabletracker.errors import ConfigError
    from stabletracker.evaluation.policies import task_config_for

    specs = [RunSpec("8", 3.0, 3.0, 0.0, 2.0), RunSpec("D", 1.0, 3.0, 90.0, 2.0)]
    other = evaluate_policies([SHIPPED], specs, seed=1, airframe="tracker1kg")
    own = evaluate_policies([SHIPPED], specs, seed=1)
    policy = load_policy(SHIPPED)
    task = replace(task_config_for([SHIPPED], [policy]), airframe="tracker1kg")
    direct = evaluate(policy, specs, task_cfg=task, seed=1).summary()
    assert other["policies"][0]["runs"] == direct and other["airframe"] == "tracker1kg"
    assert own["policies"][0]["runs"] != direct and "airframe" not in own
    doc = evaluate_robust([SHIPPED], specs, seed=1, conditions=ROBUST_CONDITIONS[:1], airframe="tracker1kg")
    assert doc["conditions"][0]["policies"][0]["runs"] == direct and doc["airframe"] == "tracker1kg"
    with pytest.raises(ConfigError, match="^unknown airframe 'nope'"):
        evaluate_policies([SHIPPED], specs, airframe="nope")
