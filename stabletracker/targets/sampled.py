"""SampledTrajectory: S target trajectories tabulated on one fine time grid.

This is the single concrete :class:`~stabletracker.targets.base.Target`: every builder (shapes,
random paths, scenarios, CSV) tabulates its motion here once (numpy/scipy, not a hot path) and
lookups are batched torch gathers with linear interpolation.

Time convention. Sample k of a scene is its state at ``t = k * dt_s``. A scene has
``n_samples[s]`` valid samples; rows at and after ``n_samples[s] - 1`` repeat the last valid
sample (padding when scenes of different lengths are stacked).

* Periodic scenes (closed loops) have period ``n_samples * dt_s``: sample ``n_samples`` *is*
  sample 0, so interpolation after the last sample blends towards sample 0 and the wrap is
  seamless. Any ``t`` (also negative) is taken modulo the period.
* Non-periodic scenes last ``(n_samples - 1) * dt_s``; ``t`` is clamped to ``[0, duration]``,
  so before the start the target waits at its first sample and afterwards it stays at the last
  sample with the last tabulated velocity/acceleration (builders end such paths at rest
  where that matters, e.g. the maneuver scenario).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from stabletracker.errors import ConfigError
from stabletracker.targets.base import TargetState


@dataclasses.dataclass(frozen=True, eq=False)
class SampledTrajectory:
    """A batch of S tabulated trajectories on a common grid of step ``dt_s``.

    Attributes:
        pos_w: (S, T, 3) position, m, world ENU.
        vel_w: (S, T, 3) velocity, m/s.
        acc_w: (S, T, 3) acceleration, m/s^2.
        curvature_inv_m: (S, T) path curvature |v x a| / |v|^3, 1/m (0 where the target stands).
        n_samples: (S,) long, valid samples per scene (2 <= n <= T).
        periodic: (S,) bool, closed loop (wraps) or not (clamps).
        names: S scene names.
        dt_s: grid step, s.
    """

    pos_w: Tensor
    vel_w: Tensor
    acc_w: Tensor
    curvature_inv_m: Tensor
    n_samples: Tensor
    periodic: Tensor
    names: tuple[str, ...]
    dt_s: float

    def __post_init__(self) -> None:
        s, t = self.pos_w.shape[:2]
        if self.pos_w.shape != (s, t, 3) or self.vel_w.shape != (s, t, 3):
            raise ConfigError(f"trajectory tables must be (S, T, 3), got {tuple(self.pos_w.shape)}")
        if self.acc_w.shape != (s, t, 3) or self.curvature_inv_m.shape != (s, t):
            raise ConfigError("trajectory acc_w / curvature_inv_m shapes do not match pos_w")
        if self.n_samples.shape != (s,) or self.periodic.shape != (s,) or len(self.names) != s:
            raise ConfigError(f"n_samples, periodic and names need one entry per scene ({s})")
        if s > 0 and (int(self.n_samples.min()) < 2 or int(self.n_samples.max()) > t):
            raise ConfigError(f"n_samples must lie in [2, {t}]")
        if not self.dt_s > 0.0:
            raise ConfigError(f"dt_s must be > 0, got {self.dt_s}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(
        cls,
        pos_w: np.ndarray,
        vel_w: np.ndarray,
        acc_w: np.ndarray,
        curvature_inv_m: np.ndarray,
        *,
        dt_s: float,
        periodic: bool,
        name: str,
        dtype: torch.dtype = torch.float32,
    ) -> SampledTrajectory:
        """One scene from numpy tables (T, 3), (T, 3), (T, 3), (T,) sampled at ``k * dt_s``."""
        as_t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64)).to(dtype)[None]  # noqa: E731
        return cls(
            pos_w=as_t(pos_w),
            vel_w=as_t(vel_w),
            acc_w=as_t(acc_w),
            curvature_inv_m=as_t(curvature_inv_m),
            n_samples=torch.tensor([len(pos_w)], dtype=torch.long),
            periodic=torch.tensor([periodic], dtype=torch.bool),
            names=(name,),
            dt_s=float(dt_s),
        )

    @classmethod
    def stack(cls, trajectories: Sequence[SampledTrajectory]) -> SampledTrajectory:
        """Concatenate the scenes of several batches (same ``dt_s``), padding to the longest.

        The result takes the dtype and device of the first batch.
        """
        if not trajectories:
            raise ConfigError("stack needs at least one trajectory")
        dt_s = trajectories[0].dt_s
        if any(abs(tr.dt_s - dt_s) > 1e-12 for tr in trajectories):
            raise ConfigError(f"stack needs one common dt_s, got {[tr.dt_s for tr in trajectories]}")
        first = trajectories[0]
        length = max(tr.pos_w.shape[1] for tr in trajectories)
        moved = [tr.to(device=first.pos_w.device, dtype=first.pos_w.dtype) for tr in trajectories]

        def pad(x: Tensor) -> Tensor:
            # Repeat the last row: it equals every scene's last valid sample by construction.
            extra = length - x.shape[1]
            if extra == 0:
                return x
            tail = x[:, -1:].expand(x.shape[0], extra, *x.shape[2:])
            return torch.cat([x, tail], dim=1)

        return cls(
            pos_w=torch.cat([pad(tr.pos_w) for tr in moved]),
            vel_w=torch.cat([pad(tr.vel_w) for tr in moved]),
            acc_w=torch.cat([pad(tr.acc_w) for tr in moved]),
            curvature_inv_m=torch.cat([pad(tr.curvature_inv_m) for tr in moved]),
            n_samples=torch.cat([tr.n_samples for tr in moved]),
            periodic=torch.cat([tr.periodic for tr in moved]),
            names=tuple(n for tr in moved for n in tr.names),
            dt_s=dt_s,
        )

    # ------------------------------------------------------------------ batch views
    @property
    def num_scenes(self) -> int:
        """Number of scenes S."""
        return self.pos_w.shape[0]

    @property
    def duration_s(self) -> Tensor:
        """(S,) s: the period of periodic scenes, (n - 1) * dt of the others."""
        n = self.n_samples.to(self.pos_w.dtype)
        return torch.where(self.periodic, n, n - 1.0) * self.dt_s

    def time_share(self, *, min_speed_mps: float = 0.0, min_lateral_acc_mps2: float = 0.0) -> Tensor:
        """(S,) share of each scene's time with speed >= ``min_speed_mps`` and lateral (turning)
        acceleration v^2 * curvature >= ``min_lateral_acc_mps2``.

        Samples lie on a uniform time grid, so this is a share of time, not of arc length: a loop
        whose speed varies spends most of its time on its slow parts.
        """
        speed = self.vel_w.norm(dim=-1)
        hit = (speed >= min_speed_mps) & (speed * speed * self.curvature_inv_m >= min_lateral_acc_mps2)
        valid = torch.arange(self.pos_w.shape[1], device=self.pos_w.device) < self.n_samples[:, None]
        return (hit & valid).sum(-1).to(self.pos_w.dtype) / self.n_samples.to(self.pos_w.dtype)

    def to(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> SampledTrajectory:
        """Copy with float tables in ``dtype`` and all tensors on ``device`` (None: unchanged)."""
        fl = {"device": device, "dtype": dtype or self.pos_w.dtype}
        return dataclasses.replace(
            self,
            pos_w=self.pos_w.to(**fl),
            vel_w=self.vel_w.to(**fl),
            acc_w=self.acc_w.to(**fl),
            curvature_inv_m=self.curvature_inv_m.to(**fl),
            n_samples=self.n_samples.to(device=device),
            periodic=self.periodic.to(device=device),
        )

    def select(self, index: Tensor | Sequence[int]) -> SampledTrajectory:
        """Subset (or reordering, repeats allowed) of scenes; trims padding no scene needs."""
        idx = torch.as_tensor(index, dtype=torch.long, device=self.pos_w.device).reshape(-1)
        n = self.n_samples[idx]
        length = int(n.max()) if idx.numel() else 2
        return dataclasses.replace(
            self,
            pos_w=self.pos_w[idx, :length],
            vel_w=self.vel_w[idx, :length],
            acc_w=self.acc_w[idx, :length],
            curvature_inv_m=self.curvature_inv_m[idx, :length],
            n_samples=n,
            periodic=self.periodic[idx],
            names=tuple(self.names[i] for i in idx.tolist()),
        )

    def shifted(self, offset_w: Tensor) -> SampledTrajectory:
        """Copy translated by ``offset_w`` (S, 3) m, world frame (velocities unchanged)."""
        offset_w = torch.as_tensor(offset_w, dtype=self.pos_w.dtype, device=self.pos_w.device)
        if offset_w.shape != (self.num_scenes, 3):
            raise ConfigError(f"offset_w must be ({self.num_scenes}, 3), got {tuple(offset_w.shape)}")
        return dataclasses.replace(self, pos_w=self.pos_w + offset_w[:, None, :])

    # ------------------------------------------------------------------ lookups
    def _bracket(self, t_s: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Sample indices i0, i1 (S,) long and weight w1 (S,) of i1 for times ``t_s`` (S,) s."""
        t_s = torch.as_tensor(t_s, dtype=self.pos_w.dtype, device=self.pos_w.device)
        if t_s.shape != (self.num_scenes,):
            raise ConfigError(f"t_s must be ({self.num_scenes},), got {tuple(t_s.shape)}")
        n_f = self.n_samples.to(t_s.dtype)
        u = t_s / self.dt_s
        # Periodic: u in [0, n); index n is sample 0 again, so i1 wraps with a modulo.
        u_per = torch.remainder(u, n_f)
        # Non-periodic: clamp to [0, n - 1]; i0 <= n - 2 keeps i1 = i0 + 1 valid.
        u_lin = torch.minimum(torch.clamp(u, min=0.0), n_f - 1.0)
        u = torch.where(self.periodic, u_per, u_lin)
        i0 = torch.floor(u).long()
        i0 = torch.minimum(i0, torch.where(self.periodic, self.n_samples - 1, self.n_samples - 2))
        w1 = u - i0.to(u.dtype)
        i1 = torch.where(self.periodic, torch.remainder(i0 + 1, self.n_samples), i0 + 1)
        return i0, i1, w1

    def _interp(self, table: Tensor, i0: Tensor, i1: Tensor, w1: Tensor) -> Tensor:
        rows = torch.arange(self.num_scenes, device=table.device)
        w = w1.reshape(-1, *([1] * (table.dim() - 2)))
        return table[rows, i0] * (1.0 - w) + table[rows, i1] * w

    def state(self, t_s: Tensor) -> TargetState:
        """Interpolated target state at ``t_s`` (S,) s; see the module docstring for wrap/clamp."""
        i0, i1, w1 = self._bracket(t_s)
        return TargetState(
            pos_w=self._interp(self.pos_w, i0, i1, w1),
            vel_w=self._interp(self.vel_w, i0, i1, w1),
            acc_w=self._interp(self.acc_w, i0, i1, w1),
        )

    def curvature(self, t_s: Tensor) -> Tensor:
        """Path curvature (S,) 1/m at ``t_s`` (S,) s, same lookup as :meth:`state`."""
        i0, i1, w1 = self._bracket(t_s)
        return self._interp(self.curvature_inv_m, i0, i1, w1)


def curvature_from_derivatives(vel: np.ndarray, acc: np.ndarray, min_speed_mps: float = 1e-3) -> np.ndarray:
    """Path curvature |v x a| / |v|^3 (T,) 1/m from (T, 3) tables; 0 where |v| < min_speed_mps.

    A standing target has no path direction, so its curvature is reported as 0, not infinity.
    """
    speed = np.linalg.norm(vel, axis=1)
    cross = np.linalg.norm(np.cross(vel, acc), axis=1)
    moving = speed >= min_speed_mps
    return np.where(moving, cross / np.where(moving, speed, 1.0) ** 3, 0.0)
