"""Actor and critic networks shared by every algorithm (the paper: 3 x 512 MLPs for all)."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, layer_norm: bool = True) -> nn.Sequential:
    """ELU MLP; LayerNorm after each hidden linear layer (as SHAC) keeps BPTT gradients tame."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers.append(nn.Linear(d, h))
        if layer_norm:
            layers.append(nn.LayerNorm(h))
        layers.append(nn.ELU())
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class RunningNorm(nn.Module):
    """Running mean/std observation normaliser (Chan et al. parallel update), frozen between
    explicit :meth:`update` calls so a BPTT window sees one fixed affine map."""

    def __init__(self, dim: int, clip: float = 10.0, eps: float = 1e-4) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(eps, dtype=torch.float64))
        self.clip = clip

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        """Merge a batch (..., dim) into the running statistics; under torch.distributed the
        batch is the union of every rank's batch, so all ranks keep identical statistics."""
        from stabletracker.algorithms.common.distributed import sum_across_ranks

        x = x.reshape(-1, x.shape[-1]).double()
        x = x[torch.isfinite(x).all(-1)]  # a non-finite row would poison the statistics for good
        sums = sum_across_ranks(torch.cat((x.sum(0), (x * x).sum(0), x.new_tensor([x.shape[0]]))))
        dim = x.shape[-1]
        b_n = float(sums[-1])
        if b_n == 0:  # nothing finite on any rank (the same on every rank: the sums are global)
            return
        b_mean = sums[:dim] / b_n
        b_var = (sums[dim : 2 * dim] / b_n - b_mean * b_mean).clamp(min=0.0)
        delta = b_mean - self.mean
        tot = self.count + b_n
        m2 = self.var * self.count + b_var * b_n + delta * delta * self.count * b_n / tot
        self.mean.copy_(self.mean + delta * b_n / tot)
        self.var.copy_(m2 / tot)
        self.count.copy_(tot)

    def forward(self, x: Tensor) -> Tensor:
        mean = self.mean.to(x.dtype)
        std = torch.sqrt(self.var.to(x.dtype) + 1e-8)
        return ((x - mean) / std).clamp(-self.clip, self.clip)


class GaussianActor(nn.Module):
    """Tanh-squashed Gaussian policy over [-1, 1]^4 with a state-independent learned log-std.

    ``action_bias`` (pre-tanh) is added to the mean so that a freshly initialised policy
    outputs the hover command instead of free fall (a large head start for every algorithm).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...],
        init_std: float = 0.2,
        action_bias: Tensor | None = None,
        layer_norm: bool = True,
    ) -> None:
        super().__init__()
        self.norm = RunningNorm(obs_dim)
        self.net = mlp(obs_dim, hidden, act_dim, layer_norm)
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        nn.init.uniform_(last.weight, -1e-3, 1e-3)
        nn.init.zeros_(last.bias)
        self.log_std = nn.Parameter(torch.full((act_dim,), math.log(init_std)))
        bias = action_bias if action_bias is not None else torch.zeros(act_dim)
        self.register_buffer("action_bias", torch.atanh(bias.clamp(-0.999, 0.999)).float())

    def mean_pre_tanh(self, obs: Tensor) -> Tensor:
        return self.net(self.norm(obs)) + self.action_bias

    def forward(self, obs: Tensor) -> Tensor:
        """Deterministic (mean) action in [-1, 1]: what evaluation and export use."""
        return torch.tanh(self.mean_pre_tanh(obs))

    def sample(self, obs: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """Reparameterised sample tanh(mu + sigma eps): differentiable w.r.t. the parameters."""
        mu = self.mean_pre_tanh(obs)
        eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        return torch.tanh(mu + self.log_std.clamp(-5.0, 0.5).exp() * eps)


class Critic(nn.Module):
    """State-value network V(s) on normalised observations (normaliser shared with the actor)."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...], layer_norm: bool = True) -> None:
        super().__init__()
        self.net = mlp(obs_dim, hidden, 1, layer_norm)

    def forward(self, obs_normed: Tensor) -> Tensor:
        return self.net(obs_normed).squeeze(-1)
