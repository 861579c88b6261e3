"""The Ray engine's wiring without Ray (not marked ``ray``: it runs in the default selection): a
small stand-in ``ray`` module that implements exactly the calls ``sweep._map_ray`` makes
(``init``, ``remote(...)(fn).remote``, ``wait``, ``get``) records them, so what is asked of Ray,
the progress lines, and the report of failed trials are checked with hand values. And the
cluster-address check (``_check_reachable``) on real local sockets: one listening, one closed."""

from __future__ import annotations

import socket
import sys
import types

import pytest

from stabletracker.errors import ConfigError
from stabletracker.sweep import Trial, _check_reachable, _map_ray

REFUSED = "(Connection refused)" + "; start one with `ray start --head` (docs/sweep.md)"
AGAIN = "; run the same command again: finished trials are reused, interrupted ones resume"


class TaskError(Exception):
    """Like ray.exceptions.RayTaskError: wraps the trial's own exception as ``cause``."""

    def __init__(self, cause: BaseException) -> None:
        super().__init__(f"ray::run_trial() (pid=1, ip=10.0.0.2)\n  {type(cause).__name__}: {cause}")
        self.cause = cause


class WorkerCrashedError(Exception):
    """Like ray.exceptions.WorkerCrashedError (its retries used up): no ``cause``."""


class FakeRay(types.ModuleType):
    """Runs each task when it is submitted; ``wait`` hands back refs in submission order (or the
    reverse), one at a time as asked; ``get`` returns the row or raises as Ray would."""

    def __init__(self, init_error: Exception | None = None, reverse: bool = False) -> None:
        super().__init__("ray")
        self.inits: list[dict] = []
        self.options: list[dict] = []
        self.wrapped: list = []
        self.submitted: list[tuple] = []
        self.waits: list[tuple] = []
        self.results: dict[int, tuple[bool, object]] = {}
        self.init_error, self.reverse = init_error, reverse

    def init(self, address=None, *, ignore_reinit_error=False, log_to_driver=True) -> None:
        self.inits.append({"address": address, "ignore_reinit_error": ignore_reinit_error,
                           "log_to_driver": log_to_driver})  # fmt: skip
        if self.init_error is not None:
            raise self.init_error

    def remote(self, **options):
        self.options.append(options)

        def wrap(fn):
            self.wrapped.append(fn)

            def submit(*args) -> int:
                self.submitted.append(args)
                ref = len(self.results) + 1
                try:
                    self.results[ref] = (True, fn(*args))
                except WorkerCrashedError as exc:  # the worker died: Ray's own error, not a task's
                    self.results[ref] = (False, exc)
                except Exception as exc:  # noqa: BLE001 - a task's error, wrapped as Ray wraps it
                    self.results[ref] = (False, TaskError(exc))
                return ref

            return types.SimpleNamespace(remote=submit)

        return wrap

    def wait(self, refs: list, *, num_returns: int = 1) -> tuple[list, list]:
        self.waits.append((list(refs), num_returns))
        if not 1 <= num_returns <= len(refs):
            raise ValueError(f"num_returns {num_returns} with {len(refs)} objects")
        order = list(reversed(refs)) if self.reverse else list(refs)
        done = order[:num_returns]
        return done, [r for r in refs if r not in done]

    def get(self, ref):
        ok, value = self.results[ref]
        if not ok:
            raise value
        return value


def _trial_fn(trial: Trial, out: str) -> dict:
    if trial.seed == 1:
        raise ValueError("seed 1 broke\nsecond line")
    if trial.seed == 2:
        raise WorkerCrashedError("the worker died unexpectedly\nexit code 137")
    if trial.seed == 3:
        raise KeyError()  # an error with an empty message
    return {"run": f"{out}/{trial.name}", "pass": trial.seed == 0, "wall_time_s": 3.0 + trial.seed}


@pytest.fixture
def fake_ray(monkeypatch):
    def install(**kwargs) -> FakeRay:
        ray = FakeRay(**kwargs)
        monkeypatch.setitem(sys.modules, "ray", ray)
        return ray

    return install


def test_trials_become_ray_tasks_reserving_their_threads_and_come_back_as_they_finish(fake_ray, capsys) -> None:
    ray = fake_ray(reverse=True)
    trials = [Trial(0), Trial(4), Trial(5)]
    rows = _map_ray(_trial_fn, trials, 3, "auto", ("/out",))
    assert ray.inits == [{"address": "auto", "ignore_reinit_error": True, "log_to_driver": False}]
    assert ray.options == [{"num_cpus": 3, "max_retries": 1}] and ray.wrapped == [_trial_fn]
    assert ray.submitted == [(Trial(0), "/out"), (Trial(4), "/out"), (Trial(5), "/out")]
    assert ray.waits == [([1, 2, 3], 1), ([1, 2], 1), ([1], 1)]
    assert [r["run"] for r in rows] == ["/out/s5", "/out/s4", "/out/s0"]  # finishing order; run_sweep sorts
    assert capsys.readouterr().err.splitlines() == [
        "[sweep 1/3] s5: bar FAIL (8 s of recipe: training and any trim)",
        "[sweep 2/3] s4: bar FAIL (7 s of recipe: training and any trim)",
        "[sweep 3/3] s0: bar PASS (3 s of recipe: training and any trim)",
    ]


@pytest.mark.parametrize(("threads", "cpus"), [(0, 1), (1, 1)])
def test_a_task_reserves_at_least_one_cpu(fake_ray, threads: int, cpus: int) -> None:
    ray = fake_ray()
    assert _map_ray(_trial_fn, [Trial(0)], threads, None, ("/out",)) == [_trial_fn(Trial(0), "/out")]
    assert ray.options == [{"num_cpus": cpus, "max_retries": 1}]
    assert ray.inits == [{"address": None, "ignore_reinit_error": True, "log_to_driver": False}]


