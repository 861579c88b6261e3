"""The one atomic writer (stabletracker/atomic.py) that checkpoints, policies, eval outputs and
SB3's files go through."""

import os
import stat
from pathlib import Path

import pytest

from stabletracker import atomic
from stabletracker.atomic import current_umask, default_mode, write_atomic


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "model.zip"
    path.write_bytes(b"old")

    def broken(p: Path) -> None:
        p.write_bytes(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        write_atomic(path, broken)
    assert path.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [path]


def test_the_temporary_keeps_the_suffix_and_the_folder_is_created(tmp_path: Path) -> None:
    seen = []

    def write(p: Path) -> None:  # SB3 appends ".zip" to names without it: the suffix must stay
        seen.append(p)
        p.write_bytes(b"new")

    path = tmp_path / "sub" / "model.zip"
    assert write_atomic(path, write) == path and path.read_bytes() == b"new"
    assert seen[0].suffix == ".zip" and seen[0].parent == path.parent and not seen[0].exists()
    assert sorted(path.parent.iterdir()) == [path]


@pytest.fixture
def umask_027():
    old = os.umask(0o027)
    yield 0o027
    os.umask(old)


def test_written_files_get_the_mode_open_would_give(tmp_path: Path, umask_027: int) -> None:
    """mkstemp makes 0600 files: a policy written through it would be unreadable to the group."""
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    path = write_atomic(tmp_path / "policy.json", lambda p: p.write_text("{}"))
    assert stat.S_IMODE(path.stat().st_mode) == stat.S_IMODE(plain.stat().st_mode) == 0o640

    def recreate(p: Path) -> None:  # a writer that deletes and recreates its file (as some savers do)
        p.unlink()
        p.write_bytes(b"new")

    assert stat.S_IMODE(write_atomic(tmp_path / "model.zip", recreate).stat().st_mode) == 0o640


def test_checkpoints_go_through_the_same_writer(tmp_path: Path, umask_027: int) -> None:
    from stabletracker.algorithms.common.checkpoint import copy_atomic, save_atomic

    save_atomic({"kind": "policy"}, tmp_path / "policy.pt")
    copy_atomic(tmp_path / "policy.pt", tmp_path / "copy.pt")
    for name in ("policy.pt", "copy.pt"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o640, name


def test_the_umask_is_read_without_changing_it(monkeypatch, umask_027: int) -> None:
    assert current_umask() == 0o027 and default_mode() == 0o640 and default_mode(directory=True) == 0o750
    monkeypatch.setattr(atomic, "PROC_STATUS", "/nonexistent/status")  # not Linux: set and restore
    assert current_umask() == 0o027 and os.umask(0o027) == 0o027


def test_a_folder_swap_that_fails_halfway_puts_the_old_folder_back(tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "shipped"
    out.mkdir()
    (out / "policy.pt").write_bytes(b"old")
    replace, calls = os.replace, []

    def second_rename_fails(src, dst) -> None:
        calls.append(dst)
        if len(calls) == 2:  # the old folder is aside, the new one cannot move in
            raise OSError("device busy")
        replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", second_rename_fails)
    with pytest.raises(OSError, match="busy"):
        atomic.write_folder_atomic(out, lambda folder: (folder / "policy.pt").write_bytes(b"new"))
    assert (out / "policy.pt").read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [out]
