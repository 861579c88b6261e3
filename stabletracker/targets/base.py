"""The target contract: where the target is at a given time, for a batch of scenes.

Every target source (built-in shapes, the random training generator, scripted scenarios,
recorded CSV paths) produces a :class:`~stabletracker.targets.sampled.SampledTrajectory`, which
satisfies :class:`Target`. The layers above use ``SampledTrajectory`` itself (its tables, stacking
and curvature), not only this protocol; the protocol is what a new target source must offer.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

from torch import Tensor


class TargetState(NamedTuple):
    """Target kinematics at one instant per scene (world frame ENU: x east, y north, z up).

    Attributes:
        pos_w: (S, 3) position, m.
        vel_w: (S, 3) velocity, m/s.
        acc_w: (S, 3) acceleration, m/s^2.
    """

    pos_w: Tensor
    vel_w: Tensor
    acc_w: Tensor


@runtime_checkable
class Target(Protocol):
    """A batch of S target motions, each with its own clock."""

    @property
    def num_scenes(self) -> int:
        """Number of scenes S."""
        ...

    def state(self, t_s: Tensor) -> TargetState:
        """Target state at times ``t_s`` (S,) s, one clock per scene."""
        ...
