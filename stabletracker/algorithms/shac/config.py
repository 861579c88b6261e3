"""SHAC hyperparameters in one dataclass; presets for this CPU (quick) and for a GPU (paper)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from stabletracker.config import replace_nested
from stabletracker.errors import ConfigError
from stabletracker.targets import RandomPathConfig
from stabletracker.task import RewardWeights, TaskConfig
from stabletracker.task.perception import PerceptionConfig
from stabletracker.task.randomisation import RandomisationConfig
from stabletracker.task.sensing import SensorConfig


@dataclass(frozen=True)
class SHACConfig:
    """Short-Horizon Actor-Critic (Xu et al. 2022) as used for StableTracker (REFERENCE.md §3)."""

    task: TaskConfig = field(default_factory=TaskConfig)
    total_steps: int = 100_000_000  # agent-steps (env steps x agents)
    horizon: int = 32  # BPTT window, control steps
    gamma: float = 0.99
    td_lambda: float = 0.95
    actor_hidden: tuple[int, ...] = (512, 512, 512)
    critic_hidden: tuple[int, ...] = (512, 512, 512)
    layer_norm: bool = True
    init_std: float = 0.2  # initial policy std (pre-tanh)
    # > 0: the policy std is not learned but follows a cosine from init_std to final_std over the
    # run, so that the closed loop the policy is trained in ends close to the deterministic one it
    # is evaluated and flown in (docs/training.md: the vertical offset). 0: learned std (SHAC's).
    final_std: float = 0.0
    actor_lr: float = 5e-4
    critic_lr: float = 5e-4
    lr_final_fraction: float = 0.2  # cosine decay to this fraction of the initial rates
    weight_decay: float = 1e-4  # AdamW
    betas: tuple[float, float] = (0.7, 0.95)
    actor_grad_clip: float = 1.0
    critic_grad_clip: float = 1.0
    critic_iterations: int = 16  # passes over the window's data
    critic_minibatches: int = 4
    target_polyak: float = 0.2  # target <- (1 - polyak) target + polyak critic, once per window
    use_critic: bool = True  # False: plain BPTT over the window (ablation)
    gradient_decay: float = 1.0  # per-step state-gradient factor (DiffPhysDrone); 1 = off
    max_bad_updates: int = 20  # consecutive non-finite updates before stopping
    # Skip an actor update whose gradient norm exceeds this many times its running mean (EMA over
    # ~20 windows, after 20 windows of warm-up); 0 = off. Chaotic BPTT windows give such spikes.
    # After spike_max_skips skips in a row the update is taken and the mean restarts from it.
    grad_spike_factor: float = 0.0
    spike_max_skips: int = 10
    test_every_steps: int = 500_000  # test-mode reward on held-out random paths
    test_steps: int = 300
    checkpoint_every_steps: int = 1_000_000
    compile_dynamics: bool = True
    # After training, calibrate the final policy's vertical trim on held-out loops
    # (evaluation/trim.py): `stabletracker train` and `sweep` do it, the trainer never evaluates.
    trim: bool = False

    def __post_init__(self) -> None:
        if self.horizon < 1 or self.total_steps < 1:
            raise ConfigError("horizon and total_steps must be >= 1")
        if not (0 < self.gamma <= 1 and 0 <= self.td_lambda <= 1):
            raise ConfigError("need 0 < gamma <= 1 and 0 <= td_lambda <= 1")
        if not 0 < self.gradient_decay <= 1:
            raise ConfigError("gradient_decay must lie in (0, 1]")
        if self.grad_spike_factor < 0 or self.spike_max_skips < 1:
            raise ConfigError("grad_spike_factor must be >= 0 and spike_max_skips >= 1")
        if not 0 <= self.final_std <= self.init_std:
            raise ConfigError("final_std must lie in [0, init_std] (0: learned std)")
        if self.critic_minibatches < 1 or self.critic_iterations < 0:
            raise ConfigError("critic_minibatches must be >= 1 and critic_iterations >= 0")
        self._check_optimiser()
        for name in ("checkpoint_every_steps", "test_every_steps", "test_steps", "max_bad_updates"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")

    def _check_optimiser(self) -> None:
        """The optimiser's numbers, each a one-line error naming the key and its range: an inf or
        negative rate would train for the whole budget on NaN (or not at all) before anyone saw it."""
        for name in ("actor_grad_clip", "critic_grad_clip", "init_std"):
            if not 0 < getattr(self, name) < math.inf:
                raise ConfigError(f"{name} must be > 0 and finite, got {getattr(self, name)}")
        for name in ("actor_lr", "critic_lr"):  # 0 freezes the network (the critic-update tests do)
            if not 0 <= getattr(self, name) < math.inf:
                raise ConfigError(f"{name} must be >= 0 and finite (0: frozen), got {getattr(self, name)}")
        if not 0 <= self.weight_decay < math.inf:
            raise ConfigError(f"weight_decay must be >= 0 and finite, got {self.weight_decay}")
        if not 0 <= self.lr_final_fraction <= 1:
            raise ConfigError(f"lr_final_fraction must lie in [0, 1], got {self.lr_final_fraction}")
        if not 0 < self.target_polyak <= 1:
            raise ConfigError(f"target_polyak must lie in (0, 1], got {self.target_polyak}")
        if not all(0 <= b < 1 for b in self.betas):
            raise ConfigError(f"betas must each lie in [0, 1) (Adam's), got {list(self.betas)}")

    @property
    def steps_per_window(self) -> int:
        return self.horizon * self.task.num_agents


def quick_task_d3() -> TaskConfig:
    """The quick preset's task until 2026-12-15, which PPO and SAC still train on: the paper's
    16-number observation at a fixed d = 3 m, 256 agents in 32 scenes."""
    # Perception weight c0 = 0.25 instead of VisFly's 0.05: with 0.05 the drone settled 0.23 m
    # above the target (|e_V| 0.13-0.38 on the test shapes), because cos-shaped R_per is flat near
    # its optimum; 0.25 brought |e_V| to 0.02-0.10 up to 2 m/s (docs/training.md, same seed).
    # Path speeds 0.5-5 m/s per control point instead of 0-4: a loop spends its time on its slow
    # parts, so with 0-4 m/s only 10 % of the training time was at >= 3 m/s (the bar's top speed)
    # and 2.4 % at >= 5 m/s^2 of turning acceleration; with 0.5-5 m/s 29 % and 7.8 %
    # (SampledTrajectory.time_share). Over seeds 0-5 the median lost fraction on the validation
    # suite went from 5.2 % to 2.2 %, at 4 m/s from 18.9 % to 8.8 % (docs/training.md).
    # Random starts banked up to 90 deg (the paper starts level): the policies trained from level
    # starts flipped over after levelling out from a 75 deg bank (recovery suite, 31 % lost, median
    # of seeds 0-3) and on one test shape at a tight corner. With banked starts 6.9 %, and the
    # validation medians fell too (2.2 -> 1.2 % overall, 8.8 -> 4.7 % at 4 m/s; docs/training.md).
    # Targets re-drawn every 1000 control steps (one 30 s episode) so that ~6 M steps still see
    # hundreds of different paths.
    # Unmirrored loops (all turning left), as the shipped PPO/SAC policies were trained, so that
    # their recorded commands still reproduce them; SHAC's quick preset mirrors half (below).
    return TaskConfig(num_scenes=32, agents_per_scene=8, redraw_every_steps=1000,
                      reward=RewardWeights(perception=0.25),
                      paths=RandomPathConfig(speed_min_mps=0.5, speed_max_mps=5.0, mirror_fraction=0.0),
                      start_tilt_max_deg=90.0)


def _quick() -> SHACConfig:
    # The recipe of 2026-12-15 (docs/training.md, "The distance-conditioned recipe"), on the task above
    # plus what the distance-conditioned tracker needs. Each choice was measured on the held-out
    # validation loops, never on 8/B/D:
    # * d drawn per agent from 1-6 m at every start and re-drawn mid-flight 0.1 times per s, and
    #   observed (18 numbers): the policy holds any d instead of the 3 m it was trained at.
    # * The attitude observed in the heading frame (yaw removed, w >= 0). With the paper's q_W the
    #   policies failed from the front on half the validation loops (15 % lost at 1 m/s, 80-90 %
    #   on the loops heading south/west): every training start had yaw in [pi, 3 pi), i.e. w <= 0,
    #   so evaluation starts with w > 0 were unfamiliar inputs. Heading-frame: 0 % lost.
    # * An image-centring term (c_img 0.3 per rad), c1 = 0.1 per m of distance error and a
    #   penalty on the velocity relative to the target (0.02 per m/s): with c1 = 0.02 the range
    #   error was 0.17-0.53 m at 1-2 m/s at 1.5 and 4.5 m; the image term alone taught the policy to
    #   orbit the target at ~1 rad/s, 0.6-0.8 m above it, nose tilted at it (the relative-velocity
    #   term stops that).
    # * The policy std scheduled from 0.2 to 0.05 instead of learned (~0.18 at the end): the
    #   steady vertical offset was a train/flight mismatch. Sampling actions with the training
    #   std, a policy centred the target (signed e_V -0.004); flying its mean it sat 4 cm low
    #   (-0.036). With the std annealed the two closed loops end close to each other.
    # * 1024 agents (128 scenes) per window, a 2 x 256 actor and critic, 2 critic passes, actor
    #   learning rate 1e-3: the window costs the simulator's per-step overhead more than its
    #   width, so 4x the agents cost 1.5-2x the window time, and the larger batch allows the
    #   larger learning rate. Whole trainings, alone with 2 threads: 3.4e4 agent-steps/s (the
    #   previous preset 1.7e4).
    # * Since the second iteration (docs/training.md, "Both senses of turning"): half the training
    #   loops mirrored (RandomPathConfig.mirror_fraction, the default now). Every loop used to go
    #   round by increasing angle, i.e. turn left; the policies held the distance in left turns
    #   only (seed 0 of the first recipe: |e_d| 0.14 m on a validation loop at 3 m/s, 0.90 m on its
    #   mirror image). Judged on the `validation_bar` suite (the bar's checks on held-out loops
    #   turning both ways, never 8/B/D), then: image 0.45 per rad with a 0.005 rad smoothing
    #   (a steeper pull in the last few mrad: slow |e_V| 0.063 -> 0.044 on seed 0), c1 = 0.15 per m,
    #   and 4 M agent-steps so that the recipe fits two minutes. Image 0.5-0.6 centred better
    #   but lost the target in tight turns at 3 m/s (4.6-68 %); 0.45 with c1 0.15 and the default
    #   0.02 rad smoothing left slow |e_V| at 0.063 on two of three seeds.
    # * Not (yet) the slow-target vertical pull of the third iteration (docs/training.md,
    #   `task.reward.image_slow_vertical=0.45`): it centres every seed (slow |e_V| 0.018-0.027) but
    #   its 10-seed sweep passed the bar on 6 (4 lost 7-18 % at 3 m/s), against 8 for this recipe,
    #   which the shipped policy was trained with.
    # * Since 2026-12-15, afternoon (docs/training.md, "The vertical trim"): after training, the final
    #   policy's steady vertical offset is measured on held-out slow loops and trimmed out of its
    #   input (evaluation/trim.py, ~5 s). The height a policy settles at differs between seeds
    #   (slow |e_V| at 3 m 0.026-0.056 over 10 seeds); every way of pinning it in training lost
    #   the target in fast turns. On validation_bar the trim took the 10 seeds' slow |e_V| to
    #   0.033-0.042 (from 0.033-0.064) and left their 3 m/s losses as they were.
    base = quick_task_d3()
    task = dataclasses.replace(
        base, num_scenes=128, distance_range_m=(1.0, 6.0), distance_changes_per_s=0.1, obs_distance=True,
        obs_attitude="heading", paths=dataclasses.replace(base.paths, mirror_fraction=0.5),
        reward=dataclasses.replace(
            base.reward, image=0.45, image_smooth_rad=0.005, distance=0.15, relative_velocity=0.02
        ),
    )  # fmt: skip
    return SHACConfig(
        task=task,
        total_steps=4_000_000,
        actor_hidden=(256, 256),
        critic_hidden=(256, 256),
        critic_iterations=2,
        actor_lr=1e-3,
        critic_lr=1e-3,
        final_std=0.05,
        test_every_steps=1_000_000,
        checkpoint_every_steps=1_000_000,
        trim=True,
    )


# Real-flight variation for the robust recipe (task/randomisation.py): the ranges of the
# robustness bar's conditions (docs/robustness.md) and a little beyond, so that every condition
# lies inside what training met.
ROBUST_RANDOMISATION = RandomisationConfig(
    command_delay_steps=(0, 2), motor_time_constant_s=(0.02, 0.06), thrust_scale=(0.8, 1.2),
    mass_scale=(0.85, 1.2), inertia_scale=(0.7, 1.3), wind_mps=(0.0, 3.0), gust_mps=(0.0, 1.5),
)  # fmt: skip


def _robust() -> SHACConfig:
    # The quick recipe trained over what real flight varies (docs/robustness.md, "The robust
    # recipe"): every agent its own vehicle (delay 0-2 steps, motor lag 20-60 ms, thrust x0.8-1.2,
    # mass x0.85-1.2, inertia x0.7-1.3) in its own wind (0-3 m/s, gusts 0-1.5 m/s); a quarter of
    # the scenes drone-like manoeuvres (stops, reversals, sharp turns at 5-10 m/s^2); 30 % of the
    # agents (drawn at every start) observing through the realistic camera sensor and filter.
    # No memory in the input (obs_history_steps 0): on held-out loops (robust_validation, seed 0,
    # six conditions) the last 3 steps in the input gave a summed 3 m/s lost fraction of 29.0 %
    # against 26.3 % without, and 6 steps 251 % (docs/robustness.md, "Memory").
    base = _quick()
    task = dataclasses.replace(
        base.task, randomisation=ROBUST_RANDOMISATION, agile_fraction=0.25,
        perception=PerceptionConfig(sensor=SensorConfig(kind="realistic")), perception_fraction=0.3,
    )  # fmt: skip
    return dataclasses.replace(base, task=task, total_steps=6_000_000)


def _paper() -> SHACConfig:
    # The paper's scale: 256 agents in 32 scenes, 3 x 512, re-draw every 3 M agent-steps.
    task = TaskConfig(num_scenes=32, agents_per_scene=8, redraw_every_steps=3_000_000 // 256)
    return SHACConfig(task=task, total_steps=100_000_000)


def _tiny() -> SHACConfig:
    # For tests and smoke runs: seconds, not minutes.
    task = TaskConfig(num_scenes=2, agents_per_scene=2, episode_steps=100)
    return SHACConfig(
        task=task,
        total_steps=2 * 4 * 8,
        horizon=8,
        actor_hidden=(32, 32),
        critic_hidden=(32, 32),
        critic_iterations=2,
        critic_minibatches=2,
        test_every_steps=32,
        test_steps=10,
        checkpoint_every_steps=32,
        compile_dynamics=False,
    )


PRESETS = {"quick": _quick, "robust": _robust, "paper": _paper, "tiny": _tiny}


def preset(name: str) -> SHACConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown preset '{name}' (choose from {', '.join(PRESETS)})")
    return PRESETS[name]()


__all__ = ["PRESETS", "SHACConfig", "dataclasses", "preset", "quick_task_d3", "replace_nested"]
