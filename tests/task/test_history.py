"""The policy's memory in the observation (task/history.py): row j holds the own state j steps ago
and the command sent before it; it restarts at every episode end."""

import torch

from stabletracker.task import TaskConfig, TrackingTask
from stabletracker.task import history as hist


def _task(k: int = 3, **kw) -> TrackingTask:
    cfg = TaskConfig(num_scenes=1, agents_per_scene=4, obs_distance=True, obs_history_steps=k, **kw)
    return TrackingTask(cfg, generator=torch.Generator().manual_seed(0), dtype=torch.float64)


def test_the_observation_carries_the_last_commands_and_own_states_newest_first() -> None:
    task = _task()
    state, obs0 = task.reset()
    assert obs0.shape == (4, 18 + 30) and task.cfg.obs_dim == 48
    hover = task.quad.hover_action
    # At a start every row is (own state now, hover command).
    rows0 = obs0[:, 18:].reshape(4, 3, 10)
    assert torch.equal(rows0[:, 1, :6], hist.own_state(obs0)) and torch.equal(rows0[:, 2, 6:], hover.expand(4, 4))
    actions = [hover + torch.tensor([0.1 * (k + 1), 0.0, 0.05, 0.0], dtype=torch.float64) for k in range(3)]
    seen = [obs0]
    for a in actions:
        res = task.step(state, a.expand(4, 4), auto_reset=False)
        state = res.state
        seen.append(res.obs)
    rows = seen[-1][:, 18:].reshape(4, 3, 10)
    for j in range(3):  # row j: own state of the observation j steps ago, and the action sent just before it
        assert torch.equal(rows[:, j, :6], hist.own_state(seen[-1 - j][:, :18]))
        assert torch.equal(rows[:, j, 6:], actions[-1 - j].expand(4, 4))
    assert torch.equal(seen[-1][:, 18:], task.observe(state, noise=True)[:, 18:])


def test_the_history_restarts_when_an_episode_ends() -> None:
    task = _task(episode_steps=2)
    state, _ = task.reset()
    push = task.quad.hover_action + torch.tensor([0.3, 0.1, 0.0, 0.0], dtype=torch.float64)
    res = task.step(state, push.expand(4, 4))
    res = task.step(res.state._replace(episode_step=torch.tensor([1, 0, 0, 0])), push.expand(4, 4))
    assert res.truncated.tolist() == [True, False, False, False]
    rows = res.obs[:, 18:].reshape(4, 3, 10)
    assert torch.equal(rows[0, :, 6:], task.quad.hover_action.expand(3, 4))  # fresh: hover rows
    assert torch.equal(rows[0, 0, :6], hist.own_state(res.obs[:, :18])[0])
    assert torch.equal(rows[1, 0, 6:], push) and torch.equal(rows[1, 1, 6:], push)  # the others remember
    assert not torch.equal(res.final_obs[0], res.obs[0])


def test_the_history_carries_the_gradient_to_the_commands_it_holds() -> None:
    task = _task()
    state, _ = task.reset()
    a = task.quad.hover_action.expand(4, 4).clone().requires_grad_(True)
    res = task.step(state, a, auto_reset=False)
    res.obs[:, 18 + 6 : 18 + 10].sum().backward()  # row 0's command is a itself
    assert torch.equal(a.grad, torch.ones_like(a))
    assert task.cut(res.state).history.grad_fn is None


def test_history_needs_the_distance_layout() -> None:
    import pytest

    from stabletracker.errors import ConfigError

    with pytest.raises(ConfigError, match="obs_history_steps"):
        TaskConfig(obs_history_steps=2)
    with pytest.raises(ConfigError, match="obs_history_steps"):
        TaskConfig(obs_distance=True, obs_history_steps=99)


def test_a_detached_history_holds_the_same_values_and_no_gradient() -> None:
    """``obs_history_detached``: the observation is the same number for number, but BPTT does not run
    back through the rows (neither the command just sent nor the own state it led to)."""
    flows, rows = {}, {}
    for detached in (False, True):
        task = _task(obs_history_detached=detached)
        state, _ = task.reset()
        a = (task.quad.hover_action + torch.tensor([0.2, 0.1, 0.0, 0.05], dtype=torch.float64)).expand(4, 4)
        a = a.clone().requires_grad_(True)
        res = task.step(state, a, auto_reset=False)
        res = task.step(res.state, task.quad.hover_action.expand(4, 4), auto_reset=False)
        rows[detached] = res.obs[:, 18:].detach()
        # Rows 0 and 1: the own state after the push (through the motion) and the push itself.
        flows[detached] = res.obs[:, 18:].requires_grad
        if res.obs[:, 18:].requires_grad:
            (g,) = torch.autograd.grad(res.obs[:, 18:].sum(), a, allow_unused=True)
            flows[detached] = g is not None and bool(g.abs().sum() > 0)
    assert torch.equal(rows[False], rows[True])
    assert flows[False] and not flows[True]
    # The current observation still carries the gradient through the motion.
    task = _task(obs_history_detached=True)
    state, _ = task.reset()
    a = task.quad.hover_action.expand(4, 4).clone().requires_grad_(True)
    res = task.step(state, a, auto_reset=False)
    assert res.obs[:, :18].requires_grad


def test_a_detached_history_needs_a_history() -> None:
    import pytest

    from stabletracker.errors import ConfigError

    with pytest.raises(ConfigError, match="obs_history_detached=true needs obs_history_steps > 0"):
        TaskConfig(obs_distance=True, obs_history_detached=True)
