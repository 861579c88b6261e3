"""The one atomic writer (stabletracker/atomic.py) that checkpoints, policies, eval outputs and
SB3's files go through."""

from pathlib import Path

import pytest

from stabletracker.atomic import write_atomic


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
