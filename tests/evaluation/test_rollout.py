"""Batched closed-loop evaluation: batch independence, determinism, the summary schema, errors.

Runs are short (1 s = round(1 / 0.03) = 33 control steps) to keep the file fast: a control step
of a small batch costs ~10 ms of Python dispatch.
"""

import json
import math

import numpy as np
import pytest
import torch

from stabletracker.baselines.follower import FollowerPolicy
from stabletracker.errors import ConfigError, DataError
from stabletracker.evaluation.output import EvalResult
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec, build_target

SERIES = ("e_h", "e_v", "e_d", "lost", "drone_pos_w", "target_pos_w", "actions", "curvature_inv_m")
SPECS = [
    RunSpec("circle", 1.5, 3.0, 0.0, 1.0),
    RunSpec("8", 2.0, 1.5, 90.0, 1.0),
    RunSpec("B", 1.0, 4.5, 180.0, 1.0),
]


class NoisyObsPolicy:
    """Follower plus a small term of the (noisy) observation: its actions depend on obs noise."""

    name = "noisy-obs"
    obs_keys: dict = {}  # noqa: RUF012 - the Policy protocol (never mutated)
    batch_block = 1

    def __init__(self) -> None:
        self.follower = FollowerPolicy()

    def reset(self, task, state) -> None:
        self.follower.reset(task, state)

    def act(self, task, state, obs: torch.Tensor) -> torch.Tensor:
        nudge = torch.zeros_like(obs[:, :4])
        nudge[:, 1:] = 0.2 * obs[:, 10:13]  # the relative target position, noise sigma 0.02 m
        return (self.follower.act(task, state, obs) + nudge).clamp(-1.0, 1.0)


class DropPolicy:
    """Zero thrust: the drone falls and crashes."""

    name = "drop"
    obs_keys: dict = {}  # noqa: RUF012 - the Policy protocol (never mutated)
    batch_block = 1

    def reset(self, task, state) -> None:
        return None

    def act(self, task, state, obs: torch.Tensor) -> torch.Tensor:
        return torch.tensor([[-1.0, 0.0, 0.0, 0.0]]).expand(obs.shape[0], 4)


def _row(result: EvalResult, i: int) -> dict[str, np.ndarray]:
    return {k: getattr(result, k)[i] for k in SERIES}


def test_a_run_in_a_batch_equals_the_run_alone() -> None:
    batch = evaluate(FollowerPolicy(), SPECS, seed=3)
    assert batch.e_h.shape == (3, 33) and batch.drone_pos_w.shape == (3, 33, 3)
    assert batch.actions.shape == (3, 33, 4) and batch.lost.dtype == np.bool_
    for i in (0, 2):
        alone = evaluate(FollowerPolicy(), [SPECS[i]], seed=3)
        for key, value in _row(alone, 0).items():
            assert np.array_equal(value, _row(batch, i)[key]), (i, key)
        assert alone.summary()[0] == batch.summary()[i]


def test_deterministic_given_the_seed() -> None:
    # The policy reads the noisy observation, so the seed matters: same seed -> same series,
    # another seed -> other actions.
    a = evaluate(NoisyObsPolicy(), SPECS[:2], seed=5)
    b = evaluate(NoisyObsPolicy(), SPECS[:2], seed=5)
    for i in range(2):
        for key, value in _row(a, i).items():
            assert np.array_equal(value, _row(b, i)[key]), (i, key)
    c = evaluate(NoisyObsPolicy(), SPECS[:2], seed=6)
    assert not np.array_equal(a.actions, c.actions)


