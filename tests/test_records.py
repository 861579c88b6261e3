"""The generic state-record operations (stabletracker/records.py) on the project's real records."""

from __future__ import annotations

import pytest
import torch

from stabletracker import records
from stabletracker.algorithms.shac.legacy import listed_task_state
from stabletracker.task import TaskConfig, TaskState, TrackingTask
from stabletracker.task.perception import PerceptionConfig
from stabletracker.task.randomisation import RandomisationConfig
from stabletracker.task.sensing import SensorConfig


def _state() -> TaskState:
    """A TaskState with every optional sub-record present (perception, world, history)."""
    cfg = TaskConfig(num_scenes=2, agents_per_scene=2, episode_steps=50, obs_distance=True, obs_history_steps=2,
                     perception=PerceptionConfig(sensor=SensorConfig(kind="realistic")), perception_fraction=0.5,
                     randomisation=RandomisationConfig(command_delay_steps=(0, 2), mass_scale=(0.8, 1.2)))  # fmt: skip
    task = TrackingTask(cfg, generator=torch.Generator().manual_seed(0))
    state, _ = task.reset()
    return task.step(state, torch.zeros(4, 4)).state


def _equal(a: object, b: object) -> bool:
    la, lb = records.tensors(a), records.tensors(b)
    return len(la) == len(lb) and all(torch.equal(x, y) for x, y in zip(la, lb, strict=True))


def test_a_state_saved_as_a_tree_loads_back_field_for_field() -> None:
    state = _state()
    back = records.from_tree(TaskState, records.to_tree(state))
    assert _equal(back, state) and back.redraw_step == state.redraw_step
    assert type(back.world.plant).__name__ == "AgentPlant" and back.world.plant.delay_steps.dtype == torch.long
    assert back.perception.kalman._fields == state.perception.kalman._fields


def test_a_tree_lacking_a_defaulted_field_takes_the_default_and_an_unknown_field_is_an_error() -> None:
    tree = records.to_tree(_state())
    del tree["history"]  # a field added later, with a default: an older file still loads
    assert records.from_tree(TaskState, tree).history is None
    with pytest.raises(ValueError, match="no field"):
        records.from_tree(TaskState, {**tree, "typo": 1})
    del tree["quad"]
    with pytest.raises(ValueError, match="lacks field 'quad'"):
        records.from_tree(TaskState, tree)


def test_the_listed_checkpoint_layout_of_older_versions_loads_as_the_same_state() -> None:
    """Older checkpoints kept each record as a tensor list in field order (depth first)."""
    state = _state()
    listed = {
        "quad": list(state.quad), "time_s": state.time_s, "prev_action": state.prev_action,
        "episode_step": state.episode_step, "distance_m": state.distance_m, "noise_key": state.noise_key,
        "noise_step": state.noise_step, "perception": records.tensors(state.perception),
        "world": records.tensors(state.world), "history": state.history,
    }  # fmt: skip
    back = records.from_tree(TaskState, listed_task_state(listed, {"steps_since_redraw": 7}))
    assert _equal(back, state) and back.redraw_step == 7


def test_detach_and_select_rows_reach_every_nested_tensor() -> None:
    state = _state()
    grad = records.map_tensors(lambda t: t.clone().requires_grad_() if t.is_floating_point() else t, state)
    assert any(t.requires_grad for t in records.tensors(grad))
    assert not any(t.requires_grad for t in records.tensors(records.detach(grad)))
    mask = torch.tensor([True, False, True, False])
    for sub in (state.quad, state.perception, state.world):  # per-agent records (N rows each)
        other = records.map_tensors(lambda t: t + 1, sub)
        mixed = records.select_rows(mask, other, sub)
        for m, a, b in zip(records.tensors(mixed), records.tensors(other), records.tensors(sub), strict=True):
            assert torch.equal(m[mask], a[mask]) and torch.equal(m[~mask], b[~mask])
