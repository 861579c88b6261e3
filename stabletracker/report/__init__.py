"""Figures, tables and the paper's claims from evaluation outputs and training runs.

Entry point: :func:`build_report`. Modules: :mod:`load` (the input contract), :mod:`stats`
(shared numbers), :mod:`figures` / :mod:`figures_series` (the figures), :mod:`claims` (the rules),
:mod:`evidence` (measuring them), :mod:`markdown` (report.md).
"""

from __future__ import annotations

from pathlib import Path

from stabletracker.errors import DataError


def build_report(
    inputs: list[Path], out_dir: Path, formats: tuple[str, ...] = ("png", "pdf"), *, gif: bool = False
) -> Path:
    """Read eval output and training run folders, write ``out_dir/figures/*`` and
    ``out_dir/report.md``; returns the path of report.md.

    With ``gif``, also writes ``figures/run.gif`` (top + camera view of one run; slow-ish).
    Prints one line per figure written or skipped (naming the missing data). Raises
    :class:`DataError` for a missing path, an unrecognised folder or a malformed file.
    """
    from stabletracker.report.evidence import check_all
    from stabletracker.report.figures import write_figures
    from stabletracker.report.load import load_inputs
    from stabletracker.report.markdown import write_markdown

    if not inputs:
        raise DataError("no input folders given (eval outputs or training runs)")
    bad = [f for f in formats if f not in ("png", "pdf", "svg")]
    if bad:
        raise DataError(f"unsupported figure format(s) {', '.join(bad)} (png, pdf, svg)")
    evals, trainings = load_inputs([Path(p) for p in inputs])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written, skipped = write_figures(evals, trainings, out_dir / "figures", tuple(formats))
    if gif:
        from stabletracker.report.animation import write_gif

        result = write_gif(evals, out_dir / "figures" / "run.gif")
        if isinstance(result, str):
            print(f"skipped animation run: {result}")
            skipped["run (gif)"] = result
        else:
            print(f"wrote animation run: {result}")
            written["run"] = [result]
    return write_markdown(out_dir, evals, trainings, written, skipped, check_all(evals))


__all__ = ["build_report"]
