"""The perception figure's script runs end to end on a short run (docs/perception.md)."""

from stabletracker.report.perception_plot import perception_run, plot


def test_the_perception_figure_is_written(tmp_path) -> None:
    result, cfg = perception_run(duration_s=1.0)
    assert result.perception is not None and result.perception["detected"].shape == (1, 33)
    path = tmp_path / "fig" / "perception_run.png"
    plot(result, cfg, path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
