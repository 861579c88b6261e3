"""Export a trained policy for onboard use: ONNX with the observation normaliser inside.

The exported graph maps the raw 16-number observation (paper order, SI units) to the
deterministic CTBR action in [-1, 1]^4, batch dimension dynamic. A recurrent actor's graph also
takes its hidden state ``memory`` (batch, memory_dim; zeros to begin, as every reset in training)
and returns the next one, ``next_memory``, which the caller feeds back at the next step.
``export_onnx`` checks the onnxruntime output against torch before it returns.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
import torch

from stabletracker.algorithms.common.networks import GaussianActor
from stabletracker.algorithms.common.policy import LearnedPolicy
from stabletracker.errors import StableTrackerError

ONNX_OPSET = 17


def export_onnx(checkpoint: str | Path, onnx_path: str | Path, check_atol: float = 1e-5) -> float:
    """Write ``onnx_path``; returns the max |onnxruntime - torch| on random observations."""
    actor = LearnedPolicy.load(checkpoint).actor.eval()
    example = {"obs": np.zeros((1, obs_dim_of(actor)), np.float32)}
    if actor.memory_dim:
        example["memory"] = np.zeros((1, actor.memory_dim), np.float32)
    export_module(actor, example, ["action", *(["next_memory"] if actor.memory_dim else [])], onnx_path, batch=True)
    err = max_abs_difference(actor, Path(onnx_path))
    if not err <= check_atol:
        raise StableTrackerError(f"ONNX output differs from torch by {err:.2e} (> {check_atol:.0e})")
    return err


def export_module(module: torch.nn.Module, example: dict[str, np.ndarray], outputs: list[str], onnx_path: str | Path,
                  batch: bool = False, check_atol: float = 1e-5) -> set[str]:  # fmt: skip
    """Write ``module`` called on the named ``example`` inputs as ONNX (the batch dimension of
    every input and output dynamic with ``batch``), checked on the example against torch. Returns
    the names of the inputs the written graph takes: the exporter drops those it never reads (d,
    for a policy trained at a fixed d), and a session refuses a feed that names them."""
    import onnxruntime as ort

    onnx_path = Path(onnx_path)
    onnx_path.parent.mkdir(parents=True, exist_ok=True)
    args = tuple(torch.from_numpy(v) for v in example.values())
    axes = {name: {0: "batch"} for name in [*example, *outputs]} if batch else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
        torch.onnx.export(module, args, str(onnx_path), dynamo=False, opset_version=ONNX_OPSET,
                          input_names=list(example), output_names=outputs, dynamic_axes=axes)  # fmt: skip
    with torch.no_grad():
        want = module(*args)
    want = want if isinstance(want, tuple) else (want,)
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    read = {i.name for i in session.get_inputs()}
    got = session.run(None, {k: v for k, v in example.items() if k in read})
    err = max(float(np.abs(g - w.numpy()).max()) for g, w in zip(got, want, strict=True))
    if not err <= check_atol:
        raise StableTrackerError(f"ONNX output of {onnx_path.name} differs from torch by {err:.2e} "
                                 f"(> {check_atol:.0e})")
    return read


def obs_dim_of(actor: torch.nn.Module) -> int:
    """The observation width an actor takes (16, or 18 for a distance-conditioned one)."""
    return int(actor.norm.mean.shape[0])


def _random_obs(n: int, obs_dim: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    # Spread like real observations: m/s, unit quaternion, rad/s, m, m/s (and m).
    obs = torch.randn(n, obs_dim, generator=g) * 2.0
    q = torch.randn(n, 4, generator=g)
    obs[:, 3:7] = q / q.norm(dim=-1, keepdim=True)
    return obs


def max_abs_difference(actor: GaussianActor, onnx_path: Path, n: int = 256, steps: int = 8) -> float:
    """max |onnxruntime - torch| over ``n`` random observations; for a recurrent actor over
    ``steps`` steps of a sequence, each graph fed its own returned memory (action and memory)."""
    import onnxruntime as ort

    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    if not actor.memory_dim:
        obs = _random_obs(n, obs_dim_of(actor))
        with torch.no_grad():
            ref = actor(obs).numpy()
        return float(np.abs(sess.run(None, {"obs": obs.numpy()})[0] - ref).max())
    err, mem_torch = 0.0, actor.initial_memory(n)
    mem_onnx = mem_torch.numpy()
    for k in range(steps):
        obs = _random_obs(n, obs_dim_of(actor), seed=k)
        with torch.no_grad():
            ref, mem_torch = actor(obs, mem_torch)
        out, mem_onnx = sess.run(None, {"obs": obs.numpy(), "memory": mem_onnx})
        err = max(err, float(np.abs(out - ref.numpy()).max()), float(np.abs(mem_onnx - mem_torch.numpy()).max()))
    return err


def inference_latency(
    checkpoint: str | Path, onnx_path: str | Path | None = None, reps: int = 2000
) -> dict[str, dict[str, float]]:
    """Single-observation latency (median, p99, microseconds) in torch and onnxruntime."""
    actor = LearnedPolicy.load(checkpoint).actor.eval()
    obs = _random_obs(1, obs_dim_of(actor))
    # A recurrent actor's inputs include its hidden state (zeros: the timing does not depend on it).
    args = (obs, actor.initial_memory(1)) if actor.memory_dim else (obs,)
    results: dict[str, dict[str, float]] = {}

    def measure(fn) -> dict[str, float]:
        for _ in range(50):
            fn()
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        arr = np.array(times) * 1e6
        return {"median_us": float(np.median(arr)), "p99_us": float(np.percentile(arr, 99))}

    with torch.inference_mode():
        results["torch"] = measure(lambda: actor(*args))
    if onnx_path is not None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        sess = ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])
        feed = {name: x.numpy() for name, x in zip(("obs", "memory"), args, strict=False)}
        results["onnxruntime"] = measure(lambda: sess.run(None, feed))
    return results
