"""Actor and critic networks shared by every algorithm (the paper: 3 x 512 MLPs for all)."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from stabletracker.errors import ConfigError
from stabletracker.task import OBS_DESIRED_DISTANCE, OBS_TARGET_REL_VEL, OBS_TARGET_REL_Z, OBS_VEL
from stabletracker.task.reward import safe_norm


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
        # The vertical trim (evaluation/trim.py): none until calibrated. Not in the state dict:
        # a policy file stores it under "trim" (policy.py), so training checkpoints and files
        # written before it existed load unchanged.
        self.register_buffer("trim_distance_m", torch.zeros(0), persistent=False)
        self.register_buffer("trim_shift_m", torch.zeros(0), persistent=False)
        self.register_buffer("trim_fade_mps", torch.zeros(0), persistent=False)
        # The range trim, on the same distances: how far the observed desired distance is moved.
        self.register_buffer("trim_range_m", torch.zeros(0), persistent=False)

    def set_trim(
        self, distance_m: list[float], shift_m: list[float], fade_mps: list[float] | None = None,
        range_m: list[float] | None = None,
    ) -> None:  # fmt: skip
        """Lower the target the actor observes by ``shift_m`` (m), interpolated linearly in the
        observed desired distance between the points ``distance_m`` (m, increasing) and held
        constant beyond them; one point (or an actor without d in its observation): a constant.
        ``fade_mps`` = (full, zero): the whole shift while the target (own velocity plus its
        relative velocity, as observed) is slower than ``full`` m/s, none from ``zero`` m/s,
        linear between; None: at every speed. Empty lists remove the trim. The range error is
        recomputed from the shifted position, so the actor sees exactly the observation of a
        target that much lower. ``range_m`` (same points and fade; None: none) moves the desired
        distance the actor observes by that much, the range error with it (|p^t| - d stays
        consistent): the actor is asked for d + range_m where it settles short of d by range_m."""
        x, y = torch.tensor(distance_m, dtype=torch.float32), torch.tensor(shift_m, dtype=torch.float32)
        fade = torch.tensor(fade_mps if fade_mps is not None else [], dtype=torch.float32)
        if x.shape != y.shape or x.ndim != 1:
            raise ConfigError(f"trim needs as many distances as shifts, got {len(distance_m)} and {len(shift_m)}")
        if not (torch.isfinite(x).all() and torch.isfinite(y).all()) or bool((x[1:] <= x[:-1]).any()):
            raise ConfigError(f"trim distances must be finite and increasing, shifts finite: {distance_m}, {shift_m}")
        if fade.numel() and not (fade.shape == (2,) and torch.isfinite(fade).all() and 0 <= fade[0] < fade[1]):
            raise ConfigError(f"trim fade must be two speeds 0 <= full < zero (m/s), got {fade_mps}")
        r = torch.tensor(range_m if range_m is not None else [], dtype=torch.float32)
        if r.numel() and not (r.shape == x.shape and torch.isfinite(r).all()):
            raise ConfigError(f"trim range_m must be finite, one per distance, got {range_m} for {distance_m}")
        device = self.action_bias.device
        self.trim_distance_m, self.trim_shift_m, self.trim_fade_mps = x.to(device), y.to(device), fade.to(device)
        self.trim_range_m = r.to(device)

    def trim_shift(self, obs: Tensor) -> Tensor:
        """(N,) m, how far the trim lowers the observed target for each row of ``obs`` (N, obs_dim)."""
        return self._trim_at(obs, self.trim_shift_m)

    def trim_range(self, obs: Tensor) -> Tensor:
        """(N,) m, how far the range trim moves the observed desired distance for each row of ``obs``
        (zeros without a range trim)."""
        if not self.trim_range_m.numel():
            return torch.zeros(obs.shape[:-1], dtype=obs.dtype, device=obs.device)
        return self._trim_at(obs, self.trim_range_m)

    def _trim_at(self, obs: Tensor, values: Tensor) -> Tensor:
        """(N,) the trim ``values`` (one per trim distance) at each row's observed d, faded by speed."""
        x, y = self.trim_distance_m.to(obs.dtype), values.to(obs.dtype)
        if x.numel() == 1 or obs.shape[-1] <= OBS_DESIRED_DISTANCE:
            shift = y[0].expand(obs.shape[:-1])
        else:  # piecewise linear as a sum of clamped ramps: plain tensor ops, so that it exports to ONNX
            widths = x[1:] - x[:-1]
            ramps = torch.minimum((obs[..., OBS_DESIRED_DISTANCE, None] - x[:-1]).clamp(min=0.0), widths)
            shift = y[0] + (ramps * (y[1:] - y[:-1]) / widths).sum(-1)
        if self.trim_fade_mps.numel():
            full, zero = self.trim_fade_mps.to(obs.dtype).unbind()
            v, u = OBS_VEL, OBS_TARGET_REL_VEL
            speed = safe_norm(obs[..., v : v + 3] + obs[..., u : u + 3])  # the target's, as observed
            shift = shift * ((zero - speed) / (zero - full)).clamp(0.0, 1.0)
        return shift

    def _trimmed(self, obs: Tensor) -> Tensor:
        z = OBS_TARGET_REL_Z
        rel_z = obs[..., z : z + 1] - self.trim_shift(obs).unsqueeze(-1)
        parts = [obs[..., :z], rel_z]
        if obs.shape[-1] > OBS_DESIRED_DISTANCE:  # d, then the range error |p^t| - d of the shifted p^t
            # safe_norm: the norm the observation's range error is computed with (tracking.observation)
            change = safe_norm(torch.cat((obs[..., z - 2 : z], rel_z), -1)) - safe_norm(obs[..., z - 2 : z + 1])
            d = OBS_DESIRED_DISTANCE
            # The range trim asks for d + r: the observed d and the range error move together.
            r = self.trim_range(obs).unsqueeze(-1)
            parts += [obs[..., z + 1 : d], obs[..., d : d + 1] + r, obs[..., d + 1 : d + 2] + change.unsqueeze(-1) - r]
            if obs.shape[-1] > d + 2:  # the history (task/history.py) holds no target position: unchanged
                parts.append(obs[..., d + 2 :])
        else:
            parts.append(obs[..., z + 1 :])
        return torch.cat(parts, -1)

    # Numbers of the actor's memory between steps (a recurrent actor's hidden state): none here.
    memory_dim = 0

    def initial_memory(self, n: int) -> Tensor:
        """(n, memory_dim) the memory of agents that start now (zeros: what a reset restores)."""
        return self.action_bias.new_zeros(n, self.memory_dim)

    def restart_memory(self, memory: Tensor, restarted: Tensor) -> Tensor:
        """``memory`` with the rows of the agents that ``restarted`` (N,) bool set back to their
        start (out of place, so a window's graph stays valid); memoryless: unchanged, no work."""
        return memory

    def mean_pre_tanh(self, obs: Tensor) -> Tensor:
        if self.trim_shift_m.numel():
            obs = self._trimmed(obs)
        return self.net(self.norm(obs)) + self.action_bias

    def mean_step(self, obs: Tensor, memory: Tensor) -> tuple[Tensor, Tensor]:
        """(pre-tanh mean (N, act_dim), memory after this step (N, memory_dim)) for ``obs`` seen
        with ``memory``: the one call every caller that carries memory makes (memoryless: the
        memory passes through unchanged)."""
        return self.mean_pre_tanh(obs), memory

    def forward(self, obs: Tensor) -> Tensor:
        """Deterministic (mean) action in [-1, 1]: what evaluation and export use."""
        return self.squash(self.mean_pre_tanh(obs))

    def act(self, obs: Tensor, memory: Tensor) -> tuple[Tensor, Tensor]:
        """(deterministic action, next memory): :meth:`forward` for an actor with memory."""
        mu, memory = self.mean_step(obs, memory)
        return self.squash(mu), memory

    def squash(self, mu: Tensor) -> Tensor:
        """The output map of the deterministic action (tanh; ClippedMeanActor clips)."""
        return torch.tanh(mu)

    def sample(self, obs: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """Reparameterised sample tanh(mu + sigma eps): differentiable w.r.t. the parameters."""
        return self.sample_step(obs, self.initial_memory(obs.shape[0]), generator)[0]

    def sample_step(
        self, obs: Tensor, memory: Tensor, generator: torch.Generator | None = None
    ) -> tuple[Tensor, Tensor]:
        """(reparameterised sample tanh(mu + sigma eps), next memory): what training acts with."""
        mu, memory = self.mean_step(obs, memory)
        eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        return torch.tanh(mu + self.log_std.clamp(-5.0, 0.5).exp() * eps), memory


class RecurrentActor(GaussianActor):
    """The Gaussian actor with a GRU memory (as RAPTOR's policy, Eschmann et al. 2025;
    docs/sources.md): at each step a GRU cell reads the normalised observation into its hidden
    state h (``memory_dim`` numbers), and the MLP maps [normalised observation, h] to the mean.
    From how its own motion answered its commands the state can hold what one observation cannot
    show: the delay, the motor lag, the thrust per command. BPTT runs through h inside a window;
    the trainer zeroes it at every reset and cuts its graph between windows (shac/trainer.py).

    Called as ``actor(obs, memory) -> (action, next memory)`` (so that the ONNX graph takes and
    returns the hidden state); the trim acts on the observation before both, as for its parent."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...],
        memory_dim: int,
        init_std: float = 0.2,
        action_bias: Tensor | None = None,
        layer_norm: bool = True,
    ) -> None:
        super().__init__(obs_dim + memory_dim, act_dim, hidden, init_std, action_bias, layer_norm)
        self.norm = RunningNorm(obs_dim)  # of the observation alone: h is already of order 1
        self.memory_dim = memory_dim
        self.gru = nn.GRUCell(obs_dim, memory_dim)

    def mean_pre_tanh(self, obs: Tensor) -> Tensor:
        raise TypeError("a recurrent actor needs its memory: call mean_step(obs, memory)")

    def sample(self, obs: Tensor, generator: torch.Generator | None = None) -> Tensor:
        raise TypeError("a recurrent actor needs its memory: call sample_step(obs, memory)")

    def restart_memory(self, memory: Tensor, restarted: Tensor) -> Tensor:
        return memory.masked_fill(restarted.unsqueeze(-1), 0.0)  # initial_memory's zeros

    def mean_step(self, obs: Tensor, memory: Tensor) -> tuple[Tensor, Tensor]:
        if self.trim_shift_m.numel():
            obs = self._trimmed(obs)
        x = self.norm(obs)
        memory = self.gru(x, memory.to(x.dtype))
        return self.net(torch.cat((x, memory), -1)) + self.action_bias, memory

    def forward(self, obs: Tensor, memory: Tensor) -> tuple[Tensor, Tensor]:  # type: ignore[override]
        """(deterministic action in [-1, 1], next memory): what evaluation, export and fly use."""
        return self.act(obs, memory)


def make_actor(obs_dim: int, act_dim: int, hidden: tuple[int, ...], memory_dim: int = 0, **kwargs) -> GaussianActor:
    """The memoryless Gaussian actor, or with ``memory_dim`` > 0 the recurrent one (``kwargs``:
    init_std, action_bias, layer_norm): the one place that chooses between them."""
    if memory_dim:
        return RecurrentActor(obs_dim, act_dim, hidden, memory_dim, **kwargs)
    return GaussianActor(obs_dim, act_dim, hidden, **kwargs)


class Critic(nn.Module):
    """State-value network V(s) on normalised observations (normaliser shared with the actor)."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...], layer_norm: bool = True) -> None:
        super().__init__()
        self.net = mlp(obs_dim, hidden, 1, layer_norm)

    def forward(self, obs_normed: Tensor) -> Tensor:
        return self.net(obs_normed).squeeze(-1)
