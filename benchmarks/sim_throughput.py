"""Simulator throughput: ``python benchmarks/sim_throughput.py`` (same as ``stabletracker bench``)."""

from stabletracker.bench import run_benchmark

if __name__ == "__main__":
    run_benchmark()
