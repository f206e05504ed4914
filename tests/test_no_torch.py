"""The runtime never needs torch: every module under anyact_runtime, subpackages included (server/*),
imports in its own fresh interpreter in which torch, torchvision, anyact_training and anyact_export
are made unimportable (a sys.meta_path finder raises ModuleNotFoundError for them, as in a
runtime-only install, and records who asked, so that a swallowed ``try: import torch`` fails too)."""
from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

BLOCKED = ("torch", "torchvision", "anyact_training", "anyact_export")
MARK = "@@no_torch@@ "


ROOT = Path(__file__).resolve().parents[1]


def _declared_packages() -> list[str]:
    """The anyact_runtime.* packages pyproject.toml declares (some live outside the package folder,
    e.g. the data packages anyact_runtime.models / .examples mapped from models/ and examples/)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10: the folder walk alone
        return []
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    return [p for p in cfg.get("tool", {}).get("setuptools", {}).get("packages", []) if p.startswith("anyact_runtime.")]


def _runtime_modules() -> list[str]:
    """Every module of anyact_runtime, found on disk: packages are the folders holding an
    __init__.py, so a new subpackage is picked up without touching this test; packages declared
    in pyproject.toml but mapped from elsewhere are walked from where the import system finds them."""
    spec = importlib.util.find_spec("anyact_runtime")  # locates the package without running it
    assert spec is not None and spec.submodule_search_locations, "anyact_runtime is not installed"
    root = Path(next(iter(spec.submodule_search_locations)))
    mods: list[str] = []

    def walk(folder: Path, prefix: str) -> None:
        for p in sorted(folder.iterdir()):
            if p.is_dir() and (p / "__init__.py").is_file():
                mods.append(f"{prefix}.{p.name}")
                walk(p, f"{prefix}.{p.name}")
            elif p.suffix == ".py" and p.name != "__init__.py":
                mods.append(f"{prefix}.{p.stem}")

    mods.append("anyact_runtime")
    walk(root, "anyact_runtime")
    for pkg in _declared_packages():
        if pkg not in mods:
            sub = importlib.util.find_spec(pkg)
            assert sub is not None and sub.submodule_search_locations, f"{pkg} (pyproject.toml) is not importable"
            mods.append(pkg)
            walk(Path(next(iter(sub.submodule_search_locations))), pkg)
    return mods


MODULES = _runtime_modules()

# Runs in the child interpreter; {module} and {blocked} are filled in below.
CHILD = r'''
import importlib, json, sys, traceback
BLOCKED = frozenset({blocked!r})
MODULE = {module!r}
attempts = []

class _Block:
    """Refuses the blocked packages and records the first frame outside the import machinery."""
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] not in BLOCKED:
            return None
        f, where = sys._getframe(1), "?"
        while f is not None:
            g = f.f_globals.get("__name__", "")
            if not (g.startswith("importlib") or g.startswith("_frozen_importlib")):
                where = "%s (%s:%d)" % (g, f.f_code.co_filename, f.f_lineno)
                break
            f = f.f_back
        attempts.append([name, where])
        raise ModuleNotFoundError("%s is blocked by tests/test_no_torch.py" % name, name=name)

preloaded = sorted(m for m in sys.modules if m.partition(".")[0] in BLOCKED)
sys.meta_path.insert(0, _Block())
error = None
try:
    importlib.import_module(MODULE)
except BaseException:
    error = traceback.format_exc()
loaded = sorted(m for m in sys.modules if m.partition(".")[0] in BLOCKED)
print({mark!r} + json.dumps(dict(preloaded=preloaded, error=error, attempts=attempts, loaded=loaded)))
'''


def _import_in_fresh_interpreter(module: str) -> dict:
    code = CHILD.format(module=module, blocked=BLOCKED, mark=MARK)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith(MARK)]
    assert out.returncode == 0 and lines, f"{module}: child interpreter failed (rc {out.returncode})\n{out.stdout}\n{out.stderr}"
    return json.loads(lines[-1][len(MARK):])


def test_walk_covers_subpackages():
    # the old test used pkgutil.iter_modules, which never saw server/*
    assert "anyact_runtime.server" in MODULES
    assert "anyact_runtime.server.worker" in MODULES and "anyact_runtime.server.app" in MODULES
    assert {"anyact_runtime.generation.generator", "anyact_runtime.motion.motion", "anyact_runtime.cli"} <= set(MODULES)
    for pkg in ("motion", "cue", "geometry", "generation", "vfe", "render", "testing"):
        assert f"anyact_runtime.{pkg}" in MODULES, pkg
    assert len(MODULES) >= 8
    assert len(set(MODULES)) == len(MODULES)
    assert set(_declared_packages()) <= set(MODULES)


@pytest.mark.parametrize("module", MODULES)
def test_runtime_module_imports_without_torch(module):
    r = _import_in_fresh_interpreter(module)
    assert not r["preloaded"], (f"the interpreter already had {r['preloaded']} before any import "
                                "(a .pth hook in the environment?), so this check means nothing here")
    blocked = "".join(f"\n  import {name!r} from {where}" for name, where in r["attempts"])
    assert r["error"] is None, f"{module} does not import without {', '.join(BLOCKED)}:{blocked}\n{r['error']}"
    assert not r["attempts"], f"{module} tried to import blocked packages (even if it coped):{blocked}"
    assert not r["loaded"], f"{module} left {r['loaded']} in sys.modules"
