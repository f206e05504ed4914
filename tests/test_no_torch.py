"""The runtime never imports torch: every module under anyact_runtime, in a fresh interpreter."""
from __future__ import annotations

import pkgutil
import subprocess
import sys

import anyact_runtime


def test_runtime_modules_do_not_import_torch():
    mods = ["anyact_runtime"] + [f"anyact_runtime.{m.name}" for m in pkgutil.iter_modules(anyact_runtime.__path__)]
    code = ("import importlib, sys\n"
            f"for m in {mods!r}: importlib.import_module(m)\n"
            "bad = [m for m in sys.modules if m == 'torch' or m.startswith('torch.')]\n"
            "print(len(bad))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "0", out.stdout + out.stderr
    assert len(mods) >= 8
