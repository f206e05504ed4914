"""Shared fixtures. Data-backed tests need `make data` (which `make test` runs first); outside CI
they skip with that instruction when it is missing, in CI (CI=true) they fail."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

# the server tests' harness asserts (ServerProcess): rewritten like the tests' own
pytest.register_assert_rewrite("tests.server_harness")

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
SHARED = Path(os.environ.get("ANYACT_SHARED", ROOT.parent / "shared"))


def _need(path: Path, what: str) -> Path:
    if not path.exists():
        msg = f"{what} missing at {path}: run `make data`"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return path


@pytest.fixture(scope="session")
def processed() -> Path:
    return _need(DATA / "processed" / "manifest.json", "processed data").parent


@pytest.fixture(scope="session")
def manifest(processed) -> dict:
    return json.loads((processed / "manifest.json").read_text())


@pytest.fixture(scope="session")
def raw_takes() -> dict[str, Path]:
    """Take file name -> path of the unpacked source BVH."""
    raw = _need(DATA / "raw", "unpacked mocap")
    return {p.name: p for p in raw.rglob("*.bvh")}


@pytest.fixture(scope="session")
def test_take_paths(manifest, raw_takes) -> list[Path]:
    return [raw_takes[t["file"]] for t in manifest["takes"] if t["split"] == "test"]
