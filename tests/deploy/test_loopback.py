"""The whole chain on one machine: ``stabletracker fly`` + ``stabletracker sim-vehicle`` over
MAVLink on 127.0.0.1, lock-stepped, the shipped policy on 20 s of a 1.5 m/s circle; its image
errors against ``stabletracker eval``'s on the same run, and the user errors of both commands.

Tolerance: the evaluation here runs without observation noise (the node measures, it adds none).
What differs then is float rounding: MAVLink carries float32, and the frame conversions and the
thrust map round at 1e-7 relative, which the closed loop may amplify. Measured: the series agree
to 1.5e-6 (e_d, m) over the 667 steps; we allow 1e-3 on e_H, e_V and 1e-2 m on e_d per sample."""

import json
import threading

import numpy as np
import pytest
import torch

from stabletracker.cli import main
from stabletracker.deploy.node import STAGES
from stabletracker.evaluation.policies import load_policy
from stabletracker.evaluation.rollout import evaluate
from stabletracker.evaluation.spec import RunSpec
from stabletracker.task import TaskConfig

TOLERANCE = {"e_h": 1e-3, "e_v": 1e-3, "e_d": 1e-2}


@pytest.fixture
def one_torch_thread():
    """The commands set one torch thread for the process (as they run alone); the reference
    evaluation runs on it too, and the suite's own setting comes back afterwards."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.timeout(150)
@pytest.mark.slow  # end to end, ~30-50 s here; make test-all runs it
def test_closed_loop_circle_agrees_with_eval(tmp_path, port, shipped, capsys, one_torch_thread) -> None:
    out, log = tmp_path / "vehicle.json", tmp_path / "fly.jsonl"
    codes: dict[str, int] = {}
    fly = ["fly", "--policy", shipped, "--connect", f"udpin:127.0.0.1:{port}", "--lockstep", "--offboard", "--arm",
           "--prestream-s", "0.2", "--duration-s", "20", "--log", str(log), "--wait-s", "60",
           "--stale-odometry-ms", "3000"]  # fmt: skip
    # Lock-stepped, a slow wall clock is the machine's, not the flight's: the stale limit is generous.
    vehicle = ["sim-vehicle", "--connect", f"udpout:127.0.0.1:{port}", "--trajectory", "circle", "--speed", "1.5",
               "--duration-s", "20", "--max-wall-s", "120", "--result", str(out)]  # fmt: skip
    threads = [threading.Thread(target=lambda a=a, k=k: codes.__setitem__(k, main(a)), daemon=True)
               for k, a in (("fly", fly), ("vehicle", vehicle))]  # fmt: skip
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=130)
    assert codes == {"fly": 0, "vehicle": 0}
    printed = capsys.readouterr().out
    assert "stopped: flight duration 20 s reached; vehicle sent HOLD" in printed

    flown = json.loads(out.read_text())
    assert flown["steps"] == 667 and flown["modes"] == ["offboard", "hold"]
    spec = RunSpec("circle", 1.5, duration_s=20.0)
    ref = evaluate(load_policy(shipped), [spec], TaskConfig(obs_noise_pos_m=0.0, obs_noise_vel_mps=0.0))
    for key, tol in TOLERANCE.items():
        got, want = np.array(flown[key]), getattr(ref, key)[0]
        assert got.shape == want.shape
        assert np.abs(got - want).max() <= tol, key
        assert abs(flown["mae"][key] - np.abs(want).mean()) <= tol, key
    assert not any(flown["lost"])

    assert main(["flylog", str(log), "--plot", str(tmp_path / "flight.png")]) == 0
    summary = capsys.readouterr().out
    assert (tmp_path / "flight.png").stat().st_size > 0
    assert "event: sent OFFBOARD" in summary and "event: STOP: flight duration 20 s reached" in summary
    # Every cycle records its latency and the summary reports the median of them. How fast it is,
    # is a measured figure (docs/deploy.md), not a test assertion: a timed test fails on a busy machine.
    cycles = [json.loads(line) for line in log.read_text().splitlines() if '"latency_ms"' in line]
    latencies = np.array([c["latency_ms"] for c in cycles])
    assert len(cycles) >= 667 and np.isfinite(latencies).all() and (latencies > 0).all()
    p50 = float(summary.split("latency p50 ")[1].split(" ms")[0])
    assert abs(p50 - np.median(latencies)) <= 0.01 + 0.01 * p50
    # Its parts (deploy/node.py STAGES) add up to it, and the summary prints each one's median.
    parts = np.array([[c["stages_ms"][k] for k in STAGES] for c in cycles])
    assert (parts >= 0).all() and np.abs(parts.sum(axis=1) - latencies).max() <= 1e-3
    for k, name in enumerate(STAGES):
        line = next(x for x in summary.splitlines() if x.strip().startswith(f"{name}: p50 "))
        assert abs(float(line.split("p50 ")[1].split(" ms")[0]) - np.median(parts[:, k])) <= 1e-3 + 0.01 * p50


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["fly", "--policy", "{shipped}", "--connect", "udpin:nowhere"], "bad MAVLink URL"),
        (["fly", "--policy", "missing/policy.pt", "--connect", "udpin:127.0.0.1:{port}"], "not found"),
        (["fly", "--policy", "follower", "--connect", "udpin:127.0.0.1:{port}"], "not a trained policy"),
        (["fly", "--policy", "{shipped}", "--connect", "udpin:127.0.0.1:{port}", "--target", "mavlink:x"],
         "bad target source"),
        (["fly", "--policy", "{shipped}", "--connect", "udpin:127.0.0.1:{port}", "--hover-throttle", "0"],
         "hover throttle"),
        (["fly", "--policy", "{shipped}", "--connect", "udpin:127.0.0.1:{port}", "--stale-odometry-ms", "-1"],
         "stale_odometry_ms"),
        (["fly", "--policy", "{shipped}", "--connect", "udpin:127.0.0.1:{port}", "--origin", "1,2"], "--origin"),
        (["sim-vehicle", "--connect", "udpout:127.0.0.1:{port}", "--trajectory", "nope"], "unknown trajectory"),
        (["sim-vehicle", "--connect", "udpout:127.0.0.1:{port}", "--speed", "-1"], "speed"),
        (["sim-vehicle", "--connect", "nonsense"], "bad MAVLink URL"),
        (["flylog", "missing.jsonl"], "cannot read the flight log"),
    ],
)
def test_user_errors_are_one_line(argv, fragment, shipped, port, capsys) -> None:
    code = main([a.format(shipped=shipped, port=port) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and fragment in err and len(err.strip().splitlines()) == 1
