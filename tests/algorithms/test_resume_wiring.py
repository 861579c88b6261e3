"""Resume in the middle of a SHAC run whose task re-draws its targets and truncates episodes inside
the run: N windows straight through must give bit-identical parameters and task state to N/2
windows, a checkpoint, a fresh SHAC object loading it, and the other N/2.

The tiny preset never re-draws (redraw_every_steps 0) and its 100-step episodes outlast its 32
control steps, so the scene targets, the re-draw counter (``TaskState.redraw_step``) and the
agents' ``episode_step`` could go unrestored without its resume test noticing. Here, with
horizon 8 and 2 windows (control steps 1-16, checkpoint after step 8):
* targets re-drawn at control steps 5, 10 and 15 (every 5): at the checkpoint the targets are the
  first re-draw's (not the seed's) and the counter stands at 3 (not 0);
* episodes truncated after 4 steps: everyone restarts at the re-draw at step 5, so at the
  checkpoint every agent still flying is at episode step 3 (not 0), to be truncated at step 9.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from stabletracker.algorithms.runner import train
from stabletracker.algorithms.shac import SHAC, preset
from stabletracker.records import tensors
from stabletracker.task.perception import PerceptionConfig


def _cfg():
    base = preset("tiny")
    task = dataclasses.replace(base.task, episode_steps=4, redraw_every_steps=5)
    return dataclasses.replace(base, task=task, total_steps=2 * 32)  # 2 windows of 8 steps x 4 agents


def _params(algo: SHAC) -> torch.Tensor:
    nets = (algo.actor, algo.critic, algo.target_critic)
    return torch.cat([p.detach().flatten() for net in nets for p in net.parameters()])


def test_resume_across_target_redraws_and_truncations_is_bit_identical(tmp_path: Path) -> None:
    cfg = _cfg()
    straight = SHAC(cfg, seed=4)
    seed_targets = straight.task.target.pos_w.clone()
    train(straight, cfg, tmp_path / "a", 4, "test", progress=False)

    first = SHAC(cfg, seed=4)
    train(first, cfg, tmp_path / "b", 4, "test", progress=False, stop_at_steps=32)
    # The checkpoint moment is the one the docstring describes (so the test can see each piece).
    assert first.global_steps == 32 and int(first.state.redraw_step) == 8 - 5
    assert not torch.equal(first.task.target.pos_w, seed_targets)  # re-drawn once
    alive = first.state.episode_step > 0  # (a crash would restart an agent at 0)
    assert alive.any() and (first.state.episode_step[alive] == 3).all()

    resumed = SHAC(cfg, seed=4)  # a fresh object: the seed's targets, counter 0, fresh episodes
    assert int(resumed.state.redraw_step) == 0 and torch.equal(resumed.task.target.pos_w, seed_targets)
    train(resumed, cfg, tmp_path / "b", 4, "test", resume=True, progress=False)

    assert resumed.global_steps == straight.global_steps == 64
    assert torch.equal(_params(resumed), _params(straight))
    assert torch.equal(resumed.task.target.pos_w, straight.task.target.pos_w)
    assert int(resumed.state.redraw_step) == int(straight.state.redraw_step) == 16 - 15
    for a, b in zip(resumed.state, straight.state, strict=True):
        if isinstance(a, torch.Tensor):
            assert torch.equal(a, b)
    assert all(torch.equal(a, b) for a, b in zip(resumed.state.quad, straight.state.quad, strict=True))
    # The logged curve is the same too (the resumed run logs window 2 after the first's window 1),
    # but for the wall-clock speed.
    def curve(run: str) -> list[str]:
        rows = (tmp_path / run / "metrics.csv").read_text().splitlines()
        return [r for r in rows if ",charts/agent_steps_per_s," not in r]

    assert len(curve("a")) > 20 and curve("a") == curve("b")


def test_a_checkpoint_from_before_the_counter_moved_into_the_state_resumes_its_count() -> None:
    """The oldest checkpoints kept the re-draw counter with the task (``counters.steps_since_redraw``)
    and each record as a tensor list; loading one puts the counter into ``TaskState.redraw_step``."""
    cfg = _cfg()
    old = SHAC(cfg, seed=4).state_dict()
    ts = old["task_state"]
    old["task_state"] = {**{k: ts[k] for k in ("time_s", "prev_action", "episode_step", "distance_m", "noise_key",
                                               "noise_step")}, "quad": list(ts["quad"].values())}  # fmt: skip
    old["counters"]["steps_since_redraw"] = 3
    algo = SHAC(cfg, seed=4)
    algo.load_state_dict(old)
    assert int(algo.state.redraw_step) == 3
    for _ in range(2):  # the re-draw comes at the 5th step, as it would have
        algo.state = algo.task.step(algo.state, algo.actor(algo.obs)).state
    assert int(algo.state.redraw_step) == 0


def test_shac_with_realistic_perception_resumes_bit_identically(tmp_path: Path) -> None:
    base = preset("tiny")
    task = dataclasses.replace(base.task, episode_steps=4, perception=PerceptionConfig.from_spec("realistic"))
    cfg = dataclasses.replace(base, task=task, total_steps=2 * 32)
    straight = SHAC(cfg, seed=3)
    train(straight, cfg, tmp_path / "a", 4, "test", progress=False)
    first = SHAC(cfg, seed=3)
    train(first, cfg, tmp_path / "b", 4, "test", progress=False, stop_at_steps=32)
    assert first.state.perception is not None
    resumed = SHAC(cfg, seed=3)
    train(resumed, cfg, tmp_path / "b", 4, "test", resume=True, progress=False)
    for a, b in zip(tensors(resumed.state.perception), tensors(straight.state.perception), strict=True):
        assert torch.equal(a, b)
    params = lambda algo: torch.cat([p.detach().flatten() for p in algo.actor.parameters()])  # noqa: E731
    assert torch.equal(params(resumed), params(straight))


def test_resume_of_a_randomised_run_with_memory_and_drone_like_targets_is_bit_identical(tmp_path: Path) -> None:
    # The drawn vehicles and winds (TaskState.world) and the history must come back from the
    # checkpoint: a fresh object draws other vehicles at its reset and starts an empty history.
    from stabletracker.algorithms.shac.config import ROBUST_RANDOMISATION

    base = _cfg()
    # With the sensor on half of the agents, each its own (ROBUST_RANDOMISATION's sensor ranges).
    task = dataclasses.replace(base.task, randomisation=ROBUST_RANDOMISATION, obs_distance=True,
                               obs_history_steps=2, agile_fraction=0.5,
                               perception=PerceptionConfig.from_spec("realistic"), perception_fraction=0.5)  # fmt: skip
    cfg = dataclasses.replace(base, task=task)
    straight = SHAC(cfg, seed=5)
    train(straight, cfg, tmp_path / "a", 4, "test", progress=False)
    first = SHAC(cfg, seed=5)
    train(first, cfg, tmp_path / "b", 4, "test", progress=False, stop_at_steps=32)
    resumed = SHAC(cfg, seed=5)
    assert not torch.equal(resumed.state.world.plant.mass_scale, first.state.world.plant.mass_scale)
    train(resumed, cfg, tmp_path / "b", 4, "test", resume=True, progress=False)
    assert torch.equal(_params(resumed), _params(straight))
    for a, b in zip(resumed.state.world.plant, straight.state.world.plant, strict=True):
        assert torch.equal(a, b)
    assert torch.equal(resumed.state.history, straight.state.history)
    for a, b in zip(resumed.state.perception.draw, straight.state.perception.draw, strict=True):
        assert torch.equal(a, b)
    assert any(n.startswith("agile_train") for n in resumed.task.target.names)
