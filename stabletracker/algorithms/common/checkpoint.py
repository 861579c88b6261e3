"""Atomic checkpoint writes and safe loads (``weights_only=True``: tensors and plain data only)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from stabletracker.atomic import write_atomic
from stabletracker.errors import StableTrackerError

FORMAT_VERSION = 1


def save_atomic(obj: dict[str, Any], path: str | Path) -> None:
    """torch.save ``obj`` (with the format version) to ``path`` atomically."""
    write_atomic(path, lambda tmp: torch.save({"format_version": FORMAT_VERSION, **obj}, tmp))


def copy_atomic(src: str | Path, dst: str | Path) -> Path:
    """Copy the file ``src`` to ``dst`` atomically."""
    data = Path(src).read_bytes()
    return write_atomic(dst, lambda tmp: tmp.write_bytes(data))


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
