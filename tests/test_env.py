"""CI installs the [train] extra: there, torch-backed tests must run, never skip."""
import importlib.util
import os

import pytest


@pytest.mark.skipif(not os.environ.get("CI"), reason="only CI guarantees the [train] extra")
def test_ci_has_torch():
    assert importlib.util.find_spec("torch") is not None, "CI must install .[train]: torch tests would be skipped"
