"""The one atomic file writer: every checkpoint, policy, snapshot, eval output and SB3 file goes
through :func:`write_atomic`, so an interrupted write never leaves a truncated file."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def write_atomic(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """``write(tmp)`` writes the whole file at a temporary sibling of ``path`` (same suffix, so a
    writer that appends its extension when it is missing, like SB3's, leaves the name alone);
    the file is fsynced and renamed over ``path``: a crash mid-write leaves the old file intact.
    Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        with tmp.open("rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
