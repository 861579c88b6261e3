"""Fill torch.compile's one-time machine caches in a background process (a first run's cold start).

On a machine's first compilation inductor (torch 2.13, CPU) does two things that involve no
model at all and happen before any kernel can be built: it probes which vector instruction sets
the C++ compiler can build and load (one compile and one child Python per candidate, ~9 s here,
one after another), and it precompiles its C++ header for the chosen one (~7.5 s). Both land in
on-disk caches (``TORCHINDUCTOR_CACHE_DIR``; the header under ``$TMPDIR/torchinductor_$USER``)
that every later process reuses. A training asks for compilation (:meth:`Quadrotor.compile`)
about 8 s before its first step needs a kernel (set-up: targets, networks, dynamo's tracing), so
:func:`start_compile_warmup` starts a child process then that does both, the probes in parallel;
the training's own compilation finds them built (inductor's file locks make a half-finished one
wait, never build twice). docs/training.md, "First run and warm run", has the figures.

Best effort by design: any failure in the child only means the training builds them itself, as
it would without it. ``STABLETRACKER_COMPILE_WARMUP=0`` switches it off.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ENV_SWITCH = "STABLETRACKER_COMPILE_WARMUP"
_PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # the folder that holds ``stabletracker``
_CHILD = "from stabletracker.dynamics.warmup import warm_caches; warm_caches()"
_started: subprocess.Popen[bytes] | None = None


def start_compile_warmup() -> subprocess.Popen[bytes] | None:
    """Start the warm-up child once per process (later calls return the same one); None when
    switched off. The child runs in its own session, so a Ctrl-C meant for the training does not
    interrupt it halfway through writing a cache file."""
    global _started
    if _started is not None or os.environ.get(ENV_SWITCH, "1") == "0" or caches_built():
        return _started
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_PACKAGE_ROOT), env.get("PYTHONPATH")) if p)
    try:
        _started = subprocess.Popen(
            [sys.executable, "-c", _CHILD], env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True,
        )  # fmt: skip
    except OSError:  # no process to spare: the training builds the caches itself
        return None
    return _started


def caches_built() -> bool:
    """Whether this machine has compiled before: a precompiled header and FX graphs in the
    compile cache (their layout is inductor's; if it changes, the answer is False and the child
    finds the caches built, a second of background work)."""
    try:
        from torch._inductor.runtime.cache_dir_utils import default_cache_dir

        default = Path(default_cache_dir())  # the header's home, whatever TORCHINDUCTOR_CACHE_DIR says
        cache = Path(os.environ.get("TORCHINDUCTOR_CACHE_DIR") or default)
        return any((default / "precompiled_headers").glob("*.gch")) and any((cache / "fxgraph").glob("*"))
    except Exception:  # noqa: BLE001 - another torch: assume nothing is built
        return False


def warm_caches() -> None:
    """The child's work: the instruction-set probes (in parallel), then one tiny compiled
    function, which builds the precompiled header for the instruction set inductor picks."""
    # The caller's set-up comes first. (SCHED_IDLE instead starved the child until the caller
    # built the header itself; on 2 cores nothing keeps it from slowing the caller's threaded
    # numpy, docs/training.md.)
    os.nice(10)
    import torch

    torch.set_num_threads(1)
    try:  # inductor's own probes, run side by side instead of one after another (private API)
        from concurrent.futures import ThreadPoolExecutor

        from torch._inductor import cpu_vec_isa

        flags = cpu_vec_isa.x86_isa_checker()
        candidates = [isa for isa in cpu_vec_isa.supported_vec_isa_list if all(f in flags for f in str(isa).split())]
        with ThreadPoolExecutor(max(1, len(candidates))) as pool:
            list(pool.map(bool, candidates))  # bool(isa) builds, loads and caches its probe
    except Exception:  # noqa: BLE001 - another torch or CPU: the compile below probes one by one
        pass
    torch.compile(lambda x: x * 2.0 + 1.0, dynamic=False)(torch.ones(64))