def test_summary_schema_and_types() -> None:
    # Integer inputs still give floats in the summary (the JSON schema says float).
    specs = [RunSpec("circle", 1, 3, 90, 1), RunSpec("D", 2.5, 1.5, 270.0, 1.0)]
    result = evaluate(FollowerPolicy(), specs)
    runs = result.summary()
    assert len(runs) == 2
    keys = {
        "trajectory", "speed", "distance", "perspective_deg", "duration_s", "start_tilt_deg", "mae", "std",
        "lost_fraction", "motion",
    }  # fmt: skip
    for run, spec in zip(runs, specs, strict=True):
        motion_types = {k: type(v) for k, v in run["motion"].items()}
        assert motion_types == {"rel_speed_mps": float, "height_above_target_m": float}
        assert set(run) == keys
        assert type(run["trajectory"]) is str and run["trajectory"] == spec.trajectory
        for k in ("speed", "distance", "perspective_deg", "duration_s", "start_tilt_deg", "lost_fraction"):
            assert type(run[k]) is float, (k, run[k])
        assert (run["speed"], run["distance"], run["perspective_deg"], run["duration_s"]) == (
            float(spec.speed_mps),
            float(spec.distance_m),
            float(spec.perspective_deg),
            float(spec.duration_s),
        )
        for block in ("mae", "std"):
            assert set(run[block]) == {"e_H", "e_V", "e_d"}
            assert all(type(v) is float and math.isfinite(v) for v in run[block].values())
        assert 0.0 <= run["lost_fraction"] <= 1.0
    assert json.loads(json.dumps(runs)) == runs  # plain JSON types all the way down
    # The accuracy numbers are the mean absolute errors of the recorded series.
    for i, run in enumerate(runs):
        assert run["mae"]["e_d"] == pytest.approx(np.abs(result.e_d[i]).mean(), rel=1e-6)
        assert run["mae"]["e_H"] == pytest.approx(np.abs(result.e_h[i]).mean(), rel=1e-6)
        assert run["lost_fraction"] == pytest.approx(result.lost[i].mean())


def test_a_csv_trajectory(tmp_path) -> None:
    # Straight line along +x at 1 m/s from (2, 1, 1.2), t = 0..5 s (spline of linear data = line).
    path = tmp_path / "line.csv"
    path.write_text("t,x,y,z\n" + "".join(f"{t},{2.0 + t},1.0,1.2\n" for t in range(6)))
    result = evaluate(FollowerPolicy(), [RunSpec(str(path), 1.0, 3.0, 180.0, 1.0)])
    (run,) = result.summary()
    assert run["trajectory"] == str(path) and run["lost_fraction"] == 0.0
    # After k steps the target is at x = 2 + 0.03 k: 2.03 after the first, 2 + 0.99 after the 33rd.
    assert np.allclose(result.target_pos_w[0, 0], [2.03, 1.0, 1.2], atol=1e-4)
    assert np.allclose(result.target_pos_w[0, -1], [2.99, 1.0, 1.2], atol=1e-4)
    # Started behind it (180 deg: at x = 2 - 3 = -1) and following.
    assert result.drone_pos_w[0, 0, 0] < 0.0 and run["mae"]["e_d"] < 0.1


def test_a_crashed_run_counts_as_lost_from_then_on() -> None:
    result = evaluate(DropPolicy(), [RunSpec("circle", 1.5, 3.0, 0.0, 1.0)])
    # Free fall from 1.5 m takes >= sqrt(2 * 1.5 / 9.81) = 0.55 s = 18 steps; then it is dead.
    z = result.drone_pos_w[0, :, 2]
    dead_from = int(np.argmax(z < 0.0))
    assert 15 <= dead_from < 30
    assert result.lost[0, dead_from:].all()
    assert (np.abs(result.e_h[0, dead_from:]) == 1.0).all()
    assert (np.abs(result.e_v[0, dead_from:]) == 1.0).all()
    (run,) = result.summary()
    assert run["lost_fraction"] >= (33 - dead_from) / 33


