"""The report package on tiny synthetic inputs that follow the eval/training data contract."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from stabletracker.errors import DataError
from stabletracker.report import build_report
from stabletracker.report import claims as C
from stabletracker.report.load import load_inputs

CAMERA = {"width_px": 640, "height_px": 480, "fx_px": 320.0, "fy_px": 320.0, "hfov_deg": 90.0}
DT = 0.03
T = 50
FIGURES = ("trajectories", "training_curves", "error_curves", "accel", "perspectives", "heatmap", "distance",
           "maneuver")  # fmt: skip
# Per policy: (e_H bias, e_V bias, noise amplitude); ppo loses D at 3 m/s.
STYLE = {"shac": (0.02, 0.03, 0.01), "planner": (0.05, 0.5, 0.06), "ppo": (0.03, 0.05, 0.02)}


def _window_std(x: np.ndarray, n: int = 5) -> float:
    return float(np.lib.stride_tricks.sliding_window_view(x, n).std(axis=-1).mean())


def _stats(rows: list[dict]) -> dict:
    mean = lambda part, m: float(np.mean([r[part][m] for r in rows]))  # noqa: E731
    return {"runs": len(rows), "mae": {m: mean("mae", m) for m in ("e_H", "e_V", "e_d")},
            "std": {m: mean("std", m) for m in ("e_H", "e_V", "e_d")},
            "lost_fraction": float(np.mean([r["lost_fraction"] for r in rows]))}  # fmt: skip


def _speed_profile(traj: str, speed: float, t: np.ndarray) -> np.ndarray:
    if traj == "accel":  # 0.5 -> 4.0 at t = 0.45 s, back to 0.5 at t = 0.9 s, ramps of 3 samples
        up = np.clip((t - 0.45) / 0.09, 0, 1)
        down = np.clip((t - 0.9) / 0.09, 0, 1)
        return 0.5 + 3.5 * up - 3.5 * down
    return np.full_like(t, speed)


def make_eval(folder: Path, suite: str, specs: list[tuple], labels: tuple[str, ...]) -> Path:
    """Fabricate eval.json + one npz per policy for runs (trajectory, speed, distance, perspective)."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    t = DT * np.arange(1, T + 1)
    policies = []
    for label in labels:
        bh, bv, amp = STYLE[label]
        keys = ("e_h", "e_v", "e_d", "lost", "drone_pos_w", "drone_vel_w", "drone_quat_wxyz", "target_pos_w",
                "target_vel_w", "target_cam", "actions", "curvature_inv_m")  # fmt: skip
        arrays = {k: [] for k in keys}
        runs = []
        for traj, speed, dist, persp in specs:
            v = _speed_profile(traj, speed, t)
            heading = 0.0 if traj in ("accel",) else 0.3 * t * speed
            tvel = np.stack([v * np.cos(heading), v * np.sin(heading), np.zeros(T)], -1)
            tpos = np.cumsum(tvel * DT, axis=0) + [0, 0, 1.5]
            ang = np.radians(persp)
            dpos = tpos - dist * np.array([np.cos(ang), np.sin(ang), 0.0]) + [0, 0, 0.1 * speed]
            if traj == "accel" and label == "shac":  # ascend while accelerating, descend while braking
                dpos[:, 2] += 0.1 * np.clip((t - 0.45) / 0.3, 0, 1) - 0.2 * np.clip((t - 0.9) / 0.3, 0, 1)
            scale = 1 + speed + (2.0 if traj == "D" else 0.0)
            e_h = np.clip(bh * scale + amp * scale * rng.standard_normal(T), -1, 1)
            e_v = np.clip(bv * (1 + 0.1 * speed) + amp * scale * rng.standard_normal(T), -1, 1)
            e_d = 0.05 * scale * rng.standard_normal(T) + 0.02 * dist
            lost = np.zeros(T, dtype=bool)
            if label == "ppo" and traj == "D" and speed == 3.0:
                lost[T // 3 :] = True
                e_v[lost] = 1.0
            depth = np.full(T, dist)
            cam = np.stack([e_h * 320 * depth / CAMERA["fx_px"], e_v * 240 * depth / CAMERA["fy_px"], depth], -1)
            pitch = np.radians(2.0) * np.sin(t)
            quat = np.stack([np.cos(pitch / 2), np.zeros(T), np.sin(-pitch / 2), np.zeros(T)], -1)
            for key, val in (("e_h", e_h), ("e_v", e_v), ("e_d", e_d), ("lost", lost), ("drone_pos_w", dpos),
                             ("drone_vel_w", tvel), ("drone_quat_wxyz", quat), ("target_pos_w", tpos),
                             ("target_vel_w", tvel), ("target_cam", cam), ("actions", np.zeros((T, 4))),
                             ("curvature_inv_m", np.abs(np.sin(t)) * (1.0 if traj == "D" else 0.3))):  # fmt: skip
                arrays[key].append(val)
            mae = {"e_H": float(np.abs(e_h).mean()), "e_V": float(np.abs(e_v).mean()), "e_d": float(np.abs(e_d).mean())}
            std = {"e_H": _window_std(e_h), "e_V": _window_std(e_v), "e_d": _window_std(e_d)}
            runs.append({"trajectory": traj, "speed": float(speed), "distance": float(dist),
                         "perspective_deg": float(persp), "duration_s": T * DT, "mae": mae, "std": std,
                         "lost_fraction": float(lost.mean())})  # fmt: skip
        npz = {k: np.stack(v) for k, v in arrays.items()}
        npz.update(t_s=t, trajectory=np.array([s[0] for s in specs]), speed_mps=np.array([s[1] for s in specs], float),
                   distance_m=np.array([s[2] for s in specs], float),
                   perspective_deg=np.array([s[3] for s in specs], float))  # fmt: skip
        np.savez(folder / f"{label}.npz", **npz)
        agg = {"overall": _stats(runs)}
        for key, field in (("per_speed", "speed"), ("per_trajectory", "trajectory"), ("per_distance", "distance"),
                           ("per_perspective", "perspective_deg")):  # fmt: skip
            agg[key] = {str(v): _stats([r for r in runs if r[field] == v]) for v in {r[field] for r in runs}}
        policies.append({"label": label, "policy": f"{label}:policy", "source": f"checkpoints/{label}/policy.pt",
                         "series": f"{label}.npz", "runs": runs, "aggregate": agg})  # fmt: skip
    meta = {"suite": suite, "seed": 0, "dt_s": DT, "duration_s": T * DT, "camera": CAMERA, "policies": policies}
    (folder / "eval.json").write_text(json.dumps(meta))
    return folder


def make_training(folder: Path, algo: str) -> Path:
    folder.mkdir(parents=True)
    lines = ["step,tag,value"]
    for k in range(1, 21):
        step = k * 25600
        lines += [f"{step},reward/mean_per_step,{0.1 + 0.01 * k}", f"{step},charts/agent_steps_per_s,{8000 + k}"]
        if k % 5 == 0:
            lines += [f"{step},eval/reward_per_step,{0.12 + 0.01 * k}", f"{step},eval/abs_e_h,0.1"]
    (folder / "metrics.csv").write_text("\n".join(lines) + "\n21")  # torn last line: run still writing
    cfg = {"task": {"num_scenes": 4, "agents_per_scene": 8, "redraw_every_steps": 1000}, "n_epochs": 5}
    (folder / "config.yaml").write_text(yaml.safe_dump(cfg))
    return folder


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> list[Path]:
    root = tmp_path_factory.mktemp("inputs")
    grid = list(itertools.product(("8", "B", "D"), (0.5, 1.5, 3.0), (3.0, 4.5), (0.0, 90.0)))
    return [
        make_eval(root / "paper", "paper", grid, ("shac", "planner", "ppo")),
        make_eval(root / "accel", "accel", [("accel", 0.5, 3.0, 0.0)], ("shac", "planner")),
        make_eval(root / "maneuver", "maneuver", [("maneuver", 1.5, 3.0, 0.0)], ("shac",)),
        make_training(root / "ppo_quick", "ppo"),
    ]


@pytest.fixture(scope="module")
def report(inputs, tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("report")
    return build_report(inputs, out), out


def _assert_drawn_png(path: Path) -> None:
    """A decodable PNG of a real figure: at least 300 x 200 px and not one flat colour (an empty
    canvas would pass an is_file check)."""
    from PIL import Image

    with Image.open(path) as im:
        assert im.format == "PNG" and im.width >= 300 and im.height >= 200, (path, im.size)
        pixels = np.asarray(im.convert("RGB"))
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 8, path  # axes, lines, text: many colours
    assert (pixels < 128).any() and (pixels > 200).any(), path  # dark ink on a light background


@pytest.mark.slow  # end to end, ~30-50 s here; make test-all runs it
def test_every_figure_written(report, capsys) -> None:
    path, out = report
    for name in FIGURES:
        _assert_drawn_png(out / "figures" / f"{name}.png")
        pdf = (out / "figures" / f"{name}.pdf").read_bytes()
        assert pdf.startswith(b"%PDF-") and b"%%EOF" in pdf[-64:], name
    text = path.read_text()
    for name in FIGURES:
        assert f"(figures/{name}.png)" in text


def test_report_lists_claims_and_tables(report) -> None:
    text = report[0].read_text()
    for claim in ("C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8"):
        assert f"**{claim}**" in text
    assert "## Training runs" in text and "Per speed (runs at d = 3.0 m only)" in text
    # agent-steps/s 8001..8020 logged: median 8010.5, printed whole (round half to even).
    assert "| 8,010 | 32,000 |" in text
    # Fabricated: PPO lost 2/3 of D at 3 m/s, ours is not; the planner sits 0.5 low in the image.
    assert "**C3** PPO fails at 3 m/s on trajectory D (e_V > 1): **holds**" in text
    assert "bias part holds" in text
    assert "**C8** coordinated descent when the target brakes, ascent when it accelerates: **holds**" in text


def test_missing_data_figure_skipped(tmp_path, inputs, capsys) -> None:
    path = build_report([inputs[-1]], tmp_path / "out", formats=("png",))
    printed = capsys.readouterr().out
    assert "skipped figure error_curves:" in printed and "wrote figure training_curves" in printed
    _assert_drawn_png(tmp_path / "out" / "figures" / "training_curves.png")
    assert not (tmp_path / "out" / "figures" / "error_curves.png").exists()  # skipped, not drawn empty
    assert "not testable with these inputs" in path.read_text()


def test_gif(inputs, tmp_path) -> None:
    from stabletracker.report.animation import write_gif
    from stabletracker.report.load import load_inputs as load

    evals, _ = load(inputs[:2])
    path = write_gif(evals, tmp_path / "run.gif", max_frames=4)
    from PIL import Image, ImageChops

    with Image.open(path) as im:  # 4 evenly spaced samples of the T = 50 series: 4 frames, 9 x 4.2 in at 70 dpi
        assert im.format == "GIF" and im.n_frames == 4 and im.size == (630, 294), (im.n_frames, im.size)
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(im.convert("RGB"))
    assert ImageChops.difference(frames[0], frames[-1]).getbbox() is not None  # the drone moves
    assert write_gif([], tmp_path / "none.gif").startswith("no eval output")


def test_user_errors(tmp_path, inputs) -> None:
    with pytest.raises(DataError, match="nope"):
        build_report([tmp_path / "nope"], tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="neither an eval output"):
        load_inputs([tmp_path / "empty"])
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "eval.json").write_text("{not json")
    with pytest.raises(DataError, match="eval.json: not valid JSON"):
        load_inputs([tmp_path / "bad"])
    (tmp_path / "bad" / "eval.json").write_text(json.dumps({"suite": "paper", "dt_s": 0.03, "camera": CAMERA}))
    with pytest.raises(DataError, match="missing key 'policies'"):
        load_inputs([tmp_path / "bad"])


def test_training_run_parsed(inputs) -> None:
    _, (run,) = load_inputs([inputs[-1]])
    assert run.algo == "ppo"  # from the folder name
    assert run.redraw_interval_steps == 1000 * 4 * 8
    assert run.final_step == 20 * 25600  # the torn last line is ignored
    assert len(run.metrics["eval/reward_per_step"][0]) == 4


def test_c1_rule() -> None:
    assert C.c1_central({0.5: (0.02, 0.03), 3.0: (0.09, 0.1)}).verdict == C.HOLDS
    assert C.c1_central({0.5: (0.02, 0.03), 1.5: (0.05, 0.1), 3.0: (0.2, 0.1)}).verdict == C.PARTLY
    assert C.c1_central({0.5: (0.12, 0.03), 3.0: (0.2, 0.1)}).verdict == C.FAILS
    assert C.c1_central({}).verdict == C.UNTESTABLE


def test_c2_rule() -> None:
    v = C.c2_planner(0.5, 0.05, (0.04, 0.06), (0.01, 0.02))
    assert v.verdict == C.HOLDS and "0.500" in v.detail and "x4.000" in v.detail
    assert C.c2_planner(0.5, 0.05, (0.04, 0.03), (0.01, 0.02)).verdict == C.PARTLY  # e_V std only 1.5x
    assert C.c2_planner(0.1, 0.05, (0.01, 0.02), (0.01, 0.02)).verdict == C.FAILS


def test_c3_rule() -> None:
    assert C.c3_ppo_fails((0.95, 0.1), (0.1, 0.0)).verdict == C.HOLDS
    assert C.c3_ppo_fails((0.3, 0.6), (0.95, 0.0)).verdict == C.PARTLY
    assert C.c3_ppo_fails((0.3, 0.1), None).verdict == C.FAILS


def test_c4_rule() -> None:
    assert C.c4_speed_trend({0.5: 0.02, 1.0: 0.03, 2.0: 0.05, 3.0: 0.09}).verdict == C.HOLDS
    assert C.c4_speed_trend({0.5: 0.09, 1.0: 0.05, 2.0: 0.03, 3.0: 0.02}).verdict == C.FAILS
    assert C.c4_speed_trend({0.5: 0.02, 3.0: 0.09}).verdict == C.UNTESTABLE


def test_c5_rule() -> None:
    big_curv = {("8", 1.0): 0.1, ("8", 2.0): 0.12, ("D", 1.0): 0.3, ("D", 2.0): 0.33}
    assert C.c5_curvature(big_curv).verdict == C.HOLDS  # ranges: 0.2 across paths vs 0.025 across speeds
    big_speed = {("8", 1.0): 0.1, ("8", 2.0): 0.4, ("D", 1.0): 0.12, ("D", 2.0): 0.42}
    assert C.c5_curvature(big_speed).verdict == C.FAILS


def test_c6_rule() -> None:
    assert C.c6_best_distance({1.5: 0.2, 3.0: 0.1, 4.5: 0.15}).verdict == C.HOLDS
    assert C.c6_best_distance({1.5: 0.2, 3.0: 0.17, 4.5: 0.15}).verdict == C.PARTLY
    assert C.c6_best_distance({1.5: 0.05, 3.0: 0.1, 4.5: 0.08}).verdict == C.FAILS
    assert C.c6_best_distance({3.0: 0.1}).verdict == C.UNTESTABLE
    # A policy that keeps 3 m whatever d is asked (|e_d| = |d - 3|) only tested the start distance.
    blind = C.c6_best_distance({1.5: 0.2, 3.0: 0.1, 4.5: 0.15}, {1.5: 1.5, 3.0: 0.2, 4.5: 1.5})
    assert blind.verdict == C.PARTLY and "does not fly the asked distance" in blind.detail
    tracks = C.c6_best_distance({1.5: 0.2, 3.0: 0.1, 4.5: 0.15}, {1.5: 0.2, 3.0: 0.2, 4.5: 0.3})
    assert tracks.verdict == C.HOLDS


def test_c7_c8_rules() -> None:
    assert C.c7_accel(0.0, 0.3, 0.4, 0.8).verdict == C.HOLDS
    assert C.c7_accel(0.1, 0.3, 1.0, 1.5).verdict == C.FAILS
    assert C.c7_accel(0.0, 0.3, 0.4, 1.2).verdict == C.PARTLY
    assert C.c8_coordinated(0.1, -0.1, -5.0, 5.0).verdict == C.HOLDS
    assert C.c8_coordinated(-0.1, 0.1, -5.0, 5.0).verdict == C.PARTLY  # opposite senses, but reversed
    assert C.c8_coordinated(0.0, 0.0, 0.0, 0.0).verdict == C.FAILS


def test_recovery_eval_gets_a_start_tilt_table(tmp_path, report) -> None:
    # Runs tagged with their start bank: the report adds a per-start-tilt table with the group
    # means; files without the field (the other inputs) count as level starts and get none.
    folder = make_eval(tmp_path / "recovery", "recovery", [("val0", 1.0, 3.0, 0.0), ("val1", 3.0, 3.0, 180.0)] * 2,
                       ("shac",))  # fmt: skip
    meta = json.loads((folder / "eval.json").read_text())
    runs = meta["policies"][0]["runs"]
    for run, (tilt, lost) in zip(runs, ((45.0, 0.0), (45.0, 0.1), (75.0, 0.5), (75.0, 0.9)), strict=True):
        run["start_tilt_deg"], run["lost_fraction"] = tilt, lost
    (folder / "eval.json").write_text(json.dumps(meta))
    text = build_report([folder], tmp_path / "out").read_text()
    assert "Per start_tilt:" in text and "suite recovery" in text
    rows = [line for line in text.splitlines() if line.startswith("| shac | 45 |") or line.startswith("| shac | 75 |")]
    assert len(rows) == 2
    assert rows[0].split("|")[-3].strip() == "5.000" and rows[1].split("|")[-3].strip() == "70.000"  # lost %
    assert "Per start_tilt" not in report[0].read_text()
