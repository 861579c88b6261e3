"""Evaluation with the realistic sensor: the default path untouched, batch independence, the
perception series and summary, the perception suite and the `eval --sensor` option."""

import json

import numpy as np

from stabletracker.evaluation.policies import load_policy
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec
from stabletracker.evaluation.suites import suite_sensor, suite_specs
from stabletracker.task.perception import PerceptionConfig

SHIPPED = "checkpoints/shac_quick"
SPECS = [RunSpec("8", 1.5, 3.0, 0.0, 1.5), RunSpec("D", 3.0, 3.0, 90.0, 1.5)]


def _fields(result) -> dict[str, np.ndarray]:
    """Every per-run array of a result (first axis: runs)."""
    return {k: v for k, v in result.arrays().items() if k != "t_s"}


def test_ideal_sensing_is_the_default_evaluation_bit_for_bit() -> None:
    policy = load_policy(SHIPPED)
    plain = evaluate(policy, SPECS, seed=2)
    ideal = evaluate(policy, SPECS, seed=2, perception=PerceptionConfig())
    assert plain.perception is None and ideal.perception is None
    for key, value in _fields(plain).items():
        assert np.array_equal(value, _fields(ideal)[key]), key


def test_realistic_sensing_alone_equals_batched_and_records_the_estimate() -> None:
    policy = load_policy(SHIPPED)
    real = PerceptionConfig.from_spec("realistic")
    batch = evaluate(policy, SPECS, seed=2, perception=real)
    plain = evaluate(policy, SPECS, seed=2)
    assert not np.array_equal(batch.actions, plain.actions)  # the sensor reaches the policy
    for i, spec in enumerate(SPECS):
        alone = evaluate(policy, [spec], seed=2, perception=real)
        for key, value in _fields(alone).items():
            assert np.array_equal(value[0], _fields(batch)[key][i]), (i, key)
    p = batch.perception
    assert p is not None and p["detected"].shape == batch.lost.shape and p["detected"].dtype == np.bool_
    assert p["est_target_pos_w"].shape == batch.target_pos_w.shape
    # Latency 2: nothing delivered in the first two steps, then detections of the target in view
    # (5 % dropouts, and this run meets one 0.3 s burst).
    assert not p["detected"][:, :2].any() and p["detected"][0, 2:].mean() > 0.6
    err = np.linalg.norm(p["est_target_pos_w"] - batch.target_pos_w, axis=-1)
    assert err.mean() < 0.3  # a locked track stays on the target
    run = batch.summary()[0]["perception"]
    assert set(run) == {"detected_fraction", "est_pos_err_m", "max_gap_s"}
    assert 0.6 < run["detected_fraction"] <= 1.0 and "perception_detected" in batch.arrays()


def test_the_perception_suite_is_the_bars_d3_grid_with_the_realistic_sensor() -> None:
    specs = suite_specs("perception")
    assert len(specs) == 72 and {s.distance_m for s in specs} == {3.0}
    assert {s.trajectory for s in specs} == {"8", "B", "D"}
    assert set(specs) <= set(suite_specs("bar"))
    assert suite_sensor("perception") == "realistic" and suite_sensor("bar") == suite_sensor(None) == "ideal"




def test_eval_sensor_realistic_on_a_short_grid(cli) -> None:
    argv = ["eval", "--policy", SHIPPED, "--trajectory", "8", "--speed", "1.5", "3", "--duration", "1", "--json"]
    code, out, err = cli([*argv, "--sensor", "realistic,latency_steps=3"])
    assert code == 0, err
    doc = json.loads(out)
    assert len(doc["runs"]) == 2 and all("perception" in r for r in doc["runs"])
    code, out, _ = cli(argv)
    assert code == 0 and all("perception" not in r for r in json.loads(out)["runs"])


def test_bad_sensor_options_are_one_line_errors(cli) -> None:
    for spec, message in (("foo", "--sensor: must be one of"), ("realistic,latency_steps=-1", "latency_steps")):
        code, out, err = cli(["eval", "--duration", "1", "--sensor", spec])
        assert code == 2 and out == ""
        assert err.startswith("error: ") and message in err and err.count("\n") == 1
