"""The command layer's shape (issue 14): one small module per command that parses, calls the
library and prints; the suite choices come from the registry; every command's --help works."""

import argparse
from pathlib import Path

import pytest

import stabletracker.cli as cli
from stabletracker.evaluation.suites import SUITES

CLI_DIR = Path(cli.__file__).parent
COMMANDS = [
    "eval", "train", "sweep", "bench", "select", "trim", "ship", "export", "demo", "reproduce", "report", "fly",
    "sim-vehicle", "flylog",
]  # fmt: skip


def test_no_cli_module_exceeds_150_lines() -> None:
    sizes = {p.name: len(p.read_text().splitlines()) for p in sorted(CLI_DIR.glob("*.py"))}
    assert len(sizes) >= 10 and "__init__.py" in sizes
    assert {name: n for name, n in sizes.items() if n > 150} == {}


def test_commands_do_not_run_their_own_cli_in_a_subprocess() -> None:
    for path in CLI_DIR.glob("*.py"):
        assert "subprocess" not in path.read_text(), path.name


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def test_every_command_in_help_order_and_suite_choices_from_the_registry() -> None:
    subs = _subparsers(cli.build_parser())
    assert list(subs) == COMMANDS
    for name in ("eval", "demo", "reproduce"):
        (suite,) = [a for a in subs[name]._actions if a.dest == "suite"]
        assert tuple(suite.choices) == tuple(SUITES), name
    demo, reproduce = (subs[n].parse_args([]) for n in ("demo", "reproduce"))
    assert demo.suite == ["quick", "accel"] and reproduce.suite == ["paper", "accel", "maneuver"]


@pytest.mark.parametrize("argv", [["--help"]] + [[c, "--help"] for c in COMMANDS])
def test_help_works(argv: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: stabletracker") and "error" not in out.splitlines()[0]


def test_reproduce_trains_in_process_as_train_would(tmp_path: Path, monkeypatch, capsys) -> None:
    """Each training is the plan ``stabletracker train`` makes, recorded as that command; a failed
    one prints its own error, then which training failed (exit 2)."""
    from stabletracker.cli import reproduce
    from stabletracker.training import TrainingPlan

    plans: list[TrainingPlan] = []
    monkeypatch.setattr(TrainingPlan, "run", lambda self, device, progress: plans.append(self) or {"global_steps": 1})
    args = cli.build_parser().parse_args(["reproduce", "--preset", "tiny", "--out", str(tmp_path), "--seed", "3"])
    run_dir = tmp_path / "train" / "shac"
    reproduce._train("shac", run_dir, args)
    out, err = capsys.readouterr()
    argv = f"train --algo shac --device cpu --preset tiny --out {run_dir} --seed 3"
    assert err.startswith(f"[train shac] -m stabletracker {argv}\ntraining shac (tiny) -> {run_dir}: ")
    assert out == '{\n  "global_steps": 1\n}\n'
    (plan,) = plans
    assert plan.command == f"stabletracker {argv}" and plan.seed == 3 and plan.cfg is not None and not plan.resume
    (run_dir / "checkpoint.pt").write_text("")  # a checkpoint without its run record: the resume fails
    code = cli.main(["reproduce", "--algos", "shac", "--out", str(tmp_path)])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and err[0].startswith("[train shac] -m stabletracker train --algo shac --device cpu --resume")
    assert err[1] == f"error: config file not found: {run_dir / 'config.yaml'}"
    assert err[2] == "error: training shac failed (see its output above); rerun to resume"


def test_suite_runs_cut_for_smoke_tests() -> None:
    from stabletracker.evaluation.suites import suite_runs, suite_specs

    assert suite_runs("quick") == suite_specs("quick")
    cut = suite_runs("quick", max_runs=2, duration_s=1.0)
    assert [(s.trajectory, s.speed_mps) for s in cut] == [(s.trajectory, s.speed_mps) for s in suite_specs("quick")[:2]]
    assert {s.duration_s for s in cut} == {1.0}
