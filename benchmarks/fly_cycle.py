"""One `fly` control cycle, in its parts, for the torch and the onnx runtime (issue: flight-loop latency).

``python benchmarks/fly_cycle.py [--policy P] [--cycles N]`` drives the real node with the real
pymavlink link in one process: per cycle it decodes an ODOMETRY message from its bytes
(pymavlink's parser and our ``_parse``, the work between the socket and the node), hands the
sample to the node (lock-stepped, so every state is a cycle) and lets the node encode and send
SET_ATTITUDE_TARGET over UDP to a local socket. It prints p50 / p99 of the decode, of each part
of the node's latency (deploy/node.py STAGES) and of their sum, per runtime, and this machine's
dense matmul GFLOP/s (machines differ ~10x). A figure only when nothing else runs on the machine.
The end-to-end figure with a second process as the vehicle is `fly` + `sim-vehicle --realtime`
(docs/deploy.md).
"""

from __future__ import annotations

import argparse
import socket
import time

import numpy as np
import torch

from stabletracker.bench import matmul_gflops
from stabletracker.deploy.mavlink import MavlinkLink
from stabletracker.deploy.node import STAGES, FlyConfig, FlyNode
from stabletracker.deploy.policy import PolicyController
from stabletracker.deploy.samples import TargetSample


def odometry_bytes(k: int) -> bytes:
    """An ODOMETRY message of system 1 (the vehicle) at step ``k``, as the wire carries it."""
    from pymavlink.dialects.v20 import common

    mav = common.MAVLink(None, srcSystem=1, srcComponent=1)
    t = 0.03 * k
    msg = mav.odometry_encode(int(t * 1e6), 1, 8, 0.5 * np.cos(t), 0.5 * np.sin(t), -1.0, [1.0, 0.0, 0.0, 0.0],
                              0.2, 0.1, 0.0, 0.0, 0.0, 0.1, [float("nan")] * 21, [float("nan")] * 21)  # fmt: skip
    return msg.pack(mav)


def run(policy: str, runtime: str, cycles: int, warmup: int = 300) -> dict[str, np.ndarray]:
    """Per-cycle parts (ms) of ``runtime``: torch, onnx, or "eager" (torch's untraced fallback,
    op by op as the node ran before its graph was traced)."""
    controller = PolicyController(policy, "torch" if runtime == "eager" else runtime)
    if runtime == "eager":
        controller._graph = controller.graph
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # where the setpoints go (read by nobody)
    sink.bind(("127.0.0.1", 0))
    link = MavlinkLink(f"udpout:127.0.0.1:{sink.getsockname()[1]}", target="mavlink:2")
    # Lock-stepped with stale limits far away: the benchmark feeds states faster than 30 ms apart.
    node = FlyNode(controller, link, FlyConfig(lockstep=True, stale_odometry_ms=1e6,
                   stale_target_ms=1e6), say=lambda line: None)  # fmt: skip
    node.handle(TargetSample(time.perf_counter(), 0.0, np.array([3.0, 0.0, -1.0]), np.zeros(3)))
    wire = [odometry_bytes(k) for k in range(warmup + cycles)]
    decode_ms = []
    for data in wire:
        t0 = time.perf_counter()
        msg = link.conn.mav.parse_buffer(data)[0]
        sample = link._parse(msg, time.perf_counter())
        decode_ms.append((time.perf_counter() - t0) * 1e3)
        node.handle(sample)
    report = node.report()
    link.close()
    sink.close()
    stages = report.stages_ms[warmup:]
    return {"decode": np.array(decode_ms[warmup:]), **{n: stages[:, i] for i, n in enumerate(STAGES)},
            "total": np.array(decode_ms[warmup:]) + report.latency_ms[warmup:]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="checkpoints/shac_robust")
    ap.add_argument("--cycles", type=int, default=3000)
    args = ap.parse_args()
    torch.set_num_threads(1)  # as `fly` runs
    print(f"matmul: {matmul_gflops():.0f} GFLOP/s; {args.cycles} cycles of {args.policy}, one thread", flush=True)
    print("| runtime | " + " | ".join(["decode", *STAGES, "total"]) + " |")
    print("|---|" + "---|" * (len(STAGES) + 2))
    for runtime in ("eager", "torch", "onnx"):
        parts = run(args.policy, runtime, args.cycles)
        cells = [f"{np.percentile(v, 50):.4f} / {np.percentile(v, 99):.4f}" for v in parts.values()]
        print(f"| {runtime} (p50 / p99 ms) | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
