"""The command line, in-process (``main([...])`` with captured output) and once as the installed
console script. Evaluations use ``--duration 2`` (67 control steps) to stay fast."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

RUN_KEYS = {
    "trajectory", "speed", "distance", "perspective_deg", "duration_s", "start_tilt_deg", "mae", "std", "lost_fraction",
    "motion",
}




def _line_csv(path: Path) -> Path:
    # Straight line along +x at 1 m/s, t = 0..5 s.
    path.write_text("t,x,y,z\n" + "".join(f"{t},{float(t)},0.0,1.5\n" for t in range(6)))
    return path


def _check_doc(doc: dict, trajectories: list[str]) -> None:
    assert set(doc) == {"policy", "suite", "runs", "aggregate", "wall_time_s"} and doc["policy"] == "follower"
    assert doc["suite"] == "custom" and doc["aggregate"]["overall"]["runs"] == len(trajectories)
    assert [r["trajectory"] for r in doc["runs"]] == trajectories
    for run in doc["runs"]:
        assert set(run) == RUN_KEYS
        assert set(run["mae"]) == set(run["std"]) == {"e_H", "e_V", "e_d"}
        assert run["speed"] == 1.5 and run["distance"] == 3.0 and run["duration_s"] == 2.0
        assert all(isinstance(run[k], float) for k in RUN_KEYS - {"trajectory", "mae", "std", "motion"})
        assert set(run["motion"]) == {"rel_speed_mps", "height_above_target_m"}
        assert 0.0 <= run["lost_fraction"] <= 1.0


def test_eval_json_for_every_builtin_and_a_csv(tmp_path, cli) -> None:
    csv = str(_line_csv(tmp_path / "line.csv"))
    names = ["8", "B", "D", "circle", csv]
    code, out, err = cli(["eval", "--trajectory", *names, "--duration", "2", "--json"])
    assert code == 0, err
    doc = json.loads(out)  # the whole of stdout is one JSON document
    _check_doc(doc, names)
    # The follower keeps every target in view over these 2 s.
    assert all(r["lost_fraction"] == 0.0 for r in doc["runs"])


def test_eval_table_without_json(cli) -> None:
    code, out, err = cli(
        ["eval", "--trajectory", "circle", "--duration", "2", "--perspective", "90", "--distance", "2.5"]
    )
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0] == "policy: follower"
    assert "trajectory" in lines[1] and "|e_d|" in lines[1] and "lost" in lines[1]
    assert set(lines[2]) == {"-"}
    (row,) = lines[3:]
    cells = row.split()
    # trajectory, speed, dist, persp | three MAEs | three stds | lost %
    assert cells[:4] == ["circle", "1.50", "2.50", "90"] and cells[-1] == "0.0%"
    with pytest.raises(json.JSONDecodeError):
        json.loads(out)


def test_installed_console_script() -> None:
    script = Path(sys.executable).with_name("stabletracker")
    proc = subprocess.run(
        [str(script), "eval", "--trajectory", "circle", "--duration", "2", "--json"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    _check_doc(json.loads(proc.stdout), ["circle"])


def _bad_csv(tmp_path: Path, kind: str) -> str:
    rows = {
        "missing_column": "t,x,y\n0,0,0\n1,1,0\n2,2,0\n3,3,0\n",
        "nan": "t,x,y,z\n0,0,0,1\n1,nan,0,1\n2,2,0,1\n3,3,0,1\n",
        "non_increasing_t": "t,x,y,z\n0,0,0,1\n1,1,0,1\n1,2,0,1\n3,3,0,1\n",
        "three_rows": "t,x,y,z\n0,0,0,1\n1,1,0,1\n2,2,0,1\n",
        "not_a_number": "t,x,y,z\n0,0,0,1\n1,one,0,1\n2,2,0,1\n3,3,0,1\n",
    }[kind]
    path = tmp_path / f"{kind}.csv"
    path.write_text(rows)
    return str(path)


USER_ERRORS = {
    "unknown_trajectory": (["--trajectory", "spiral"], "unknown trajectory 'spiral'"),
    "unknown_policy": (["--policy", "hoverbot"], "unknown policy 'hoverbot'"),
    "negative_speed": (["--speed", "-1"], "speed"),
    "zero_speed": (["--speed", "0"], "speed"),
    "nan_speed": (["--speed", "nan"], "speed"),
    "non_numeric_speed": (["--speed", "fast"], "--speed"),
    "negative_distance": (["--distance", "-3"], "distance"),
    "infinite_distance": (["--distance", "inf"], "distance"),
    "nan_perspective": (["--perspective", "nan"], "perspective"),  # would print NaN "JSON"
    "infinite_duration": (["--duration", "inf"], "duration"),  # was an OverflowError traceback
    "too_short_duration": (["--duration", "0.1"], "0.1 s is outside 1..3600 s"),  # was: 3 steps < the 0.5 s window
    "non_numeric_duration": (["--duration", "long"], "--duration"),
    "missing_csv": (["--trajectory", "no/such/path.csv"], "not found"),
    "unknown_suite": (["--suite", "nope"], "--suite"),
    "suite_and_grid": (["--suite", "quick"], "drop --trajectory"),
    "missing_checkpoint": (["--policy", "no/such/policy.pt"], "no/such/policy.pt"),
    "second_policy_missing": (["--policy", "follower", "--policy", "nowhere"], "unknown policy 'nowhere'"),
    "sensor_key_twice": (["--sensor", "realistic,latency_steps=2, latency_steps=4"],  # was 4, without a word
                         "--sensor: key 'latency_steps' is given twice (latency_steps=2 and latency_steps=4)"),
    "perturb_key_twice": (["--perturb", "wind_mps=2", "--perturb", "wind_mps=3"], "key 'wind_mps' is given twice"),
    "sim_key_twice": (["--sim", "rotorpy,aero=on,aero=off"], "--sim: key 'aero' is given twice"),
}


@pytest.mark.parametrize("case", sorted(USER_ERRORS))
def test_user_errors_print_one_line(case: str, cli) -> None:
    extra, fragment = USER_ERRORS[case]
    code, out, err = cli(["eval", "--trajectory", "circle", "--duration", "2", *extra])
    _assert_one_error_line(code, out, err, fragment)


@pytest.mark.parametrize("kind", ["missing_column", "nan", "non_increasing_t", "three_rows", "not_a_number"])
def test_malformed_csv_prints_one_line(kind: str, tmp_path, cli) -> None:
    path = _bad_csv(tmp_path, kind)
    code, out, err = cli(["eval", "--duration", "2", "--trajectory", path])
    # The message names the file (and the line, where one is at fault).
    _assert_one_error_line(code, out, err, path)
    # Header = line 1, so the bad second data row is line 3; the repeated t = 1 is line 4.
    line = {"nan": "line 3", "not_a_number": "line 3", "non_increasing_t": "line 4"}.get(kind, "")
    assert line in err


def test_bad_command_and_missing_command(cli) -> None:
    for argv in (["evaluate"], [], ["eval", "--no-such-flag"]):
        code, out, err = cli(argv)
        _assert_one_error_line(code, out, err, "")


def _assert_one_error_line(code: int, out: str, err: str, fragment: str) -> None:
    assert code == 2, (code, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), err
    assert "Traceback" not in err
    assert fragment in lines[0], (fragment, lines[0])


def test_demo_on_a_reduced_suite_writes_report(tmp_path, cli) -> None:
    out = tmp_path / "demo"
    code, stdout, err = cli(
        ["demo", "--policies", "follower", "--suite", "quick", "accel", "--max-runs", "2", "--duration", "1",
         "--out", str(out)]
    )
    assert code == 0, err
    assert "suite quick:" in stdout and "suite accel:" in stdout and "report:" in stdout
    for suite in ("quick", "accel"):
        doc = json.loads((out / suite / "eval.json").read_text())
        assert doc["suite"] == suite and len(doc["policies"][0]["runs"]) == 2
        assert (out / suite / "follower.npz").is_file()
    report = (out / "report" / "report.md").read_text()
    assert "## Claims" in report or "Claims" in report
    assert (out / "report" / "figures" / "accel.png").is_file()
    assert (out / "report" / "figures" / "error_curves.png").is_file()


def test_report_on_a_missing_folder_is_one_line(tmp_path, cli) -> None:
    code, out, err = cli(["report", str(tmp_path / "nope"), "--out", str(tmp_path / "r")])
    _assert_one_error_line(code, out, err, "nope")


@pytest.mark.slow  # end to end, ~30-50 s here; make test-all runs it
def test_reproduce_tiny_end_to_end(tmp_path) -> None:
    """Train all three methods at the tiny preset, evaluate one short run, write the report; a
    second call finds the trainings finished and only re-evaluates."""
    exe = Path(sys.executable).with_name("stabletracker")
    cmd = [str(exe), "reproduce", "--preset", "tiny", "--out", str(tmp_path), "--suite", "quick",
           "--max-runs", "1", "--duration", "1"]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert first.returncode == 0, first.stderr[-2000:]
    for algo in ("shac", "ppo", "sac"):
        assert (tmp_path / "train" / algo / "summary.json").is_file()
    doc = json.loads((tmp_path / "eval" / "quick" / "eval.json").read_text())
    assert [p["label"] for p in doc["policies"]] == ["shac", "ppo", "sac", "planner", "follower"]
    # SHAC is evaluated as shipped: its final policy (the run folder's policy.pt), nothing selected.
    assert doc["policies"][0]["source"] == str(tmp_path / "train" / "shac")
    assert not (tmp_path / "train" / "shac" / "selection.json").exists()
    assert (tmp_path / "eval" / "report" / "figures" / "training_curves.png").is_file()
    # Again with --select: the trainings are finished; SHAC's snapshot chosen on the held-out suites.
    again = subprocess.run(cmd + ["--select"], capture_output=True, text=True, timeout=600, check=False)
    assert again.returncode == 0 and again.stderr.count("already finished") == 3
    doc = json.loads((tmp_path / "eval" / "quick" / "eval.json").read_text())
    assert doc["policies"][0]["source"] == str(tmp_path / "train" / "shac" / "best_policy.pt")
    assert (tmp_path / "train" / "shac" / "selection.json").is_file()


def test_eval_json_with_a_non_finite_metric_is_one_error_line(cli, monkeypatch) -> None:
    """NaN is no JSON: ``--json`` names the run and the quantity instead of printing ``NaN``."""
    import stabletracker.evaluation.compare as compare
    from stabletracker.evaluation.output import aggregate

    run = {"trajectory": "8", "speed": 1.5, "distance": 3.0, "perspective_deg": 0.0, "duration_s": 2.0,
           "start_tilt_deg": 0.0, "mae": {"e_H": 0.01, "e_V": float("nan"), "e_d": 0.1},
           "std": {"e_H": 0.0, "e_V": 0.0, "e_d": 0.0}, "lost_fraction": 0.0}  # fmt: skip
    entry = {"label": "follower", "policy": "follower", "source": "follower", "suite": "custom",
             "series": "follower.npz", "wall_time_s": 0.1, "runs": [run], "aggregate": aggregate([run])}  # fmt: skip
    monkeypatch.setattr(compare, "evaluate_policies", lambda *a, **k: {"suite": "custom", "policies": [entry]})
    code, out, err = cli(["eval", "--trajectory", "8", "--duration", "2", "--json"])
    _assert_one_error_line(code, out, err, "run 8 at 1.5 m/s, d 3 m, from 0 deg (policy follower): mae.e_V is not "
                           "finite (nan")  # fmt: skip
