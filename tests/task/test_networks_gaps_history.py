"""The policy's memory (task/history.py) keeps the observation's dtype whatever dtype the commands
come in (a float64 hover command or action must not turn a float32 observation into float64, which
a float32 actor refuses), with the rows by hand: own state (v_H, Omega_B) then the command."""

from __future__ import annotations

import torch

from stabletracker.task import history as hist


def _row(obs: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
    return torch.cat((obs[:, 0:3], obs[:, 7:10], command.float()), dim=1)


def test_the_history_keeps_the_observations_dtype_whatever_the_commands_dtype() -> None:
    obs = torch.arange(2 * 18, dtype=torch.float32).reshape(2, 18) / 7
    hover = torch.tensor([0.1, -0.2, 0.3, 0.123456789], dtype=torch.float64)
    begun = hist.fresh(obs, hover, 3)
    assert begun.dtype == torch.float32 and begun.shape == (2, 3, 10)
    assert torch.equal(begun, _row(obs, hover.expand(2, 4))[:, None].expand(2, 3, 10))
    action = torch.tensor([[0.5, 0.25, -0.125, 0.3], [-0.7, 0.1, 0.2, 0.987654321]], dtype=torch.float64)
    later = obs + 1
    pushed = hist.push(begun, later, action)
    assert pushed.dtype == torch.float32 and pushed.shape == (2, 3, 10)
    assert torch.equal(pushed[:, 0], _row(later, action)) and torch.equal(pushed[:, 1:], begun[:, :2])
    seen = hist.with_history(later, pushed)
    assert seen.dtype == torch.float32 and seen.shape == (2, 18 + 30)
    assert torch.equal(seen[:, :18], later) and torch.equal(seen[:, 18:], pushed.reshape(2, 30))


def test_push_keeps_the_graph_unless_asked_to_detach():
    """The default is differentiable: BPTT runs back through the history rows (``detached`` off)."""
    obs = torch.randn(2, 18, requires_grad=True)
    action = torch.randn(2, 4, requires_grad=True)
    pushed = hist.push(torch.zeros(2, 3, 10), obs, action)
    pushed.sum().backward()
    torch.testing.assert_close(action.grad, torch.ones(2, 4))
