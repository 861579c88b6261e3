"""The mutation runs' test order (benchmarks/mutation_order.py) and the environment that loads it
(benchmarks/mutation.py ``mutant_env``): gap tests first, the rest in their order, the plugin on
the path of every mutant's pytest."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]


def _module(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_gap_tests_run_first_and_the_rest_keep_their_order() -> None:
    names = ["tests/a/test_trim.py::test_flight", "tests/a/test_trim_gaps_measure.py::test_x",
             "tests/b/test_planner.py::test_line[1.0]", "tests/b/test_planner_gaps_policy.py::test_y",
             "tests/a/test_trim.py::test_gaps_in_a_name_only"]  # fmt: skip
    items = [SimpleNamespace(nodeid=n) for n in names]
    _module("mutation_order").pytest_collection_modifyitems(None, None, items)
    assert [i.nodeid for i in items] == [names[1], names[3], names[0], names[2], names[4]]


def test_every_mutants_pytest_loads_the_order(tmp_path: Path) -> None:
    env = _module("mutation").mutant_env({"PATH": os.environ["PATH"], "PYTEST_ADDOPTS": "-q"})
    assert env["OMP_NUM_THREADS"] == "1" and env["PYTEST_ADDOPTS"] == "-q -p mutation_order"
    (tmp_path / "test_one.py").write_text("def test_one():\n    pass\n")
    (tmp_path / "test_one_gaps.py").write_text("def test_two():\n    pass\n")
    out = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-p", "no:cacheprovider", str(tmp_path)],
                         env=env, capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    listed = [line for line in out.stdout.splitlines() if "::" in line]
    assert listed == ["test_one_gaps.py::test_two", "test_one.py::test_one"]
