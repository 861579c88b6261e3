"""``stabletracker eval --sim``: the shipped policy flown in RotorPy on a short run, and bad values
as one-line errors (the adapter itself: tests/dynamics/test_rotorpy_sim.py)."""

import json

import pytest
import rotorpy  # noqa: F401  (pinned in requirements.lock: a missing package fails these tests, never skips them)

SHIPPED = "checkpoints/shac_quick"
GRID = ["--trajectory", "8", "--speed", "1.5", "--perspective", "90", "--duration", "1"]


def test_eval_sim_rotorpy_smoke(tmp_path, cli) -> None:
    """One 1 s run (33 steps) in each simulator: RotorPy's run is recorded as such, tracks (the
    target in view, image errors near ours) and is not our simulator's run (RotorPy's drag moves
    the drone differently)."""
    docs = {}
    for sim in ("ours", "rotorpy"):
        out = tmp_path / sim
        code, stdout, err = cli(["eval", "--policy", SHIPPED, *GRID, "--sim", sim, "--out", str(out), "--json"])
        assert code == 0, err
        docs[sim] = json.loads((out / "eval.json").read_text())
        assert json.loads(stdout)["runs"] == docs[sim]["policies"][0]["runs"]
    assert "sim" not in docs["ours"] and docs["rotorpy"]["sim"] == "rotorpy,aero=on,rates=ours"
    ours, theirs = (docs[s]["policies"][0]["runs"][0] for s in ("ours", "rotorpy"))
    assert theirs["lost_fraction"] == 0.0
    assert abs(theirs["mae"]["e_H"] - ours["mae"]["e_H"]) < 0.05
    assert abs(theirs["mae"]["e_V"] - ours["mae"]["e_V"]) < 0.05
    assert theirs["mae"] != ours["mae"]


def test_eval_sim_follower_reads_airframe_through_the_adapter(cli) -> None:
    """The follower's SO(3) controller reads the quadrotor's constants (mass, limits) from the
    task's quadrotor, here the RotorPy wrapper: they pass through."""
    code, out, err = cli(["eval", "--policy", "follower", *GRID, "--sim", "rotorpy,rates=rotorpy", "--json"])
    assert code == 0, err
    assert json.loads(out)["runs"][0]["lost_fraction"] == 0.0


@pytest.mark.parametrize(
    "value, fragment",
    [("gazebo", "--sim: must be one of ours, rotorpy"), ("rotorpy,aero=maybe", "aero"), ("rotorpy,rates=px4", "rates"),
     ("ours,aero=off", "no options")],
)  # fmt: skip
def test_bad_sim_is_one_line_exit_2(value: str, fragment: str, cli) -> None:
    code, out, err = cli(["eval", "--policy", SHIPPED, *GRID, "--sim", value])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("error: ") and fragment in err, err


@pytest.mark.parametrize("value", ["0", "257", "two", "-1", "1.5"])
def test_bad_workers_are_one_line_exit_2(value: str, cli) -> None:
    code, out, err = cli(["eval", "--policy", SHIPPED, *GRID, "--sim", "rotorpy", "--workers", value])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "--workers" in err and "1..256" in err, err


def test_perturb_with_rotorpy_is_one_line_exit_2(cli) -> None:
    """The perturbation acts on our simulator's plant and wind: RotorPy would silently fly nominal."""
    code, out, err = cli(["eval", "--duration", "1", "--sim", "rotorpy", "--perturb", "mass_scale=1.2"])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "--perturb" in err and "--sim rotorpy" in err


def test_rotorpy_runs_split_over_processes_give_the_one_process_result() -> None:
    """--workers 2: three 1 s runs in two spawned processes (2 + 1), joined in spec order, equal
    the one-process evaluation to float round-off, series by series; the doc records the workers."""
    import numpy as np

    from stabletracker.dynamics.rotorpy_sim import parse_sim
    from stabletracker.evaluation.compare import _evaluate_in_processes, evaluate_policies
    from stabletracker.evaluation.policies import load_policy, task_config_for
    from stabletracker.evaluation.rollout import evaluate
    from stabletracker.evaluation.spec import RunSpec
    from stabletracker.task.perception import PerceptionConfig

    specs = [RunSpec("8", 1.5, 3.0, p, 1.0) for p in (0.0, 90.0, 180.0)]
    policy = load_policy(SHIPPED)
    task_cfg = task_config_for([SHIPPED], [policy])
    sim, perception = parse_sim("rotorpy"), PerceptionConfig()
    one = evaluate(policy, specs, task_cfg=task_cfg, perception=perception, sim=sim)
    two = _evaluate_in_processes(SHIPPED, False, specs, task_cfg, 0, perception, sim, 2)
    assert [s.perspective_deg for s in two.specs] == [0.0, 90.0, 180.0]
    for name, series in one.arrays().items():
        if series.dtype.kind == "f":
            np.testing.assert_allclose(two.arrays()[name], series, rtol=0, atol=1e-5, err_msg=name)
    assert not np.allclose(one.e_h[0], one.e_h[1])  # the runs differ: an order mix-up would show
    doc = evaluate_policies([SHIPPED], specs[:2], sim="rotorpy", workers=2)
    assert doc["policies"][0]["workers"] == 2
