"""Atomic checkpoint writes and safe loads (``weights_only=True``: tensors and plain data only)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from stabletracker.atomic import write_atomic
from stabletracker.errors import StableTrackerError

FORMAT_VERSION = 1
# What each kind of file is, in a user's words: the kind-mismatch error says what was given and what
# was wanted (a training checkpoint.pt given where a policy.pt is wanted, or the other way round).
KIND_NAMES = {"policy": "policy file (policy.pt)", "training": "training checkpoint (checkpoint.pt)"}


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
        raise StableTrackerError(f"{path}: not a readable checkpoint ({describe_file(path, exc)})") from None
    if not isinstance(data, dict) or data.get("format_version") != FORMAT_VERSION:
        raise StableTrackerError(f"{path}: unknown checkpoint format (a PyTorch file this program did not write)")
    if expect_kind is not None and data.get("kind") != expect_kind:
        given = KIND_NAMES.get(data.get("kind"), f"'{data.get('kind')}' checkpoint")
        raise StableTrackerError(f"{path}: is a {given}; this needs a {KIND_NAMES.get(expect_kind, expect_kind)}")
    return data


def describe_file(path: Path, exc: Exception) -> str:
    """What a file torch could not load looks like, for the error: empty, an ONNX model (export's
    output given back as input), text, or some other bytes."""
    head = path.read_bytes()[:64]
    if not head:
        return "an empty file"
    if path.suffix.lower() == ".onnx":
        return "an ONNX model; give the policy.pt it was exported from"
    if head.startswith(b"PK"):  # torch's zip format: intact but refused, or damaged (e.g. truncated)
        if str(exc).startswith("Weights only load failed"):  # torch's words for what its safe load refused
            return "a PyTorch file holding objects other than tensors and plain data, which the safe load refuses"
        return f"a damaged PyTorch file: {type(exc).__name__}"
    if all(32 <= b < 127 or b in b"\t\r\n" for b in head):
        return "a text file, not a PyTorch file"
    return f"not a PyTorch file: {type(exc).__name__}"
