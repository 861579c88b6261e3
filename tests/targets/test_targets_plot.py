"""The shapes figure is written (a smoke test of the docs figure)."""

from stabletracker.targets.plot import main, plot_shapes


def test_plot_shapes_writes_a_png(tmp_path):
    out = plot_shapes(tmp_path / "fig" / "shapes.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert main([]) == 2  # usage error without the output path