def test_build_target_kinds(tmp_path) -> None:
    for name in ("8", "B", "D", "circle"):
        assert build_target(RunSpec(name, 1.0)).names == (name,)
    with pytest.raises(ConfigError, match="unknown trajectory 'circel'"):
        build_target(RunSpec("circel", 1.0))
    with pytest.raises(DataError, match="not found"):
        build_target(RunSpec(str(tmp_path / "missing.csv"), 1.0))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"speed_mps": 0.0},
        {"speed_mps": -1.0},
        {"speed_mps": float("nan")},
        {"speed_mps": float("inf")},
        {"distance_m": 0.0},
        {"distance_m": float("inf")},
        {"duration_s": -2.0},
        {"duration_s": float("inf")},
        {"perspective_deg": float("nan")},
    ],
)
def test_bad_run_spec(kwargs: dict) -> None:
    args = {"trajectory": "circle", "speed_mps": 1.0, **kwargs}
    with pytest.raises(ConfigError):
        RunSpec(**args)


def test_bad_batches() -> None:
    with pytest.raises(ConfigError, match="same duration"):
        evaluate(
            FollowerPolicy(), [RunSpec("circle", 1.0, duration_s=2.0), RunSpec("8", 1.0, duration_s=3.0)]
        )
    with pytest.raises(ConfigError):
        evaluate(FollowerPolicy(), [])
    with pytest.raises(ConfigError, match="unknown trajectory"):
        evaluate(
            FollowerPolicy(), [RunSpec("circle", 1.0, duration_s=2.0), RunSpec("spiral", 1.0, duration_s=2.0)]
        )


def test_a_learned_policy_run_in_a_batch_equals_the_run_alone(tmp_path) -> None:
    # With a learned actor the observation noise matters (the follower ignores it): each run's
    # noise stream is keyed by (seed, run), so alone and batched are bit-identical, for the paper's
    # observation and for the distance-conditioned one.
    import torch

    from stabletracker.algorithms.common.networks import GaussianActor
    from stabletracker.algorithms.common.policy import LearnedPolicy, save_policy
    from stabletracker.task import TaskConfig

    specs = [RunSpec("8", 1.5, 3.0, 0.0, 2.0), RunSpec("B", 3.0, 4.5, 90.0, 2.0), RunSpec("val3", 2.0, 1.5, 180.0, 2.0)]
    for keys, width in (({}, 16), ({"obs_distance": True, "obs_attitude": "heading"}, 18)):
        torch.manual_seed(1)
        actor = GaussianActor(width, 4, (64, 64), action_bias=torch.tensor([-0.33, 0.0, 0.0, 0.0]))
        actor.norm.update(torch.randn(256, width))
        save_policy(tmp_path / "p.pt", actor, "shac", (64, 64), True, TaskConfig(**keys))
        policy = LearnedPolicy.load(tmp_path / "p.pt")
        batch = evaluate(policy, specs, seed=3)
        for i, spec in enumerate(specs):
            alone = evaluate(policy, [spec], seed=3)
            for key, value in _row(alone, 0).items():
                assert np.array_equal(value, _row(batch, i)[key]), (keys, i, key)
        # Another seed is other noise: the runs differ (the noise reaches the policy).
        other = evaluate(policy, specs[:1], seed=4)
        assert not np.array_equal(other.actions[0], batch.actions[0])
    # Batches across the kernels' block sizes (vector tails, GEMM row paths): 1, 17 and 20 runs
    # inside one of 36 (before the padding to whole blocks they differed by ~1e-6 after 1 s).
    grid = [RunSpec(t, 3.0, d, p, 1.0) for t in ("8", "B", "D") for d in (1.5, 3.0, 4.5)
            for p in (0.0, 90.0, 180.0, 270.0)]  # fmt: skip
    full = evaluate(policy, grid, seed=0)
    for idx in ([5], list(range(0, 34, 2)), list(range(20))):
        part = evaluate(policy, [grid[i] for i in idx], seed=0)
        assert np.array_equal(part.e_h, full.e_h[idx]) and np.array_equal(part.e_d, full.e_d[idx]), len(idx)
        assert np.array_equal(part.drone_pos_w, full.drone_pos_w[idx]), len(idx)
