"""Gap tests for the recurrent actor (networks.py) found by mutation testing (2026-12-25, eighth
session): its defaults, its refusals, the trim and a memory of another dtype in ``mean_step``,
and ``make_actor``'s choice and arguments."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from stabletracker.algorithms.common.checkpoint import load_checkpoint
from stabletracker.algorithms.common.networks import GaussianActor, RecurrentActor, make_actor
from stabletracker.algorithms.common.policy import ClippedMeanActor, LearnedPolicy, actor_from_policy_file, save_policy
from stabletracker.errors import StableTrackerError
from stabletracker.task import TaskConfig
from stabletracker.task.config import OBS_DESIRED_DISTANCE


def _has_layer_norm(actor: nn.Module) -> bool:
    return any(isinstance(m, nn.LayerNorm) for m in actor.net.modules())


def test_defaults_are_the_memoryless_actors():
    actor = RecurrentActor(18, 4, (8,), 3)
    torch.testing.assert_close(actor.log_std.exp(), torch.full((4,), 0.2))
    assert _has_layer_norm(actor)
    assert _has_layer_norm(RecurrentActor(18, 4, (8,), 3, layer_norm=True))
    assert not _has_layer_norm(RecurrentActor(18, 4, (8,), 3, layer_norm=False))


def test_the_memoryless_calls_are_refused_by_name():
    actor = RecurrentActor(18, 4, (8,), 3)
    with pytest.raises(TypeError, match=r"^a recurrent actor needs its memory: call mean_step\(obs, memory\)$"):
        actor.mean_pre_tanh(torch.zeros(2, 18))
    with pytest.raises(TypeError, match=r"^a recurrent actor needs its memory: call sample_step\(obs, memory\)$"):
        actor.sample(torch.zeros(2, 18))


def test_the_trim_acts_on_the_observation_before_the_memory_and_the_mlp():
    torch.manual_seed(0)
    trimmed = RecurrentActor(18, 4, (8,), 3)
    plain = copy.deepcopy(trimmed)
    trimmed.set_trim([2.0, 5.0], [0.5, 1.5])
    obs, memory = torch.randn(5, 18), torch.randn(5, 3)
    obs[:, OBS_DESIRED_DISTANCE] = 3.0  # a desired distance between the trim's points
    got = trimmed.mean_step(obs, memory)
    want = plain.mean_step(trimmed._trimmed(obs), memory)
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w)
    assert not torch.allclose(got[1], plain.mean_step(obs, memory)[1])  # the trim matters


def test_a_float64_memory_is_read_in_the_actors_dtype():
    actor = RecurrentActor(18, 4, (8,), 3)
    obs, memory = torch.randn(2, 18), torch.randn(2, 3, dtype=torch.float64)
    mean, nxt = actor.mean_step(obs, memory)
    assert nxt.dtype == torch.float32 and mean.dtype == torch.float32
    torch.testing.assert_close(nxt, actor.mean_step(obs, memory.float())[1])


def test_make_actor_chooses_by_memory_and_passes_every_argument():
    assert type(make_actor(18, 4, (8,))) is GaussianActor  # no memory unless asked
    for memory_dim, kind in ((0, GaussianActor), (3, RecurrentActor)):
        actor = make_actor(18, 4, (8,), memory_dim, init_std=0.5, layer_norm=False)
        assert type(actor) is kind
        torch.testing.assert_close(actor.log_std.exp(), torch.full((4,), 0.5))
        assert not _has_layer_norm(actor)


# --- the policy file's recurrent and layer-norm fields (algorithms/common/policy.py) -------------


def _saved(tmp_path, actor, layer_norm: bool, squash: str = "tanh"):
    save_policy(tmp_path / "p.pt", actor, "shac", (8,), layer_norm, TaskConfig(), squash=squash)
    return load_checkpoint(tmp_path / "p.pt")


def test_a_recurrent_file_with_another_output_map_is_refused_by_name(tmp_path):
    data = {**_saved(tmp_path, RecurrentActor(16, 4, (8,), 3), True), "squash": "clip"}
    with pytest.raises(StableTrackerError, match=r"^a recurrent policy has a tanh output, this file says 'clip'$"):
        actor_from_policy_file(data)


@pytest.mark.parametrize("layer_norm", [True, False])
def test_the_files_layer_norm_is_built_for_clipped_and_recurrent_actors(tmp_path, layer_norm):
    for actor, squash in ((ClippedMeanActor(16, 4, (8,), layer_norm=layer_norm), "clip"),
                          (RecurrentActor(16, 4, (8,), 3, layer_norm=layer_norm), "tanh")):  # fmt: skip
        loaded = actor_from_policy_file(_saved(tmp_path, actor, layer_norm, squash))
        assert type(loaded) is type(actor) and _has_layer_norm(loaded) is layer_norm


def test_a_recurrent_policy_refuses_to_act_before_its_reset():
    policy = LearnedPolicy(RecurrentActor(16, 4, (8,), 3), "gru")
    with pytest.raises(StableTrackerError, match=r"^a recurrent policy acts only after reset\(\) for this batch$"):
        policy.act(None, None, torch.zeros(2, 16))
