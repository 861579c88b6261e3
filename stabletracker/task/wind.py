"""Wind over the tracking scene: a constant wind plus gusts, per agent, as the simulator's air velocity.

The gusts are a sum of three sinusoids per world axis (periods 10, 3.3 and 1.4 s, amplitudes
1 : 0.6 : 0.3, scaled so that each axis has RMS ``gust_mps``) with random phases per agent. The
phases come from the agent's counter-based noise key (task/noise.py, ``fork(key, GUST_FORK)``),
so a run meets the same gusts alone or in any batch, and a step reads no generator. The wind is
held over each control step (the dynamics' zero-order hold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from stabletracker.errors import ConfigError
from stabletracker.task import noise

GUST_FORK = 7  # noise.fork branch of the gust phases (1 and 2 are the estimator's)
GUST_FREQS_HZ = (0.1, 0.3, 0.7)
_GUST_AMPS = (1.0, 0.6, 0.3)
# RMS of sum a_i sin(.) with independent phases is sqrt(sum a_i^2 / 2): normalise it to 1.
_GUST_NORM = 1.0 / math.sqrt(sum(a * a for a in _GUST_AMPS) / 2.0)


@dataclass(frozen=True)
class WindConfig:
    """Constant wind ``speed_mps`` blowing towards world heading ``direction_deg`` (0: +x east,
    90: +y north; horizontal), plus isotropic gusts of RMS ``gust_mps`` per axis."""

    speed_mps: float = 0.0
    direction_deg: float = 0.0
    gust_mps: float = 0.0

    def __post_init__(self) -> None:
        for name in ("speed_mps", "gust_mps"):
            value = getattr(self, name)
            if not 0 <= value < math.inf:
                raise ConfigError(f"{name} must be >= 0 m/s and finite, got {value}")
        if not math.isfinite(self.direction_deg):
            raise ConfigError(f"wind direction must be a finite angle in deg, got {self.direction_deg}")

    @property
    def calm(self) -> bool:
        return self.speed_mps == 0 and self.gust_mps == 0


def wind_velocity(cfg: WindConfig, noise_key: Tensor, time_s: Tensor) -> Tensor:
    """(N, 3) m/s, world: the air velocity of agents with ``noise_key`` (N,) int64 at ``time_s`` (N,) s."""
    heading = math.radians(cfg.direction_deg)
    mean = torch.tensor([math.cos(heading), math.sin(heading), 0.0], dtype=time_s.dtype, device=time_s.device)
    wind = (cfg.speed_mps * mean).expand(time_s.shape[0], 3)
    if cfg.gust_mps == 0:
        return wind
    return wind + gusts(cfg.gust_mps, noise_key, time_s)


def agent_wind_velocity(
    speed_mps: Tensor, direction_rad: Tensor, gust_mps: Tensor, noise_key: Tensor, time_s: Tensor
) -> Tensor:  # fmt: skip
    """(N, 3) m/s, world: as :func:`wind_velocity`, with each agent's own wind (N,) each (domain
    randomisation): speed m/s towards world heading ``direction_rad``, gust RMS m/s per axis."""
    mean = torch.stack((torch.cos(direction_rad), torch.sin(direction_rad), torch.zeros_like(direction_rad)), -1)
    return (speed_mps.unsqueeze(-1) * mean).to(time_s.dtype) + gusts(gust_mps, noise_key, time_s)


def gusts(gust_mps: float | Tensor, noise_key: Tensor, time_s: Tensor) -> Tensor:
    """(N, 3) m/s, world: the gust part of the wind, RMS ``gust_mps`` (a float or (N,)) per axis."""
    key = noise.fork(noise_key, GUST_FORK)
    # Phases (N, 3 axes, 3 frequencies): one draw of 3 lanes per axis, axis k at counter step k.
    phases = torch.stack(
        [noise.uniform(key, torch.full_like(key, k), 0, len(GUST_FREQS_HZ)) for k in range(3)], dim=1
    ) * (2 * math.pi)
    freqs = torch.tensor(GUST_FREQS_HZ, dtype=torch.float64, device=time_s.device)
    amps = torch.tensor(_GUST_AMPS, dtype=torch.float64, device=time_s.device)
    arg = 2 * math.pi * freqs * time_s.double().reshape(-1, 1, 1) + phases
    rms = gust_mps if isinstance(gust_mps, float | int) else gust_mps.double().reshape(-1, 1)
    gust = (rms * _GUST_NORM) * (amps * torch.sin(arg)).sum(-1)
    return gust.to(time_s.dtype)
