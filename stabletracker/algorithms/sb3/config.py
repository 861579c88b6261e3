"""PPO and SAC (Stable-Baselines3) hyperparameters: one frozen dataclass each, presets quick/paper/tiny.

Both baselines see SHAC's earlier quick task (``task/presets.quick_task_d3``: the paper's 16-number
observation at d = 3 m, 256 agents in 32 scenes, targets re-drawn every 1000 control steps) and
its 6 M agent-step budget; SHAC's own quick preset has since become distance-conditioned. The
networks are the paper's 3 x 512 ELU MLPs for the actor and for the value / Q networks, without
SHAC's LayerNorm: SB3's ``MlpPolicy`` has no LayerNorm option (a custom policy class would make
the baselines no longer "SB3 as shipped"). Observations are always normalised by SB3's
``VecNormalize`` (running mean/std, clip 10, eps 1e-8: the formula of our ``RunningNorm``, so the
exported policy file carries it exactly). Settings follow the published drone set-ups (docs/sources.md, PPO and SAC).

Steps are agent-steps (SB3's ``num_timesteps``: one vector step of N agents counts N).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from stabletracker.algorithms.shac.config import preset as shac_preset
from stabletracker.config import replace_nested  # noqa: F401 - re-exported
from stabletracker.errors import ConfigError
from stabletracker.task import TaskConfig
from stabletracker.task.presets import quick_task_d3


@dataclass(frozen=True)
class PPOConfig:
    """Proximal Policy Optimisation (SB3 ``PPO``) on the tracking task."""

    task: TaskConfig = field(default_factory=TaskConfig)
    total_steps: int = 100_000_000  # agent-steps; SB3 overshoots by < one rollout
    hidden: tuple[int, ...] = (512, 512, 512)  # paper: 3 x 512 for every method, pi and vf alike
    learning_rate: float = 3e-4  # published drone PPO: 2e-4..3e-4; Adam's usual safe value
    n_steps: int = 100  # per agent per rollout: 256 x 100 = 25,600 samples, the published batch
    batch_size: int = 6400  # minibatch: 4 per rollout, big enough for a smooth gradient
    n_epochs: int = 5  # published 5-10; 5 keeps the CPU update time near the rollout time
    gamma: float = 0.99  # 100-step (3 s) horizon, as SHAC
    gae_lambda: float = 0.95  # published value; the usual bias/variance trade-off
    clip_range: float = 0.2  # published value
    ent_coef: float = 0.0  # continuous control: exploration comes from the learned std
    vf_coef: float = 0.5  # SB3 default; pi and vf do not share layers, so it only scales vf's rate
    max_grad_norm: float = 0.5  # SB3 / published default
    init_std: float = 0.3  # exploration std (SB3's 1.0 would saturate the clipped CTBR commands)
    hover_init: bool = True  # mean starts at the hover command, as SHAC's actor (same head start)
    normalize_reward: bool = True  # SB3's return scaling: the paper's rewards are ~0.1 per step
    log_every_steps: int = 25_600  # scalars to metrics.csv / TensorBoard at most this often
    test_every_steps: int = 500_000  # test-mode evaluation on held-out paths, as SHAC
    test_steps: int = 300
    checkpoint_every_steps: int = 1_000_000

    def __post_init__(self) -> None:
        _check_common(self)
        rollout = self.n_steps * self.task.num_agents
        if self.n_steps < 1 or self.n_epochs < 1 or self.batch_size < 2:
            raise ConfigError("need n_steps >= 1, n_epochs >= 1 and batch_size >= 2")
        if rollout % self.batch_size != 0:
            raise ConfigError(f"batch_size {self.batch_size} must divide the rollout "
                              f"n_steps x agents = {rollout}")
        if not (0 < self.gae_lambda <= 1 and self.clip_range > 0 and self.init_std > 0):
            raise ConfigError("need 0 < gae_lambda <= 1, clip_range > 0 and init_std > 0")

    @property
    def rollout_steps(self) -> int:
        """Agent-steps per PPO iteration (the batch one update uses)."""
        return self.n_steps * self.task.num_agents


@dataclass(frozen=True)
class SACConfig:
    """Soft Actor-Critic (SB3 ``SAC``, twin Q networks, learned temperature) on the tracking task."""

    task: TaskConfig = field(default_factory=TaskConfig)
    total_steps: int = 100_000_000  # agent-steps
    hidden: tuple[int, ...] = (512, 512, 512)  # paper: 3 x 512 for pi and both Q networks
    learning_rate: float = 3e-4  # published 3e-4..1e-3; the low end for 512-wide nets
    buffer_size: int = 1_000_000  # published value: the last ~3900 vector steps (~2 min of flight)
    learning_starts: int = 25_600  # 100 vector steps of uniform random actions (SB3 warm-up)
    batch_size: int = 2048  # published 256-4096; large so one update per vector step sees enough
    tau: float = 0.005  # published Polyak rate
    gamma: float = 0.99  # as PPO and SHAC
    # One gradient update per vector step of N=256 agents: 1/256 updates per agent-step, and with
    # batch 2048 every transition is sampled ~2048/256 = 8 times on average (massively parallel
    # SAC/TD3 use 4-32); a standard 1-env SAC's ratio of 256 would cost 32x more CPU time.
    train_freq: int = 1  # vector steps between updates
    gradient_steps: int = 1  # updates each time
    ent_coef_init: float = 0.01  # learned temperature, started small: rewards are ~0.1 per step
    target_entropy: float = -4.0  # SB3's default -dim(A)
    hover_init: bool = True  # the mean head starts at atanh(hover), as SHAC's actor
    normalize_reward: bool = False  # SAC's temperature is tuned against the raw reward scale
    log_every_steps: int = 25_600
    test_every_steps: int = 500_000
    test_steps: int = 300
    checkpoint_every_steps: int = 1_000_000

    def __post_init__(self) -> None:
        _check_common(self)
        if self.batch_size < 1 or self.buffer_size < self.batch_size or self.learning_starts < 0:
            raise ConfigError("need batch_size >= 1, buffer_size >= batch_size, learning_starts >= 0")
        if self.train_freq < 1 or self.gradient_steps < 1:
            raise ConfigError("need train_freq >= 1 and gradient_steps >= 1")
        if not (0 < self.tau <= 1 and self.ent_coef_init > 0):
            raise ConfigError("need 0 < tau <= 1 and ent_coef_init > 0")

    @property
    def updates_per_agent_step(self) -> float:
        return self.gradient_steps / (self.train_freq * self.task.num_agents)

    @property
    def replay_ratio(self) -> float:
        """Average number of times a stored transition is sampled for an update."""
        return self.batch_size * self.updates_per_agent_step


def _check_common(cfg: PPOConfig | SACConfig) -> None:
    if cfg.total_steps < 1 or not cfg.hidden or min(cfg.hidden) < 1:
        raise ConfigError("need total_steps >= 1 and a non-empty hidden tuple of positive widths")
    if not (0 < cfg.gamma <= 1 and cfg.learning_rate > 0):
        raise ConfigError("need 0 < gamma <= 1 and learning_rate > 0")
    if min(cfg.log_every_steps, cfg.test_every_steps, cfg.checkpoint_every_steps, cfg.test_steps) < 1:
        raise ConfigError("log/test/checkpoint intervals and test_steps must be >= 1")


CONFIGS: dict[str, type[PPOConfig] | type[SACConfig]] = {"ppo": PPOConfig, "sac": SACConfig}


def _quick(algo: str) -> PPOConfig | SACConfig:
    # SHAC's earlier quick task (the paper's observation at d = 3 m, 256 agents in 32 scenes,
    # re-draw every 1000 steps) and its budget of 6 M agent-steps, so the shipped PPO and SAC
    # policies stay reproducible by their recorded commands; SHAC's quick preset has since moved
    # to the distance-conditioned task (docs/training.md).
    task = quick_task_d3()
    steps = 6_000_000
    if algo == "sac":
        # CPU budget: on one core a batch-2048 update of three 3 x 512 nets takes ~0.4 s, i.e.
        # 6 M agent-steps in ~2.6 h (measured 640 agent-steps/s); batch 512 runs at ~2.3e3/s
        # (~45 min) and still samples each transition ~2 times.
        return SACConfig(task=task, total_steps=steps, batch_size=512)
    return CONFIGS[algo](task=task, total_steps=steps)


def _paper(algo: str) -> PPOConfig | SACConfig:
    # SHAC's paper-scale task (re-draw every 3 M agent-steps) and 1e8 agent-steps.
    sp = shac_preset("paper")
    return CONFIGS[algo](task=sp.task, total_steps=sp.total_steps)


def _tiny(algo: str) -> PPOConfig | SACConfig:
    # Tests and smoke runs: 4 agents, small nets, a few hundred agent-steps.
    task = TaskConfig(num_scenes=2, agents_per_scene=2, episode_steps=100)
    common: dict[str, Any] = dict(task=task, total_steps=128, hidden=(32, 32), log_every_steps=32,
                                  test_every_steps=64, test_steps=10, checkpoint_every_steps=64)
    if algo == "ppo":
        return PPOConfig(**common, n_steps=8, batch_size=16, n_epochs=2)
    return SACConfig(**common, buffer_size=1000, learning_starts=16, batch_size=32)


PRESETS = {"quick": _quick, "paper": _paper, "tiny": _tiny}


def preset(algo: str, name: str) -> PPOConfig | SACConfig:
    if algo not in CONFIGS:
        raise ConfigError(f"unknown SB3 algorithm '{algo}' (choose from {', '.join(CONFIGS)})")
    if name not in PRESETS:
        raise ConfigError(f"unknown preset '{name}' (choose from {', '.join(PRESETS)})")
    return PRESETS[name](algo)
