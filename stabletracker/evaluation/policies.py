"""Policies by name for evaluation: the built-in baselines or trained checkpoints of any algorithm.

A trained policy file carries the task configuration it was trained on. The physics that the
policy's commands act on (airframe, simulator timing) and the camera that defines its image errors
must be the evaluation's: :func:`task_config_for` takes them from the first checkpoint and refuses
a checkpoint trained on different ones, so a comparison is never silently unfair.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from stabletracker.config import from_dict
from stabletracker.errors import ConfigError, StableTrackerError
from stabletracker.evaluation.rollout import Policy
from stabletracker.task import TaskConfig

BUILTIN_POLICIES = ("follower", "planner")
# Parts of the training task a policy's behaviour depends on; the rest (paths, starts, reward,
# noise) describes training conditions, not the system.
_SYSTEM_KEYS = ("airframe", "sim", "camera")


def load_policy(name: str, allow_airframe_change: bool = False) -> Policy:
    """A built-in baseline by name, or a trained checkpoint (policy.pt, checkpoint.pt, run folder).
    A checkpoint whose airframe changed since training is refused unless ``allow_airframe_change``."""
    from stabletracker.baselines.follower import FollowerPolicy

    if name == "follower":
        return FollowerPolicy()
    if name == "planner" or name.startswith("planner:"):
        return _planner(name)
    path = Path(name)
    if path.exists() or name.endswith(".pt"):
        from stabletracker.algorithms.common.policy import LearnedPolicy, policy_file

        if not policy_file(path).is_file():
            raise StableTrackerError(f"policy file not found: {path}")
        return LearnedPolicy.load(path, allow_airframe_change)
    raise StableTrackerError(
        f"unknown policy '{name}' (built-in: {', '.join(BUILTIN_POLICIES)}, planner:key=value,..., "
        "or a checkpoint path)"
    )


def _planner(name: str) -> Policy:
    """``planner`` or ``planner:key=value,key=value`` (PlannerConfig fields, dotted for nested ones),
    e.g. ``planner:height_offset_m=0`` for the planner that flies level with the target."""
    from stabletracker.baselines.planner import PlannerConfig, PlannerPolicy
    from stabletracker.config import apply_overrides, replace_nested

    items = [i for i in name.partition(":")[2].split(",") if i]
    if not items:
        return PlannerPolicy()
    cfg = replace_nested(PlannerConfig(), apply_overrides({}, items))
    policy = PlannerPolicy(cfg)
    # An instance name (the label) that says what differs, e.g. planner_height_offset_m0.
    policy.name = "planner_" + "_".join(i.replace("=", "").replace(".", "_") for i in items)
    return policy


def labels_for(names: list[str], policies: list[Policy]) -> list[str]:
    """Short unique labels: "follower", "planner", or the algorithm ("shac", "ppo", "sac"),
    suffixed with the checkpoint's folder when two policies share one."""
    base = [getattr(p, "name", n).split(":")[0] for n, p in zip(names, policies, strict=True)]
    out = []
    for i, (label, name) in enumerate(zip(base, names, strict=True)):
        if base.count(label) > 1:
            path = Path(name)
            folder = path.name if path.is_dir() else path.parent.name
            label = f"{label}_{folder or i}"
        out.append(label)
    if len(set(out)) != len(out):
        out = [f"{label}_{i}" for i, label in enumerate(out)]
    return out


def _differing_key(a: Any, b: Any, prefix: str) -> str | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            found = _differing_key(a.get(key), b.get(key), f"{prefix}.{key}")
            if found:
                return found
        return None
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return None if float(a) == float(b) else prefix
    return None if a == b else prefix


def task_config_for(names: list[str], policies: list[Policy], base: TaskConfig | None = None) -> TaskConfig:
    """The evaluation task: ``base`` (default TaskConfig) with the airframe, simulator and camera of
    the first trained policy; every other trained policy must have been trained on the same."""
    from stabletracker.config import to_dict

    cfg = base or TaskConfig()
    ref: tuple[str, dict] | None = None
    for name, policy in zip(names, policies, strict=True):
        trained = getattr(policy, "task", None)
        if not trained:
            continue
        system = {k: trained[k] for k in _SYSTEM_KEYS if k in trained}
        if ref is None:
            ref = (name, system)
            merged = {**to_dict(cfg), **system}
            try:
                cfg = from_dict(TaskConfig, merged)
            except StableTrackerError as exc:
                raise ConfigError(f"{name}: its training task configuration is not valid here ({exc})") from None
            continue
        key = _differing_key(ref[1], system, "task")
        if key:
            raise ConfigError(
                f"{name} was trained with a different {key} than {ref[0]}; evaluate them separately"
            )
    return dataclasses.replace(cfg)
