"""The repository passes ``ruff check .`` under the configuration in pyproject.toml."""
from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _ruff_command() -> list[str] | None:
    """``python -m ruff`` when the ruff package is importable, else a ``ruff`` executable next to
    the interpreter (a virtual environment's bin/ or Scripts/), else None."""
    if importlib.util.find_spec("ruff") is not None:
        return [sys.executable, "-m", "ruff"]
    bin_dir = Path(sys.executable).parent
    for name in ("ruff", "ruff.exe"):
        if (bin_dir / name).is_file():
            return [str(bin_dir / name)]
    return None


def test_ruff_check_is_clean():
    command = _ruff_command()
    if command is None:
        pytest.skip(f"ruff is not installed for {sys.executable} (pip install ruff)")
    # --no-cache: the check writes nothing into the working tree
    done = subprocess.run([*command, "check", "--no-cache", "."], cwd=REPO, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, f"ruff check . failed (exit {done.returncode}):\n{done.stdout}{done.stderr}"
