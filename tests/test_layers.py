"""The layer rule of docs/architecture.md, checked with import-linter (contracts in pyproject.toml):
no upward imports between layers, no circles between sibling modules of any package; and no module
over 400 lines."""

from __future__ import annotations

from pathlib import Path

from importlinter.cli import lint_imports

ROOT = Path(__file__).resolve().parents[1]


def test_the_import_contracts_are_kept(monkeypatch) -> None:
    monkeypatch.chdir(ROOT)  # the contracts are read from the repository's pyproject.toml
    assert lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True) == 0


MAX_MODULE_LINES = 400  # docs/architecture.md: small files, one concern each


def test_no_module_is_over_400_lines() -> None:
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / "stabletracker").rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}  # fmt: skip
    assert not long, f"modules over {MAX_MODULE_LINES} lines: {long}"
