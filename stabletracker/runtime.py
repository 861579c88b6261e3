"""Process settings and checks at the door: what a command sets once before any work starts.

* :func:`configure_process` sets the torch thread count and flushes subnormal floats to zero.
  BPTT gradients decay through many steps into subnormal numbers, which x86 CPUs process
  10-100x slower (windows of 10-15 s instead of 0.6 s, docs/training.md): every command that
  trains calls it, so no library constructor changes process-wide state behind the caller's back.
* :func:`check_device` and :func:`check_output_dir` turn an unavailable or unknown device and an
  output folder that cannot be created or written into one-line errors before any work starts.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch

from stabletracker.errors import StableTrackerError


def configure_process(threads: int = 0, flush_denormal: bool = True) -> None:
    """``threads`` > 0: torch CPU threads; ``flush_denormal``: subnormal floats to zero (False: kept,
    torch's default, also when an earlier training in the same process flushed them)."""
    if threads < 0:
        raise StableTrackerError(f"--threads must be >= 0, got {threads}")
    if threads:
        torch.set_num_threads(threads)
    torch.set_flush_denormal(flush_denormal)


def check_device(name: str) -> torch.device:
    """``name`` as a torch device that exists on this machine, or a one-line error."""
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise StableTrackerError(f"unknown device '{name}' (use cpu, cuda or cuda:N)") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise StableTrackerError(f"--device {name}: CUDA is not available on this machine (use --device cpu)")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise StableTrackerError(f"--device {name}: only {torch.cuda.device_count()} CUDA device(s) here")
    elif device.type == "mps":
        if not torch.backends.mps.is_available():
            raise StableTrackerError(f"--device {name}: MPS is not available on this machine")
    elif device.type != "cpu":
        raise StableTrackerError(f"--device {name}: unsupported device type '{device.type}' (use cpu or cuda)")
    return device


def check_output_file(path: str | Path, flag: str, force: bool = False) -> Path:
    """Before any work: ``path``'s folder exists (or is created) and is writable, and ``path`` is
    not a folder, nor a file already there unless ``force`` (what a user owns is not overwritten
    without being asked); one-line errors naming the flag."""
    out = Path(path)
    if out.is_dir():
        raise StableTrackerError(f"{flag} {out} is a folder; give a file path")
    if out.exists() and not force:
        raise StableTrackerError(f"{flag} {out} exists; pass --force to replace it, or choose another path")
    check_output_dir(out.parent if str(out.parent) else ".", f"{flag} {out}: folder")
    return out


def check_results_dir(out: Path, result_name: str, force: bool, flag: str = "--out") -> None:
    """Before any work: ``out`` is a folder or new, and holds no ``result_name`` (at any depth)
    unless ``force`` (a user's results are not overwritten without being asked)."""
    if out.exists() and not out.is_dir():
        raise StableTrackerError(f"{flag} {out} exists and is not a folder")
    if out.is_dir() and not force and next(out.rglob(result_name), None) is not None:
        raise StableTrackerError(f"{flag} {out} already holds an evaluation ({result_name}); pass --force to "
                                 "replace it, or choose another folder")  # fmt: skip


def check_output_dir(path: str | Path, flag: str = "--out") -> Path:
    """Create ``path`` (with parents) and prove it writable, or a one-line error naming it."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise StableTrackerError(f"{flag} {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise StableTrackerError(f"{flag} {out}: cannot write there ({exc.strerror or exc})") from None
    return out
