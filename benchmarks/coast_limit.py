"""The estimator's coast limit, chosen on held-out loops only (never 8/B/D): the shipped policy
with the realistic sensor on the validation and tight loops at 1.5 and 3 m/s, d = 3 m, four start
perspectives, for each coast limit given (s; "inf": never hold). docs/perception.md.

Usage: python benchmarks/coast_limit.py [POLICY] -- LIMIT [LIMIT ...]   (e.g. -- inf 0.2 0.3 0.5 1)
"""

from __future__ import annotations

import sys

import numpy as np
import torch

from stabletracker.evaluation.compare import evaluate_policies
from stabletracker.evaluation.spec import RunSpec

LOOPS = ("val0", "val5", "tight0", "tight1", "tight3", "tight5")  # held-out: never trained or tested on


def main(argv: list[str]) -> None:
    head, limits = (argv[: argv.index("--")], argv[argv.index("--") + 1 :]) if "--" in argv else ([], argv)
    policy = head[0] if head else "checkpoints/shac_quick"
    torch.set_num_threads(2)
    specs = [RunSpec(t, v, 3.0, p, 30.0) for t in LOOPS for v in (1.5, 3.0) for p in (0.0, 90.0, 180.0, 270.0)]
    for limit in limits:
        doc = evaluate_policies([policy], specs, suite="custom", seed=0, sensor=f"realistic,coast_limit_s={limit}")
        runs = doc["policies"][0]["runs"]
        for speed in (1.5, 3.0):
            g = [r for r in runs if r["speed"] == speed]
            lost = [r["lost_fraction"] for r in g]
            print(f"coast limit {limit:>5} s at {speed} m/s: |e_H| {np.mean([r['mae']['e_H'] for r in g]):.4f} "
                  f"|e_V| {np.mean([r['mae']['e_V'] for r in g]):.4f} lost mean {np.mean(lost):.4f} "
                  f"max {np.max(lost):.4f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