def test_failed_trials_are_reported_by_name_after_the_others_have_finished(fake_ray, capsys) -> None:
    fake_ray()
    trials = [Trial(0), Trial(1), Trial(2), Trial(3), Trial(4)]
    with pytest.raises(ConfigError) as info:
        _map_ray(_trial_fn, trials, 1, None, ("/out",))
    failed = ["s1: ValueError: seed 1 broke", "s2: WorkerCrashedError: the worker died unexpectedly", "s3: KeyError: "]
    assert str(info.value) == f"3 of 5 sweep trials failed ({'; '.join(failed)})" + AGAIN
    assert capsys.readouterr().err.splitlines() == [
        "[sweep 1/5] s0: bar PASS (3 s of recipe: training and any trim)",
        *[f"[sweep] {f}" for f in failed],
        "[sweep 2/5] s4: bar FAIL (7 s of recipe: training and any trim)",
    ]


def test_no_ray_installed_is_a_one_line_error_naming_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails
    with pytest.raises(ConfigError) as info:
        _map_ray(_trial_fn, [Trial(0)], 1, None, ("/out",))
    assert str(info.value) == "--engine ray needs Ray: pip install 'stabletracker[sweep]'"


@pytest.mark.parametrize(
    ("address", "error", "message"),
    [
        (None, ConnectionError("no cluster here\nsecond line"), "a new local instance (no cluster here)"),
        ("auto", RuntimeError(), "auto (RuntimeError)"),  # no message: its type
        ("auto", ValueError("bad address"), "auto (bad address)"),
    ],
)
def test_a_cluster_ray_cannot_join_is_a_one_line_error(fake_ray, address, error, message) -> None:
    ray = fake_ray(init_error=error)
    with pytest.raises(ConfigError) as info:
        _map_ray(_trial_fn, [Trial(0)], 1, address, ("/out",))
    assert str(info.value) == f"--engine ray: cannot reach a Ray cluster at {message}"
    assert ray.submitted == []


def test_an_address_that_takes_no_connection_stops_before_ray_starts(fake_ray, closed_port: int) -> None:
    ray = fake_ray()
    with pytest.raises(ConfigError) as info:
        _map_ray(_trial_fn, [Trial(0)], 1, f"127.0.0.1:{closed_port}", ("/out",))
    assert str(info.value) == f"--engine ray: cannot reach a Ray cluster at 127.0.0.1:{closed_port} " + REFUSED
    assert ray.inits == []


def test_an_address_that_listens_is_handed_to_ray(fake_ray, listening_port: int) -> None:
    ray = fake_ray()
    _map_ray(_trial_fn, [Trial(0)], 1, f"127.0.0.1:{listening_port}", ("/out",))
    assert ray.inits[0]["address"] == f"127.0.0.1:{listening_port}"


# ----------------------------------------------------------------------------- the address check


@pytest.fixture
def listening_port():
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    yield server.getsockname()[1]
    server.close()


@pytest.fixture
def closed_port() -> int:
    probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nothing listens there now: a connection is refused at once
    return port


def test_a_listening_host_port_passes_after_one_connection_of_at_most_5_s(listening_port: int, monkeypatch) -> None:
    opened: list[tuple] = []
    real = socket.create_connection

    def create_connection(address, timeout=None, *rest):
        opened.append((address, timeout))
        return real(address, timeout, *rest)

    monkeypatch.setattr(socket, "create_connection", create_connection)
    assert _check_reachable(f"127.0.0.1:{listening_port}") is None
    assert _check_reachable(f"127.0.0.1:{listening_port}", timeout_s=0.5) is None
    assert opened == [(("127.0.0.1", listening_port), 5.0), (("127.0.0.1", listening_port), 0.5)]


def test_a_closed_port_is_a_one_line_error_saying_how_to_start_a_cluster(closed_port: int) -> None:
    with pytest.raises(ConfigError) as info:
        _check_reachable(f"127.0.0.1:{closed_port}", timeout_s=1.0)
    assert str(info.value) == f"--engine ray: cannot reach a Ray cluster at 127.0.0.1:{closed_port} " + REFUSED


def test_the_port_is_what_follows_the_last_colon(closed_port: int) -> None:
    # An IPv6 host has colons of its own: "::1:PORT" is host ::1 (refused or unroutable here: either way
    # the connection error, not the format error).
    with pytest.raises(ConfigError, match=rf"^--engine ray: cannot reach a Ray cluster at ::1:{closed_port} \("):
        _check_reachable(f"::1:{closed_port}", timeout_s=1.0)


@pytest.mark.parametrize("address", [None, "auto", "ray://127.0.0.1:1", "ray://head:10001"])
def test_a_local_instance_auto_and_ray_client_addresses_are_left_to_ray(address, monkeypatch) -> None:
    def no_connection(*args, **kwargs):
        raise AssertionError("connected")

    monkeypatch.setattr(socket, "create_connection", no_connection)
    assert _check_reachable(address) is None


@pytest.mark.parametrize("address", ["localhost", "localhost:abc", ":6379", "10.0.0.1:"])
def test_an_address_that_is_not_host_port_is_a_one_line_error(address: str) -> None:
    with pytest.raises(ConfigError) as info:
        _check_reachable(address, timeout_s=0.5)
    assert str(info.value) == f"--address {address}: expected HOST:PORT (e.g. 10.0.0.1:6379), auto, or ray://HOST:PORT"
