"""A bug (not a user mistake) is one line naming it and where its traceback went, exit 1."""

from pathlib import Path

import stabletracker.cli.export as export_cmd
from stabletracker.errors import ConfigError


def test_an_internal_error_is_one_line_with_its_traceback_in_a_crash_log(tmp_path, cli, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))

    def broken(args):
        raise RuntimeError("the bug\nsecond line")

    monkeypatch.setattr(export_cmd, "run", broken)
    code, out, err = cli(["export", "--checkpoint", "x.pt", "--onnx", str(tmp_path / "x.onnx")])
    assert code == 1 and out == "" and err.count("\n") == 1, err
    logs = list((tmp_path / "cache" / "stabletracker").glob("crash-*.log"))
    assert len(logs) == 1
    assert err == f"internal error: RuntimeError: the bug (traceback in {logs[0]})\n"
    text = logs[0].read_text()
    assert "Traceback (most recent call last)" in text and "RuntimeError: the bug" in text and "in broken" in text


def test_a_crash_log_that_cannot_be_written_still_gives_one_line(tmp_path, cli, monkeypatch):
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "file"))  # its folder cannot be made
    monkeypatch.setattr(export_cmd, "run", lambda args: 1 / 0)
    code, _, err = cli(["export", "--checkpoint", "x.pt", "--onnx", str(tmp_path / "x.onnx")])
    assert code == 1 and err.startswith("internal error: ZeroDivisionError: division by zero (the traceback "
                                        "could not be written: ") and err.count("\n") == 1, err  # fmt: skip


def test_user_errors_never_reach_the_crash_log(tmp_path, cli, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))

    def mistake(args):
        raise ConfigError("a user mistake")

    monkeypatch.setattr(export_cmd, "run", mistake)
    code, _, err = cli(["export", "--checkpoint", "x.pt", "--onnx", str(tmp_path / "x.onnx")])
    assert (code, err) == (2, "error: a user mistake\n") and not Path(tmp_path / "cache").exists()
