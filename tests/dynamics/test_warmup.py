"""The compile warm-up (dynamics/warmup.py): when it starts a child, how, and what the child builds."""

from __future__ import annotations

import getpass
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from stabletracker.dynamics import Quadrotor, warmup


class _FakePopen:
    calls: list[tuple[list[str], dict]] = []

    def __init__(self, args, **kwargs):
        _FakePopen.calls.append((list(args), kwargs))


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    """No child started yet in this process, empty caches, a recording Popen."""
    monkeypatch.setattr(warmup, "_started", None)
    monkeypatch.delenv(warmup.ENV_SWITCH, raising=False)
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path / "inductor"))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(subprocess, "Popen", _FakePopen)
    _FakePopen.calls = []
    return tmp_path


def _build_caches(root: Path) -> None:
    headers = root / "tmp" / f"torchinductor_{getpass.getuser()}"
    (headers / "precompiled_headers").mkdir(parents=True)
    (headers / "precompiled_headers" / "abc.h.gch").write_bytes(b"")
    (root / "inductor" / "fxgraph").mkdir(parents=True)
    (root / "inductor" / "fxgraph" / "entry").write_bytes(b"")


def test_starts_one_detached_child_per_process(fresh):
    first = warmup.start_compile_warmup()
    assert isinstance(first, _FakePopen)
    assert warmup.start_compile_warmup() is first  # the second call starts nothing
    assert len(_FakePopen.calls) == 1
    args, kw = _FakePopen.calls[0]
    assert args[0] == sys.executable and args[1] == "-c" and "warm_caches()" in args[2]
    # Its own session (a Ctrl-C for the training does not cut a cache file short), no output.
    assert kw["start_new_session"] is True
    assert kw["stdin"] == kw["stdout"] == kw["stderr"] == subprocess.DEVNULL
    # The child imports the same package the caller runs.
    assert kw["env"]["PYTHONPATH"].split(os.pathsep)[0] == str(Path(warmup.__file__).resolve().parents[2])


def test_switched_off_or_built_caches_start_nothing(fresh, monkeypatch):
    monkeypatch.setenv(warmup.ENV_SWITCH, "0")
    assert warmup.start_compile_warmup() is None
    monkeypatch.setenv(warmup.ENV_SWITCH, "1")
    _build_caches(fresh)
    assert warmup.start_compile_warmup() is None
    assert _FakePopen.calls == []


def test_caches_built_needs_both_the_header_and_graphs(fresh):
    assert not warmup.caches_built()
    _build_caches(fresh)
    assert warmup.caches_built()
    (fresh / "inductor" / "fxgraph" / "entry").unlink()
    assert not warmup.caches_built()  # a fresh TORCHINDUCTOR_CACHE_DIR still needs the probes


def test_no_process_to_spare_is_not_an_error(fresh, monkeypatch):
    def refuse(*args, **kwargs):
        raise OSError("fork: resource temporarily unavailable")

    monkeypatch.setattr(subprocess, "Popen", refuse)
    assert warmup.start_compile_warmup() is None


def test_compiling_the_dynamics_starts_the_warmup(monkeypatch):
    started = []
    monkeypatch.setattr("stabletracker.dynamics.quadrotor.start_compile_warmup", lambda: started.append(1))
    Quadrotor().compile("substep")
    assert started == [1]


@pytest.mark.slow
def test_the_child_builds_what_a_first_compilation_needs(tmp_path):
    """The real child on empty caches leaves a precompiled header and compiled graphs, so a
    training started after it finds :func:`caches_built` true."""
    (tmp_path / "tmp").mkdir()
    env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": str(tmp_path / "inductor"), "TMPDIR": str(tmp_path / "tmp")}
    code = "from stabletracker.dynamics.warmup import warm_caches, caches_built; warm_caches(); print(caches_built())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "True"
