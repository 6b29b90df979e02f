"""The static checks run with the suite: each tool from the repository root, configured in
pyproject.toml, must pass (its own report is the failure message)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def run_tool(*args: str) -> None:
    out = subprocess.run([str(BIN / args[0]), *args[1:]], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, f"{' '.join(args)} failed:\n{out.stdout}\n{out.stderr}"


def test_import_contracts() -> None:
    run_tool("lint-imports", "--no-logo", "--no-cache")


def test_ruff() -> None:
    run_tool("ruff", "check", "--no-cache", "src", "tests", "benchmarks", "scripts", "studies")


def test_ruff_format() -> None:
    run_tool("ruff", "format", "--check", "--no-cache", "src", "tests", "benchmarks", "scripts", "studies")


def test_mypy() -> None:
    run_tool("mypy")
