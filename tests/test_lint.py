"""The lint gate of `make test` (issue 12 §4): ``ruff check .`` with the configuration in
pyproject.toml ([tool.ruff]) reports nothing. Skipped, saying so, where ruff is not installed
(it comes with the [test] extra)."""
from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _ruff() -> list[str] | None:
    if importlib.util.find_spec("ruff") is not None:
        return [sys.executable, "-m", "ruff"]
    exe = shutil.which("ruff")
    return [exe] if exe else None


def test_ruff_clean():
    ruff = _ruff()
    if ruff is None:
        pytest.skip("ruff is not installed (pip install -e '.[test]' brings it): the lint gate did not run")
    out = subprocess.run([*ruff, "check", "--no-cache", "--output-format", "concise", "."], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, ("ruff check . found problems (fix them, or see [tool.ruff] in pyproject.toml):\n"
                                 f"{out.stdout}{out.stderr}")
