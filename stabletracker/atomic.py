"""The one atomic file writer: every checkpoint, policy, snapshot, eval output and SB3 file goes
through :func:`write_atomic`, so an interrupted write never leaves a truncated file;
:func:`write_folder_atomic` does the same for a whole folder (``stabletracker ship``)."""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

_UMASK_LOCK = threading.Lock()
PROC_STATUS = "/proc/self/status"  # Linux >= 4.7 has an "Umask:" line


def current_umask() -> int:
    """The process's umask, unchanged. Linux reports it in /proc/self/status; elsewhere it can only
    be read by setting it (``os.umask`` is process-global), so it is set and restored at once, under
    a lock against our own threads doing the same."""
    try:
        with open(PROC_STATUS) as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        umask = os.umask(0o077)
        os.umask(umask)
    return umask


def default_mode(directory: bool = False) -> int:
    """The mode a plain ``open()`` (``mkdir()`` for a folder) would give under the current umask:
    ``tempfile`` creates 0600 files and 0700 folders, which would hide a shipped policy from the
    rest of its group."""
    return (0o777 if directory else 0o666) & ~current_umask()


def write_atomic(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """``write(tmp)`` writes the whole file at a temporary sibling of ``path`` (same suffix, so a
    writer that appends its extension when it is missing, like SB3's, leaves the name alone);
    the file gets the umask's mode (as ``open()`` would give), is fsynced and renamed over
    ``path``: a crash mid-write leaves the old file intact. Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.chmod(tmp, default_mode())  # after the write: a writer may have replaced the file
        with tmp.open("rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_folder_atomic(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """``write(tmp)`` fills a new folder beside ``path`` (``NAME.tmp-XXXX``), which then replaces
    ``path`` whole: nothing of the old folder stays in the new one, and a failed ``write`` leaves
    the old folder untouched. The swap is two renames (the old folder to ``NAME.old-XXXX``, the new
    one to ``path``), then the old one is deleted; a crash between them leaves both folders whole
    beside ``path``, never a half-written one at it. Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f"{path.name}.tmp-"))
    old = None
    try:
        os.chmod(tmp, default_mode(directory=True))
        write(tmp)
        if path.exists():
            old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f"{path.name}.old-"))
            os.replace(path, old)  # onto the empty placeholder folder: rename(2) allows that
        os.replace(tmp, path)
    except BaseException:
        if old is not None and not path.exists():
            os.replace(old, path)  # the swap failed halfway: the old folder goes back
        for leftover in (tmp, old):
            if leftover is not None:
                shutil.rmtree(leftover, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old)
    return path
