"""SHAC hyperparameters in one dataclass; presets for this CPU (quick) and for a GPU (paper)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from stabletracker.config import replace_nested
from stabletracker.errors import ConfigError
from stabletracker.task import TaskConfig
from stabletracker.task.perception import PerceptionConfig
from stabletracker.task.presets import quick_task
from stabletracker.task.randomisation import RandomisationConfig
from stabletracker.task.sensing import SensorConfig

MAX_MEMORY_DIM = 1024  # GRU units: past this a typo, not a recipe


@dataclass(frozen=True)
class SHACConfig:
    """Short-Horizon Actor-Critic (Xu et al., ICLR 2022; docs/sources.md) as used for StableTracker
    (the paper Sec. III-C; docs/training.md)."""

    task: TaskConfig = field(default_factory=TaskConfig)
    total_steps: int = 100_000_000  # agent-steps (env steps x agents)
    horizon: int = 32  # BPTT window, control steps
    gamma: float = 0.99
    td_lambda: float = 0.95
    actor_hidden: tuple[int, ...] = (512, 512, 512)
    # > 0: a recurrent actor, a GRU of this many hidden units before the MLP (networks.py,
    # RecurrentActor), its state carried through each BPTT window and zeroed at every reset.
    # 0: the memoryless MLP actor (the paper's).
    actor_memory_dim: int = 0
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
    # True: an asymmetric critic, which also sees what only the simulator knows (the true target,
    # the drawn vehicle, wind and sensor: task/privileged.py); the actor is unchanged.
    privileged_critic: bool = False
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
    # With ``trim``, also the range trim (a policy that observes d): the desired distance it
    # observes is moved where it settles short of or beyond d (evaluation/trim.py).
    trim_range: bool = False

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
        if self.trim_range and not self.trim:  # the range trim is calibrated in the vertical trim's pass
            raise ConfigError("trim_range=true needs trim=true (the range trim runs with the vertical trim)")
        if self.trim_range and not (self.task.obs_distance and self.task.distance_range_m is not None):
            # the range trim asks for another d: only a policy that observes d, trained over a range of it
            raise ConfigError("trim_range=true needs task.obs_distance=true and a task.distance_range_m")
        if not 0 <= self.actor_memory_dim <= MAX_MEMORY_DIM:
            raise ConfigError(f"actor_memory_dim must lie in [0, {MAX_MEMORY_DIM}] (0: no memory), "
                              f"got {self.actor_memory_dim}")  # fmt: skip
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


def _quick() -> SHACConfig:
    # The distance-conditioned recipe (docs/training.md) on task/presets.quick_task (the task's
    # choices are explained there). Each choice was measured on held-out validation loops, never
    # on 8/B/D:
    # * The policy std scheduled from 0.2 to 0.05 instead of learned (~0.18 at the end): the
    #   steady vertical offset was a train/flight mismatch. Sampling actions with the training
    #   std, a policy centred the target (signed e_V -0.004); flying its mean it sat 4 cm low
    #   (-0.036). With the std annealed the two closed loops end close to each other.
    # * 1024 agents (128 scenes) per window, a 2 x 256 actor and critic, 2 critic passes, actor
    #   learning rate 1e-3: the window costs the simulator's per-step overhead more than its
    #   width, so 4x the agents cost 1.5-2x the window time, and the larger batch allows the
    #   larger learning rate. 4 M agent-steps so that the recipe fits two minutes on a fast CPU.
    # * A 2 x 128 critic regressed in one pass (was 2 x 256, two passes): the regression had
    #   become the largest part of the window (0.38 of 0.98 s), and a 2 x 128 pass costs a
    #   quarter of a 2 x 256 one's matmul FLOPs. On seeds 0-9 against the old critic (sweeps
    #   with snapshots; docs/training.md, "The critic cut"): 8 of 10 pass the bar either way,
    #   7 of 10 validation_bar, the first passing snapshot at a median 3.01 M agent-steps either
    #   way; the window 0.686 s against 1.146 s.
    # * The vertical trim (docs/training.md, "The vertical trim"): after training, the final
    #   policy's steady vertical offset is measured on held-out slow loops and trimmed out of its
    #   input (evaluation/trim.py, ~5 s). The height a policy settles at differs between seeds
    #   (slow |e_V| at 3 m 0.026-0.056 over 10 seeds); every way of pinning it in training lost
    #   the target in fast turns. On validation_bar the trim took the 10 seeds' slow |e_V| to
    #   0.033-0.042 (from 0.033-0.064) and left their 3 m/s losses as they were.
    task = quick_task()
    return SHACConfig(
        task=task,
        total_steps=4_000_000,
        actor_hidden=(256, 256),
        critic_hidden=(128, 128),
        critic_iterations=1,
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
    command_delay_steps=(0, 3), motor_time_constant_s=(0.02, 0.06), thrust_scale=(0.8, 1.2),
    mass_scale=(0.85, 1.2), inertia_scale=(0.7, 1.3), wind_mps=(0.0, 3.0), gust_mps=(0.0, 1.5),
    sensor_latency_steps=(0, 3), pixel_noise_px=(1.0, 4.0), range_noise_frac=(0.02, 0.1), dropout_prob=(0.0, 0.15),
)  # fmt: skip


def _robust() -> SHACConfig:
    # The quick recipe trained over what real flight varies (docs/robustness.md, "The robust
    # recipe"): every agent its own vehicle (delay 0-3 steps, motor lag 20-60 ms, thrust x0.8-1.2,
    # mass x0.85-1.2, inertia x0.7-1.3) in its own wind (0-3 m/s, gusts 0-1.5 m/s); a quarter of
    # the scenes drone-like manoeuvres (stops, reversals, sharp turns at 5-10 m/s^2); 30 % of the
    # agents (drawn at every start) observing through the realistic camera sensor and filter, each
    # its own sensor (latency 0-3 steps, 1-4 px, range noise 2-10 %, dropout 0-15 %). The delay
    # range past 2 steps and the per-agent sensor were chosen on held-out loops (robust_validation,
    # seed 0, the six-condition rule below: 21.9 % against 26.3 % for delay 0-2 and one sensor).
    # No history rows in the input (obs_history_steps 0): on held-out loops (robust_validation,
    # seed 0, six conditions) the last 3 steps in the input gave a summed 3 m/s lost fraction of
    # 29.0 % against 26.3 % without, and 6 steps 251 % (docs/robustness.md, "Memory").
    # The ground barrier (reward.ground 1 per m, 0.5 m margin, 0.5 s look-ahead): the combined
    # case's long losses were crashes (a late, weak drone overshooting into a tight turn and
    # diving into the ground), which no gradient sees. On robust_validation, six-condition sum:
    # seed 0 21.9 -> 2.4 %, seed 1 28.9 -> 1.9 % (docs/robustness.md, "Crashes").
    # The range trim (trim_range): with the barrier, 4 of 10 seeds settled 0.30-0.38 m short of
    # d = 4.5 m on slow targets (the bar allows 0.3). Weighting the range more in training made
    # the policy orbit the target from above, and a larger relative-velocity penalty (which stops
    # the orbit) compressed the range towards 3 m and lost more at 3 m/s; asking the trained
    # policy for the distance it flies short of, calibrated on the trim loops like the vertical
    # trim, changes nothing in training. On the relative-velocity candidate (seeds 0 and 8) it
    # took slow |e_d| on validation_bar from 0.32 / 0.28 m to 0.08 m at 4.5 m and from 0.36 / 0.38
    # to 0.24 / 0.26 m at 1.5 m (docs/robustness.md, "The range at 4.5 m").
    # Memory: a recurrent actor (a GRU of 32 units before the MLP, actor_memory_dim) with the
    # asymmetric critic (privileged_critic). Alone, the critic stopped the orbit around slow
    # targets on 9 of 10 seeds but cost sensor robustness; the GRU alone trained as well as no
    # memory but still orbited (seed 0); together, on held-out loops (validation_bar,
    # robust_validation; seeds 0 and 8), neither orbits and the six-condition sum fell on both
    # seeds (2.4 -> 2.1 %, 5.3 -> 4.2 %) (docs/robustness.md, "A recurrent actor"). The history
    # rows (obs_history_steps) failed 4 of 5 times on the same loops.
    base = _quick()
    task = dataclasses.replace(
        base.task, randomisation=ROBUST_RANDOMISATION, agile_fraction=0.25,
        perception=PerceptionConfig(sensor=SensorConfig(kind="realistic")), perception_fraction=0.3,
        reward=dataclasses.replace(base.task.reward, ground=1.0),
    )  # fmt: skip
    # The critic of the quick recipe before its cut (2 x 256, two passes), kept: the robust
    # recipe's ten seeds and checkpoints/shac_robust were trained and checked with it.
    return dataclasses.replace(base, task=task, total_steps=6_000_000, trim_range=True, actor_memory_dim=32,
                               privileged_critic=True, critic_hidden=(256, 256), critic_iterations=2)  # fmt: skip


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


__all__ = ["PRESETS", "SHACConfig", "dataclasses", "preset", "replace_nested"]
