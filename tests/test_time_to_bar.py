"""benchmarks/time_to_bar.py on a hand-made sweep record: per seed the first passing snapshot and
the recipe time, and the medians with a failing seed counted as slowest."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "time_to_bar.py"


def _module():
    spec = importlib.util.spec_from_file_location("time_to_bar", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _trial(name: str, wall_s: float, passed: bool, first: tuple[int, float] | None) -> dict:
    snaps = [{"snapshot": "p.pt", "agent_steps": 1_000_000, "wall_time_s": 30.0, "pass": False}]
    return {"run": f"runs/x/{name}", "wall_time_s": wall_s, "pass": passed, "snapshots": snaps,
            "first_pass": None if first is None else {"agent_steps": first[0], "wall_time_s": first[1]}}  # fmt: skip


def test_medians_count_a_failing_seed_as_slowest(tmp_path: Path, capsys) -> None:
    trials = [_trial("s0", 100.0, False, None), _trial("s1", 110.0, True, (4_000_000, 110.0)),
              _trial("s2", 90.0, True, (3_000_000, 70.0))]  # fmt: skip
    (tmp_path / "sweep.json").write_text(json.dumps({"preset": "quick", "jobs": 1, "threads": 2, "trials": trials}))
    assert _module().main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "final policies passing: 2/3; median recipe time (training and any trim) 100 s" in out
    # Sorted 90, 110, failure: the middle one is 110 s; first snapshots 70, 110, none -> 110 s.
    assert "median time to a passing final policy (a failing seed counts as slowest): 110 s" in out
    assert "seeds with a passing snapshot: 2/3; median time to the first one: 110 s" in out
    assert "3.00 M steps, 70 s" in out and "none" in out


def test_a_missing_sweep_is_one_line(tmp_path: Path, capsys) -> None:
    assert _module().main([str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("error: ")
