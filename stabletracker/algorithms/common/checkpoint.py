"""Atomic checkpoint writes and safe loads (``weights_only=True``: tensors and plain data only)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import torch

from stabletracker.errors import StableTrackerError

FORMAT_VERSION = 1


def _write_atomic(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """``write`` into a temporary file in ``path``'s folder, fsync, then rename over ``path``: a
    crash mid-write leaves the old file intact, never a truncated one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_atomic(obj: dict[str, Any], path: str | Path) -> None:
    """torch.save ``obj`` (with the format version) to ``path`` atomically."""
    _write_atomic(path, lambda f: torch.save({"format_version": FORMAT_VERSION, **obj}, f))


def copy_atomic(src: str | Path, dst: str | Path) -> Path:
    """Copy the file ``src`` to ``dst`` atomically."""
    data = Path(src).read_bytes()
    return _write_atomic(dst, lambda f: f.write(data))


def snapshot_policy(run_dir: str | Path, global_steps: int) -> Path:
    """Copy the run's current ``policy.pt`` to ``snapshots/policy_<steps>.pt``, so that a policy
    from any point of training can be evaluated and chosen later (``stabletracker select``)."""
    run = Path(run_dir)
    return copy_atomic(run / "policy.pt", run / "snapshots" / f"policy_{global_steps:010d}.pt")


def load_checkpoint(path: str | Path, expect_kind: str | None = None) -> dict[str, Any]:
    """Load a checkpoint safely; any problem is one StableTrackerError line naming the file."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.is_file():
        raise StableTrackerError(f"checkpoint not found: {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt, truncated, or not a torch file
        raise StableTrackerError(f"{path}: not a readable checkpoint ({type(exc).__name__})") from None
    if not isinstance(data, dict) or data.get("format_version") != FORMAT_VERSION:
        raise StableTrackerError(f"{path}: unknown checkpoint format")
    if expect_kind is not None and data.get("kind") != expect_kind:
        raise StableTrackerError(f"{path}: is a '{data.get('kind')}' checkpoint, expected '{expect_kind}'")
    return data
