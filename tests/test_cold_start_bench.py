"""benchmarks/cold_start.py: the machine's busy CPU time, from which it prints the least
first-run overhead any schedule could reach, counts the cores' working time only."""

import importlib.util
import math
import os
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "cold_start.py"


def _module():
    spec = importlib.util.spec_from_file_location("cold_start_bench", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_busy_time_counts_user_nice_system_and_interrupts_only() -> None:
    busy = _module().busy_cpu_s
    tick = os.sysconf("SC_CLK_TCK")
    # cpu  user nice system idle iowait irq softirq steal guest guest_nice (in clock ticks)
    line = "cpu  1000 20 300 9000 400 5 6 700 0 0\ncpu0 1 2 3 4 5 6 7 8 9 10\n"
    assert busy(line) * tick == 1000 + 20 + 300 + 5 + 6  # not idle, iowait or stolen time
    assert busy("cpu  1 2 3 4\n") * tick == 6  # an old kernel's four columns
    assert math.isnan(busy("garbage here\n"))


def test_this_machine_reports_a_growing_busy_time() -> None:
    module = _module()
    before = module.busy_cpu_s()
    sum(i * i for i in range(2_000_000))  # some work of this process's own
    assert module.busy_cpu_s() > before
