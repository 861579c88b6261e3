"""The layer rule of docs/architecture.md, checked with import-linter (contracts in pyproject.toml):
no upward imports between layers, no circles between sibling modules of any package."""

from __future__ import annotations

from pathlib import Path

from importlinter.cli import lint_imports

ROOT = Path(__file__).resolve().parents[1]


def test_the_import_contracts_are_kept(monkeypatch) -> None:
    monkeypatch.chdir(ROOT)  # the contracts are read from the repository's pyproject.toml
    assert lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True) == 0
