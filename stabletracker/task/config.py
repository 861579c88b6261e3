"""The tracking task's configuration and the observation layout (see task/tracking.py for the task).

Observation (16 numbers, paper Sec. III-A, heading frame H = world rotated by the drone's yaw):
``[v_H (3), q_W (4), Omega_B (3), p^t_H (3), v^t_H (3)]``; with ``obs_distance`` the desired
distance d (m) and the range error follow (18); with ``obs_history_steps`` k, k rows of the
policy's recent commands and own states (task/history.py, 10 numbers each).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from stabletracker.dynamics import SimConfig
from stabletracker.errors import ConfigError
from stabletracker.targets import RandomPathConfig
from stabletracker.targets.agile import AgileConfig
from stabletracker.task import history as hist
from stabletracker.task.camera import CameraConfig
from stabletracker.task.perception import PerceptionConfig
from stabletracker.task.randomisation import RandomisationConfig
from stabletracker.task.reward import RewardWeights

OBS_DIM = 16
# Where things sit in the observation (module docstring): the drone's velocity v_H (3, m/s), the
# target's relative height (z of p^t_H, m), its relative velocity v^t_H (3, m/s) and, with
# ``obs_distance``, the desired distance d (m) followed by the range error.
OBS_VEL = 0
OBS_TARGET_REL_Z = 12
OBS_TARGET_REL_VEL = 13
OBS_DESIRED_DISTANCE = 16
ACT_DIM = 4
OBS_ATTITUDES = ("world", "heading")


# Largest batch a config may ask for: ~1 M agents is already tens of GB of BPTT graph on a GPU
# (the paper trains 256); a typo (1e8 scenes) must be a one-line error, not an allocation that hangs.
MAX_AGENTS = 2**20


@dataclass(frozen=True)
class TaskConfig:
    """Everything that defines the tracking task (shared by every algorithm and baseline)."""

    num_scenes: int = 32
    agents_per_scene: int = 8
    distance_m: float = 3.0  # desired distance d to the target (every agent unless a range is set)
    # Per-agent desired distance drawn uniformly from [lo, hi] m at every (re)start (None: d =
    # distance_m, the paper's). Drawn after all other start values, so a fixed-d task keeps its
    # random stream.
    distance_range_m: tuple[float, float] | None = None
    # Mean rate of mid-episode re-draws of d per agent (Poisson, 1/s); 0 = d fixed per episode.
    distance_changes_per_s: float = 0.0
    obs_distance: bool = False  # append d and the range error to the observation (18 numbers)
    # Attitude in the observation: "world", the paper's q_W; or "heading", the same rotation with
    # the yaw taken out (q_H = q_yaw^-1 q_W), so that, like every other vector of the observation,
    # it does not depend on which way the world's x axis points (module docstring).
    obs_attitude: str = "world"
    episode_steps: int = 1000  # time limit (30 s at 33 Hz), then truncation
    start_distance_min_m: float = 1.0
    start_distance_max_m: float = 5.0
    start_height_offset_min_m: float = -0.5  # start height relative to the target
    start_height_offset_max_m: float = 1.0
    min_start_height_m: float = 0.3
    # Random starts tilted by up to this angle about a random horizontal axis (0: level, the
    # paper's). Practice in recovering from attitudes the policy would otherwise only meet after
    # a mistake, e.g. over-banking in a tight corner.
    start_tilt_max_deg: float = 0.0
    obs_noise_pos_m: float = 0.02  # std of noise on the relative target position
    obs_noise_vel_mps: float = 0.05  # std of noise on the relative target velocity
    drag_scale_min: float = 0.5  # per-agent multiplier on the airframe's drag coefficients
    drag_scale_max: float = 1.5
    max_distance_m: float = 12.0  # farther than this from the target terminates
    min_height_m: float = 0.0  # below this is a crash
    redraw_every_steps: int = 0  # re-draw random targets every K control steps (0: never)
    airframe: str = "visfly"  # built-in name or YAML path
    sim: SimConfig = field(default_factory=SimConfig)
    reward: RewardWeights = field(default_factory=RewardWeights)
    camera: CameraConfig = field(default_factory=CameraConfig)
    paths: RandomPathConfig = field(default_factory=RandomPathConfig)
    # The target sensor and estimators the policy observes through ("ideal": the true state).
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    # With realistic perception: the fraction of agents that observe through it, drawn per agent
    # at every (re)start; the others observe the true state with the noise above (training on a
    # mix keeps the fast-target practice that a lagging estimate would take away).
    perception_fraction: float = 1.0
    # Real-flight variation per agent (task/randomisation.py): each agent's vehicle (delay, motor
    # lag, thrust, mass, inertia) and wind, drawn at every (re)start; the default varies nothing.
    randomisation: RandomisationConfig = field(default_factory=RandomisationConfig)
    # The policy's memory (task/history.py): its last k commands and own-state observations,
    # appended to the observation (10 numbers per step); 0: none (the paper's memoryless input).
    obs_history_steps: int = 0
    # The history as values only: BPTT does not run back through the rows it holds (the window
    # already carries each command's effect through the motion); the flown input is the same.
    obs_history_detached: bool = False
    # Fraction of the random training scenes that manoeuvre like a drone (targets/agile.py:
    # stops, reversals, sharp turns at up to 10 m/s^2) instead of following a smooth loop.
    agile_fraction: float = 0.0
    agile: AgileConfig = field(default_factory=AgileConfig)

    def __post_init__(self) -> None:
        if self.num_scenes < 1 or self.agents_per_scene < 1:
            raise ConfigError("num_scenes and agents_per_scene must be >= 1")
        if self.num_scenes * self.agents_per_scene > MAX_AGENTS:
            n = self.num_scenes * self.agents_per_scene
            raise ConfigError(f"num_scenes x agents_per_scene must be at most {MAX_AGENTS:,} agents (the state "
                              f"alone would not fit in memory), got {n:,}")  # fmt: skip
        if not 0 < self.start_distance_min_m <= self.start_distance_max_m:
            raise ConfigError("need 0 < start_distance_min_m <= start_distance_max_m")
        if not 0 <= self.start_tilt_max_deg <= 180:
            raise ConfigError("start_tilt_max_deg must lie in [0, 180]")
        if not 0 <= self.drag_scale_min <= self.drag_scale_max:
            raise ConfigError("need 0 <= drag_scale_min <= drag_scale_max")
        if self.distance_m <= 0 or self.max_distance_m <= self.start_distance_max_m:
            raise ConfigError("need distance_m > 0 and max_distance_m > start_distance_max_m")
        if self.episode_steps < 1 or self.redraw_every_steps < 0:
            raise ConfigError("episode_steps must be >= 1 and redraw_every_steps >= 0")
        if self.distance_range_m is not None:
            lo, hi = self.distance_range_m
            if not 0 < lo <= hi < self.max_distance_m:
                raise ConfigError("need 0 < distance_range_m[0] <= distance_range_m[1] < max_distance_m")
        if not self.distance_changes_per_s >= 0:
            raise ConfigError("distance_changes_per_s must be >= 0")
        if self.distance_changes_per_s > 0 and self.distance_range_m is None:
            raise ConfigError("distance_changes_per_s > 0 needs a distance_range_m to draw from")
        if not 0.0 <= self.perception_fraction <= 1.0:
            raise ConfigError(f"perception_fraction must lie in [0, 1], got {self.perception_fraction}")
        if self.obs_attitude not in OBS_ATTITUDES:
            raise ConfigError(f"obs_attitude must be one of {', '.join(OBS_ATTITUDES)}, got '{self.obs_attitude}'")
        k = self.obs_history_steps
        if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= hist.MAX_HISTORY_STEPS:
            raise ConfigError(f"obs_history_steps must be a whole number in [0, {hist.MAX_HISTORY_STEPS}], got {k}")
        if k and not self.obs_distance:  # the history follows d and the range error (task/history.py)
            raise ConfigError("obs_history_steps > 0 needs obs_distance=true")
        if self.obs_history_detached and not k:
            raise ConfigError("obs_history_detached=true needs obs_history_steps > 0 (there is no history to detach)")
        if not 0.0 <= self.agile_fraction <= 1.0:
            raise ConfigError(f"agile_fraction must lie in [0, 1], got {self.agile_fraction}")

    @property
    def num_agents(self) -> int:
        return self.num_scenes * self.agents_per_scene

    @property
    def obs_dim(self) -> int:
        return self.base_obs_dim + hist.ROW_DIM * self.obs_history_steps

    @property
    def base_obs_dim(self) -> int:
        """The numbers before the history: 16, or 18 with d and the range error."""
        return OBS_DIM + (2 if self.obs_distance else 0)

