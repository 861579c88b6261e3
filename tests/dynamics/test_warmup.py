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


def test_the_callers_own_pythonpath_is_kept_after_the_package(fresh, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", "/opt/mine")
    warmup.start_compile_warmup()
    root = str(Path(warmup.__file__).resolve().parents[2])
    assert _FakePopen.calls[0][1]["env"]["PYTHONPATH"] == root + os.pathsep + "/opt/mine"


def test_an_unreadable_cache_layout_counts_as_not_built(fresh, monkeypatch):
    _build_caches(fresh)

    def broken():
        raise RuntimeError("another torch")

    monkeypatch.setattr("torch._inductor.runtime.cache_dir_utils.default_cache_dir", broken)
    assert not warmup.caches_built()


class _FakeIsa:
    def __init__(self, name: str, barrier, probed: list[str], timeout_s: float):
        self.name, self.barrier, self.probed, self.timeout_s = name, barrier, probed, timeout_s

    def __str__(self) -> str:
        return self.name

    def __bool__(self) -> bool:
        self.barrier.wait(timeout=self.timeout_s)  # passes only when every candidate is probed at once
        self.probed.append(self.name)
        return True


def _fake_child(monkeypatch, supported: list[str], cpu_flags: list[str], n_parallel: int, timeout_s: float = 5.0):
    import threading

    import torch
    from torch._inductor import cpu_vec_isa

    probed, niced, compiled = [], [], []
    monkeypatch.setattr(torch, "set_num_threads", lambda n: niced.append(("threads", n)))
    barrier = threading.Barrier(n_parallel)
    isas = [_FakeIsa(n, barrier, probed, timeout_s) for n in supported]
    monkeypatch.setattr(cpu_vec_isa, "supported_vec_isa_list", isas)
    monkeypatch.setattr(cpu_vec_isa, "x86_isa_checker", lambda: cpu_flags)
    monkeypatch.setattr(os, "nice", niced.append)

    def fake_compile(fn, **kwargs):
        def run(x):
            compiled.append((kwargs, fn(x)))

        return run

    monkeypatch.setattr(torch, "compile", fake_compile)
    return probed, niced, compiled


def test_the_child_probes_the_cpus_sets_at_once_then_compiles(monkeypatch):
    import torch

    probed, niced, compiled = _fake_child(monkeypatch, ["avx512 vnni", "avx512", "avx2", "neon"],
                                          ["avx2", "avx512", "vnni"], n_parallel=3)  # fmt: skip
    warmup.warm_caches()
    assert niced == [10, ("threads", 1)]  # nice first, one thread: the caller's set-up comes first
    assert sorted(probed) == ["avx2", "avx512", "avx512 vnni"]  # not the set this CPU lacks
    assert len(compiled) == 1 and compiled[0][0] == {"dynamic": False}
    assert torch.equal(compiled[0][1], torch.full((64,), 3.0))


def test_the_child_compiles_even_when_the_probes_fail(monkeypatch):
    probed, niced, compiled = _fake_child(monkeypatch, ["avx2", "avx512"], ["avx2", "avx512"], n_parallel=3,
                                          timeout_s=0.2)  # fmt: skip
    warmup.warm_caches()  # two probes never reach a barrier of three: both raise
    assert probed == [] and len(compiled) == 1
