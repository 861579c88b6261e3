"""A trained actor as an evaluation policy, and its small shippable file (actor + normaliser)."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from stabletracker.algorithms.common.checkpoint import load_checkpoint, save_atomic
from stabletracker.algorithms.common.networks import GaussianActor, make_actor
from stabletracker.config import from_dict, to_dict
from stabletracker.dynamics import Airframe
from stabletracker.errors import ConfigError, StableTrackerError
from stabletracker.task import ACT_DIM, TaskConfig, TaskState, TrackingTask


class ClippedMeanActor(GaussianActor):
    """Deterministic action = the Gaussian mean clipped to [-1, 1] instead of squashed by tanh:
    what an unsquashed Gaussian policy (SB3's PPO) executes. Same weights layout as its parent."""

    def squash(self, mu: Tensor) -> Tensor:
        return mu.clamp(-1.0, 1.0)


SQUASH_ACTORS: dict[str, type[GaussianActor]] = {"tanh": GaussianActor, "clip": ClippedMeanActor}


def save_policy(
    path: str | Path,
    actor: GaussianActor,
    algo: str,
    hidden: tuple[int, ...],
    layer_norm: bool,
    task_cfg: TaskConfig,
    meta: dict[str, Any] | None = None,
    squash: str = "tanh",
) -> None:
    """Write the deterministic policy: actor weights, normaliser, and what it was trained on.
    ``squash`` names the output map (a key of :data:`SQUASH_ACTORS`)."""
    save_atomic(
        {
            "kind": "policy",
            "algo": algo,
            "hidden": list(hidden),
            "layer_norm": layer_norm,
            "obs_dim": task_cfg.obs_dim,
            "act_dim": ACT_DIM,
            "squash": squash,
            **({"memory_dim": actor.memory_dim} if actor.memory_dim else {}),  # a GRU actor's hidden size
            "state_dict": {k: v.detach().cpu() for k, v in actor.state_dict().items()},
            **({"trim": trim_record(actor)} if actor.trim_shift_m.numel() else {}),
            "task": to_dict(task_cfg),
            # The vehicle itself, not only its name: a later edit of the airframe file must not
            # make this policy silently "match" a different vehicle (check_airframe).
            "airframe": Airframe.builtin(task_cfg.airframe).record(),
            "meta": meta or {},
        },
        path,
    )


def trim_record(actor: GaussianActor) -> dict[str, list[float]]:
    """The actor's vertical trim as a policy file stores it (evaluation/trim.py)."""
    fade = actor.trim_fade_mps.tolist()
    return {"distance_m": actor.trim_distance_m.tolist(), "shift_m": actor.trim_shift_m.tolist(),
            "fade_mps": fade or None,
            **({"range_m": actor.trim_range_m.tolist()} if actor.trim_range_m.numel() else {})}  # fmt: skip


def check_airframe(path: str | Path, data: dict[str, Any], allow_change: bool = False, stacklevel: int = 2) -> bool:
    """Compare the airframe a policy file was trained on with what its name resolves to now.
    Returns True when they are the same vehicle, False for files without the record (written
    by versions without it: nothing to compare). A different vehicle is a ConfigError naming the
    changed parameters, or with ``allow_change`` a warning (and False), attributed ``stacklevel``
    frames up (2: this function's caller)."""
    stored = data.get("airframe")
    if not stored:
        return False
    name = (data.get("task") or {}).get("airframe", stored["name"])  # the built-in name or YAML path
    try:
        now = Airframe.builtin(name)
    except ConfigError as exc:
        raise ConfigError(f"{path}: trained on airframe '{name}', which does not resolve here ({exc})") from None
    changed = now.changes_since(stored)
    if changed is None:
        return True
    msg = f"{path}: airframe '{name}' has changed since this policy was trained ({changed})"
    if not allow_change:
        raise ConfigError(msg + "; restore it, or pass allow_airframe_change to fly it on the new one")
    warnings.warn(msg + "; flying it on the new one as asked", stacklevel=stacklevel)
    return False


def policy_file(path: str | Path) -> Path:
    """The file a policy path names: a run folder's policy.pt, else the path itself (the one rule
    of eval, export, fly and ship)."""
    path = Path(path)
    if path.is_dir():
        path = path / "policy.pt"
        if not path.is_file():
            raise StableTrackerError(f"policy file not found: {path} (a run folder holds one once a training has run)")
    return path


def actor_from_policy_file(data: dict[str, Any]) -> GaussianActor:
    squash = data.get("squash", "tanh")  # files written before the key existed are tanh
    if squash not in SQUASH_ACTORS:
        raise StableTrackerError(f"unknown policy output '{squash}' (known: {', '.join(SQUASH_ACTORS)})")
    memory_dim = data.get("memory_dim", 0)  # files without the key: memoryless
    if memory_dim and squash != "tanh":
        raise StableTrackerError(f"a recurrent policy has a tanh output, this file says '{squash}'")
    try:
        shape = (data["obs_dim"], data["act_dim"], tuple(data["hidden"]))
        actor = (SQUASH_ACTORS[squash](*shape, layer_norm=data["layer_norm"]) if squash != "tanh"
                 else make_actor(*shape, int(memory_dim), layer_norm=data["layer_norm"]))  # fmt: skip
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:  # a hand-made or foreign dict
        raise StableTrackerError(f"policy file lacks or has a malformed network field ({exc!r})") from None
    try:
        actor.load_state_dict(data["state_dict"])
    except (RuntimeError, KeyError) as exc:
        raise StableTrackerError(
            f"policy weights do not match the network: {str(exc).splitlines()[0]}"
        ) from None
    trim = data.get("trim")
    if trim:
        try:
            actor.set_trim(list(trim["distance_m"]), list(trim["shift_m"]), trim.get("fade_mps"), trim.get("range_m"))
        except (KeyError, TypeError) as exc:
            raise StableTrackerError(f"policy trim is malformed ({exc!r}): need lists distance_m, shift_m") from None
    actor.eval()
    return actor


# CPU GEMM kernels pick a different code path (and summation order) for batches of fewer than
# 16 rows, so a run evaluated alone would differ from the same run in a batch by float round-off
# (measured: 1e-6 m after 5 s) and then chaotically; small batches are padded to 16 rows. (The
# evaluator also pads a learned policy's batch to whole blocks of 32 runs, `batch_block`, for the
# elementwise kernels; with that, one GEMM call on 32, 64 or 96 rows gave bit-identical rows,
# measured, tests/evaluation/test_rollout.py.)
BATCH_INVARIANT_ROWS = 16

# The task keys that define what an actor observes, with the paper's values (files that predate them).
OBSERVATION_KEYS = {"obs_distance": False, "obs_attitude": "world", "obs_history_steps": 0}


class LearnedPolicy:
    """Evaluation wrapper: the deterministic (mean) action of a trained actor.

    ``obs_keys`` say which observation the actor takes (the paper's 16 numbers, or 18 with the
    desired distance; the attitude in the world or the heading frame); the evaluator builds its
    task to match.
    """

    def __init__(self, actor: GaussianActor, name: str, task: dict[str, Any] | None = None) -> None:
        self.actor = actor
        self.name = name
        self.task = task or {}
        # Files of older versions lack the keys: the paper's observation.
        self.obs_keys = {k: self.task.get(k, d) for k, d in OBSERVATION_KEYS.items()}
        # True when the file's stored airframe matched what its name resolves to at load time.
        self.same_airframe = False
        self.memory: Tensor | None = None  # a recurrent actor's hidden state, one row per run (reset)

    # The evaluator pads the batch to whole blocks of this many runs (evaluation/rollout.py): a
    # multiple of every CPU vector width in floats (8 AVX2, 16 AVX-512), so results do not
    # depend on the batch.
    batch_block = 32

    @classmethod
    def load(cls, path: str | Path, allow_airframe_change: bool = False) -> LearnedPolicy:
        """A policy.pt, a training checkpoint.pt (its policy part) or a run folder (its policy.pt).
        ``allow_airframe_change``: warn instead of refusing when the airframe the policy was
        trained on has changed since (:func:`check_airframe`)."""
        path = policy_file(path)
        data = load_checkpoint(path)
        if data.get("kind") == "training":  # a run folder's full checkpoint: use its policy part
            data = data.get("policy") or {}
        if data.get("kind") != "policy":
            raise StableTrackerError(f"{path}: holds no policy (need a policy.pt, checkpoint.pt or run folder)")
        task = data.get("task") or {}
        obs_dim = from_dict(TaskConfig, {k: task.get(k, d) for k, d in OBSERVATION_KEYS.items()}).obs_dim
        if data.get("obs_dim") != obs_dim or data.get("act_dim") != ACT_DIM:
            raise StableTrackerError(
                f"{path}: trained for obs/act dims {data.get('obs_dim')}/"
                f"{data.get('act_dim')}, its task gives {obs_dim}/{ACT_DIM}"
            )
        same_airframe = check_airframe(path, data, allow_airframe_change, stacklevel=3)  # the caller of load
        policy = cls(actor_from_policy_file(data), f"{data.get('algo', 'policy')}:{Path(path).stem}", data.get("task"))
        policy.same_airframe = same_airframe
        return policy

    def reset(self, task: TrackingTask, state: TaskState) -> None:  # noqa: ARG002
        """Begin every run afresh: a recurrent actor's memory back to its start (zeros)."""
        n = max(state.prev_action.shape[0], BATCH_INVARIANT_ROWS)  # the padded rows carry memory too
        self.memory = self.actor.initial_memory(n).to(state.prev_action.device)

    @torch.no_grad()
    def act(self, task: TrackingTask, state: TaskState, obs: Tensor) -> Tensor:  # noqa: ARG002
        x = obs.to(torch.float32)
        n = x.shape[0]
        if n < BATCH_INVARIANT_ROWS:  # see the constant: pad with zero rows, keep the real ones
            x = torch.cat((x, x.new_zeros(BATCH_INVARIANT_ROWS - n, x.shape[1])))
        if not self.actor.memory_dim:
            return self.actor(x)[:n].to(obs.dtype)
        if self.memory is None or self.memory.shape[0] != x.shape[0]:
            raise StableTrackerError("a recurrent policy acts only after reset() for this batch")
        action, self.memory = self.actor.act(x, self.memory)
        return action[:n].to(obs.dtype)
