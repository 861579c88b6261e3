"""File outputs are checked before any work (a calibration, an export, a flight): the folder must
be writable, the path no folder, and a file already there is not overwritten unless --force."""

from pathlib import Path

import pytest

SHIPPED = str(Path(__file__).resolve().parent.parent / "checkpoints" / "shac_quick" / "policy.pt")
COMMANDS = {  # command line with OUTPUT for the file it writes
    "trim": ["trim", SHIPPED, "--output", "OUTPUT"],
    "sim-vehicle": ["sim-vehicle", "--connect", "udpout:127.0.0.1:9", "--result", "OUTPUT"],
    "export": ["export", "--checkpoint", SHIPPED, "--onnx", "OUTPUT"],
    "fly": ["fly", "--policy", SHIPPED, "--connect", "udpin:127.0.0.1:9", "--log", "OUTPUT"],
    "flylog": ["flylog", "no_such_log.jsonl", "--plot", "OUTPUT"],
}


def _argv(command: str, output: Path) -> list[str]:
    return [str(output) if a == "OUTPUT" else a for a in COMMANDS[command]]


def _one_line(code: int, out: str, err: str, fragment: str) -> None:
    assert code == 2 and out == "" and err.count("\n") == 1 and err.startswith("error: "), err
    assert fragment in err, err


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_an_existing_output_file_is_kept_unless_force(tmp_path, cli, command):
    owned = tmp_path / "mine.dat"
    owned.write_text("the user's own file")
    code, out, err = cli(_argv(command, owned))
    _one_line(code, out, err, f"{owned} exists; pass --force to replace it, or choose another path")
    assert owned.read_text() == "the user's own file"


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_an_output_path_that_cannot_be_written_is_refused_first(tmp_path, cli, command):
    (tmp_path / "a_file").write_text("")
    code, out, err = cli(_argv(command, tmp_path / "a_file" / "out.dat"))  # its folder is a file
    _one_line(code, out, err, f"folder {tmp_path / 'a_file'} exists and is not a folder")
    code, out, err = cli(_argv(command, tmp_path / "a_file" / "sub" / "out.dat"))  # cannot be created
    _one_line(code, out, err, "cannot write there (Not a directory)")
    code, out, err = cli(_argv(command, tmp_path))
    _one_line(code, out, err, f"{tmp_path} is a folder; give a file path")


def test_force_replaces_the_file(tmp_path, cli):
    onnx = tmp_path / "p.onnx"
    onnx.write_text("old")
    code, _, err = cli(_argv("export", onnx) + ["--force"])
    assert code == 0 and onnx.stat().st_size > 1000, err


def test_an_evaluation_folder_is_kept_unless_force(tmp_path, cli):
    """eval --out: a folder that already holds an evaluation (its own eval.json or a condition
    suite's) is refused before any run; --force replaces it."""
    (tmp_path / "0_nominal").mkdir()
    (tmp_path / "0_nominal" / "eval.json").write_text("the user's results")
    argv = ["eval", "--policy", "follower", "--duration", "1", "--out", str(tmp_path)]
    code, out, err = cli(argv)
    _one_line(code, out, err, f"--out {tmp_path} already holds an evaluation (eval.json); pass --force")
    assert (tmp_path / "0_nominal" / "eval.json").read_text() == "the user's results"
    code, out, err = cli([*argv, "--force"])
    assert code == 0, err
    assert (tmp_path / "eval.json").exists()
