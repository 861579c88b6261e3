"""One run's detections, estimate and truth over time, with the realistic sensor (docs/perception.md).

Usage: ``python -m stabletracker.report.perception_plot docs/figures/perception_run.png
[POLICY [TRAJECTORY SPEED_MPS [SENSOR]]]`` (defaults: the shipped policy ``checkpoints/shac_quick``
on 8 at 3 m/s from the front, d = 3 m, 30 s, seed 0, sensor "realistic"). Detections are drawn at
their exposure time (delivery minus the latency).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stabletracker.evaluation.output import EvalResult
from stabletracker.evaluation.policies import load_policy, task_config_for  # noqa: E402
from stabletracker.evaluation.rollout import evaluate  # noqa: E402
from stabletracker.evaluation.spec import RunSpec
from stabletracker.task.perception import PerceptionConfig  # noqa: E402

DEFAULT_POLICY = "checkpoints/shac_quick"


def perception_run(
    policy_name: str = DEFAULT_POLICY, trajectory: str = "8", speed_mps: float = 3.0, sensor: str = "realistic",
    duration_s: float = 30.0,
) -> tuple[EvalResult, PerceptionConfig]:  # fmt: skip
    """The run the figure shows (one run from the front at d = 3 m, seed 0)."""
    policy = load_policy(policy_name)
    cfg = PerceptionConfig.from_spec(sensor)
    task_cfg = task_config_for([policy_name], [policy])
    spec = RunSpec(trajectory, speed_mps, 3.0, 0.0, duration_s)
    return evaluate(policy, [spec], task_cfg, 0, perception=cfg), cfg


def plot(result: EvalResult, cfg: PerceptionConfig, path: Path) -> None:
    p = result.perception
    assert p is not None, "needs a realistic-sensor run"
    t = result.t_s
    det = p["detected"][0]
    t_exp = t - cfg.sensor.latency_steps * result.dt_s
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    for ax, i, name in ((axes[0], 0, "x"), (axes[1], 1, "y")):
        ax.plot(t, result.target_pos_w[0, :, i], "k-", lw=1.5, label="truth")
        ax.plot(t_exp[det], p["detection_pos_w"][0, det, i], ".", ms=3, color="tab:orange", label="detections")
        ax.plot(t, p["est_target_pos_w"][0, :, i], "-", lw=1, color="tab:blue", label="estimate (now)")
        ax.set_ylabel(f"target {name}_W (m)")
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    err = np.linalg.norm(p["est_target_pos_w"][0] - result.target_pos_w[0], axis=-1)
    axes[2].plot(t, err, color="tab:blue", lw=1, label="|estimate - truth|")
    axes[2].plot(t, p["est_pos_std_m"][0], color="tab:green", lw=1, label="filter std (sqrt tr P_pos)")
    axes[2].fill_between(t, 0, 1, where=~det, transform=axes[2].get_xaxis_transform(), color="0.85",
                         label="no detection")  # fmt: skip
    axes[2].set_ylabel("position error (m)")
    axes[2].legend(loc="upper right", fontsize=8, ncol=3)
    axes[3].plot(t, result.e_h[0], lw=1, label="e_H")
    axes[3].plot(t, result.e_v[0], lw=1, label="e_V")
    axes[3].set_ylabel("image error")
    axes[3].set_xlabel("t (s)")
    axes[3].legend(loc="upper right", fontsize=8, ncol=2)
    s = result.specs[0]
    title = f"{s.trajectory} at {s.speed_mps:g} m/s, d = {s.distance_m:g} m: realistic sensor "
    fig.suptitle(title + f"(latency {cfg.sensor.latency_steps} steps, {100 * det.mean():.0f} % of steps detected)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    rest = argv[1:]
    policy = rest[0] if rest else DEFAULT_POLICY
    trajectory, speed = (rest[1], float(rest[2])) if len(rest) >= 3 else ("8", 3.0)
    sensor = rest[3] if len(rest) >= 4 else "realistic"
    result, cfg = perception_run(policy, trajectory, speed, sensor)
    plot(result, cfg, Path(argv[0]))
    print(f"wrote {argv[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
