"""Desired distance in evaluation: per-run d, scheduled changes, response times, and policies
that observe d (18 numbers) next to the paper's (16)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import LearnedPolicy, save_policy
from stabletracker.baselines.follower import FollowerPolicy
from stabletracker.errors import ConfigError
from stabletracker.evaluation.metrics import distance_responses
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec
from stabletracker.evaluation.suites import suite_specs
from stabletracker.task import TaskConfig


def test_distance_response_on_a_hand_made_series() -> None:
    # d: 3 m for samples 0-9, then 1 m (a change of -2 m at sample 10, t = 1.0 s with dt 0.1 s).
    # Range: 3.0 until 9, then 2.5, 2.0, 1.5, 1.0 (progress 0.25, 0.5, 0.75, 1.0: 90 % first at
    # sample 13, rise 0.3 s), an overshoot to 0.5 (outside the 0.2 m band), 0.875 (inside), then
    # 1.0: the range is in the band for good from sample 15, settle 0.5 s.
    rng = np.array([3.0] * 10 + [2.5, 2.0, 1.5, 1.0, 0.5, 0.875] + [1.0] * 4)
    desired = np.array([3.0] * 10 + [1.0] * 10)
    (rows,) = distance_responses((rng - desired)[None], desired[None], 0.1)
    (row,) = rows
    assert row["from_m"] == 3.0 and row["to_m"] == 1.0 and row["t_s"] == pytest.approx(1.0)
    assert row["rise_s"] == pytest.approx(0.3) and row["settle_s"] == pytest.approx(0.5)
    # No change, no rows; a change never followed gives None (JSON null: NaN is no JSON).
    assert distance_responses(np.zeros((1, 5)), np.full((1, 5), 3.0), 0.1) == [[]]
    (never,) = distance_responses(np.array([[0.0, 0.0, 1.5, 1.5]]), np.array([[3.0, 3.0, 1.5, 1.5]]), 0.1)[0]
    assert never["rise_s"] is None and never["settle_s"] is None


def test_scheduled_distance_is_the_state_distance_from_its_time_on() -> None:
    # The follower holds whatever d the state says: 3 m, then 1.5 m from 6 s, then 4 m from 12 s.
    spec = RunSpec("circle", 1.0, 3.0, 180.0, 18.0, distance_schedule=((6.0, 1.5), (12.0, 4.0)))
    res = evaluate(FollowerPolicy(), [spec])
    t = res.t_s
    d = res.desired_distance_m[0]
    # Sample k follows control step k, which ran from time k dt: the change at 6 s is in force
    # from step 200 (6.0 / 0.03) on.
    assert np.all(d[t <= 6.0 - 1e-9] == 3.0) and np.all(d[(t > 6.0 + 0.03) & (t <= 12.0)] == 1.5)
    assert np.all(d[t > 12.0 + 0.03] == 4.0)
    rng = res.e_d[0] + d
    assert abs(rng[(t > 10.0) & (t < 12.0)].mean() - 1.5) < 0.1 and abs(rng[t > 16.0].mean() - 4.0) < 0.1
    (run,) = res.summary()
    steps = run["distance_response"]
    assert [(c["from_m"], c["to_m"]) for c in steps] == [(3.0, 1.5), (1.5, 4.0)]
    assert all(0.3 < c["rise_s"] < 3.0 and c["rise_s"] <= c["settle_s"] < 5.0 for c in steps)
    # Runs without a schedule carry no response entry.
    assert "distance_response" not in evaluate(FollowerPolicy(), [RunSpec("circle", 1.0, 3.0, 0.0, 1.0)]).summary()[0]


def test_schedules_are_checked() -> None:
    with pytest.raises(ConfigError, match="increase"):
        RunSpec("circle", 1.0, distance_schedule=((5.0, 2.0), (4.0, 3.0)))
    with pytest.raises(ConfigError, match="lie in"):
        RunSpec("circle", 1.0, duration_s=10.0, distance_schedule=((12.0, 2.0),))
    with pytest.raises(ConfigError, match="> 0 m"):
        RunSpec("circle", 1.0, distance_schedule=((1.0, 0.0),))


@pytest.mark.parametrize(("keys", "width"), [({}, 16), ({"obs_distance": True, "obs_attitude": "heading"}, 18)])
def test_a_policy_is_evaluated_on_the_observation_it_was_trained_on(tmp_path, keys, width) -> None:
    torch.manual_seed(0)
    actor = GaussianActor(width, 4, (16,), action_bias=torch.tensor([-0.3, 0.0, 0.0, 0.0]))
    save_policy(tmp_path / "p.pt", actor, "shac", (16,), True, TaskConfig(**keys))
    policy = LearnedPolicy.load(tmp_path / "p.pt")
    assert policy.obs_keys == {"obs_distance": False, "obs_attitude": "world", "obs_history_steps": 0, **keys}
    seen = []
    act = policy.act
    policy.act = lambda task, state, obs: (seen.append(obs.shape[-1]), act(task, state, obs))[1]
    evaluate(policy, [RunSpec("circle", 1.0, 2.0, 0.0, 0.3)])
    assert set(seen) == {width}


def test_bar_suite_covers_three_distances_on_the_unseen_shapes() -> None:
    specs = suite_specs("bar")
    assert len(specs) == 168 and {s.trajectory for s in specs} == {"8", "B", "D"}
    by_d = {d: [s for s in specs if s.distance_m == d] for d in (1.5, 3.0, 4.5)}
    assert [len(v) for v in by_d.values()] == [48, 72, 48]
    assert max(s.speed_mps for s in by_d[1.5]) == 2.0 and max(s.speed_mps for s in by_d[3.0]) == 3.0
    step = suite_specs("distance_step")
    assert all(s.trajectory.startswith("val") and s.distance_schedule for s in step)  # never 8/B/D


def test_distance_responses_at_the_exact_thresholds_and_back_to_back_changes() -> None:
    """By hand, dt 0.1 s. A change 2 -> 4.5 m at sample 2 with the range 3, 4.25, 4.75, 4.5, 4.5:
    progress 0.4, 0.9 (exactly the 90 % rise), 1.1, 1, 1 -> rise 0.1 s; the band is 0.25 m and
    4.25 / 4.75 lie exactly on its edge (inside), so only the first sample is outside -> settle
    0.1 s. Then changes on consecutive samples (2 -> 4.5 -> 3) with the range always on d: each
    starts from the previous sample's d and is settled at once (no sample outside the band)."""
    desired = np.array([2.0, 2.0, 4.5, 4.5, 4.5, 4.5, 4.5])
    rng = np.array([2.0, 2.0, 3.0, 4.25, 4.75, 4.5, 4.5])
    (rows,) = distance_responses((rng - desired)[None], desired[None], 0.1)
    assert rows == [{"t_s": pytest.approx(0.2), "from_m": 2.0, "to_m": 4.5, "rise_s": pytest.approx(0.1),
                     "settle_s": pytest.approx(0.1)}]  # fmt: skip
    desired = np.array([2.0, 4.5, 3.0, 3.0, 3.0])
    (rows,) = distance_responses(np.zeros((1, 5)), desired[None], 0.1)
    got = [(r["from_m"], r["to_m"], r["rise_s"], r["settle_s"]) for r in rows]
    assert got == [(2.0, 4.5, 0.0, 0.0), (4.5, 3.0, 0.0, 0.0)]
    with pytest.raises(ValueError):  # one desired-distance row per run
        distance_responses(np.zeros((2, 5)), np.full((3, 5), 3.0), 0.1)
