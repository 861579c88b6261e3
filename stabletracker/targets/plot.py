"""Top-view figure of the evaluation shapes 8, B and D.

Usage: ``python -m stabletracker.targets.plot docs/figures/trajectories.png``
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stabletracker.targets.shapes import builtin_shape, shape_geometry  # noqa: E402


def plot_shapes(out_path: str | Path, speed_mps: float = 1.5) -> Path:
    """Draw shapes 8, B, D (equal axes, colour = curvature) to ``out_path``; returns the path."""
    names = ("8", "B", "D")
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 5.2), constrained_layout=True)
    trajectories = [builtin_shape(n, speed_mps, dt_s=0.02) for n in names]
    kappa_max = max(float(tr.curvature_inv_m.max()) for tr in trajectories)
    for ax, name, traj in zip(axes, names, trajectories, strict=True):
        n = int(traj.n_samples[0])
        xy = traj.pos_w[0, :n, :2].double().numpy()
        kappa = traj.curvature_inv_m[0, :n].double().numpy()
        closed = np.vstack([xy, xy[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="0.8", lw=5, zorder=1)
        points = ax.scatter(xy[:, 0], xy[:, 1], c=kappa, s=4, cmap="viridis", vmin=0.0,
                            vmax=kappa_max, zorder=2)  # fmt: skip
        ax.plot(*xy[0], "o", color="tab:red", ms=9, zorder=3, label="start")
        # Direction of travel: an arrow from the start along the first ~0.6 s of motion.
        k = min(int(0.6 / traj.dt_s), n - 1)
        ax.annotate("", xy=xy[k], xytext=xy[0], zorder=4,
                    arrowprops={"arrowstyle": "-|>", "color": "tab:red", "lw": 2})  # fmt: skip
        geo = shape_geometry(name)
        ax.set_title(f'"{name}": length {geo["length_m"]:.1f} m, min radius {geo["min_radius_m"]:.2f} m')
        ax.set_aspect("equal")
        ax.set_xlabel("x east [m]")
        ax.set_ylabel("y north [m]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(points, ax=axes, shrink=0.8, label="curvature [1/m]")
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    """CLI entry: write the figure to the path given as the only argument."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m stabletracker.targets.plot OUT.png", file=sys.stderr)
        return 2
    print(plot_shapes(args[0]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
