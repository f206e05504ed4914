"""The declared markers (pyproject.toml: torch, data, render, browser) are carried by the tests that
need them, so ``-m "not torch"`` and the like select what an install can run. Read with ``ast``:

* torch: a module importing torch / anyact_training / anyact_export at its top level marks itself
  (``pytestmark``); a test importing them in its body carries the mark (or its module does);
* data: a test requesting a fixture of the built data (conftest: ``processed``, ``manifest``,
  ``raw_takes``, ``test_take_paths``) carries the mark;
* render: a test skipping without pyrender (``importorskip("pyrender")``) carries the mark;
* browser: a module importing selenium marks itself.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
TORCH_SIDE = ("torch", "anyact_training", "anyact_export")
DATA_FIXTURES = {"processed", "manifest", "raw_takes", "test_take_paths"}


def _imports(node: ast.AST) -> set[str]:
    out = set()
    for n in ast.walk(node):
        if isinstance(n, ast.Import):
            out |= {a.name.partition(".")[0] for a in n.names}
        elif isinstance(n, ast.ImportFrom) and n.level == 0 and n.module:
            out.add(n.module.partition(".")[0])
        elif (isinstance(n, ast.Call) and getattr(n.func, "attr", None) == "importorskip" and n.args
              and isinstance(n.args[0], ast.Constant)):
            out.add(str(n.args[0].value).partition(".")[0])
    return out


def _marks(decorators) -> set[str]:
    out = set()
    for d in decorators:
        for n in ast.walk(d):
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Attribute) and n.value.attr == "mark":
                out.add(n.attr)
    return out


def _module_marks(tree: ast.Module) -> set[str]:
    for n in tree.body:
        if isinstance(n, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "pytestmark" for t in n.targets):
            return _marks([n.value])
    return set()


def _needs(tree: ast.Module) -> list[tuple[str, str, str]]:
    """(where, what is needed, why) that no mark covers."""
    top = set()
    for n in tree.body:
        if not isinstance(n, (ast.FunctionDef, ast.ClassDef)):
            top |= _imports(n)
    mod = _module_marks(tree)
    missing = []
    if top & set(TORCH_SIDE) and "torch" not in mod:
        missing.append(("module", "torch", f"imports {sorted(top & set(TORCH_SIDE))} at the top"))
    if "selenium" in top and "browser" not in mod:
        missing.append(("module", "browser", "imports selenium"))
    for fn in tree.body:
        if not (isinstance(fn, ast.FunctionDef) and fn.name.startswith("test_")):
            continue
        have = mod | _marks(fn.decorator_list)
        body = _imports(fn)
        if body & set(TORCH_SIDE) and "torch" not in have:
            missing.append((fn.name, "torch", f"imports {sorted(body & set(TORCH_SIDE))}"))
        if "pyrender" in body and "render" not in have:
            missing.append((fn.name, "render", "needs pyrender"))
        args = {a.arg for a in fn.args.args}
        if args & DATA_FIXTURES and "data" not in have:
            missing.append((fn.name, "data", f"requests {sorted(args & DATA_FIXTURES)}"))
    return missing


@pytest.mark.parametrize("path", sorted(TESTS.glob("test_*.py")), ids=lambda p: p.name)
def test_tests_carry_the_markers_they_need(path):
    missing = _needs(ast.parse(path.read_text(encoding="utf-8")))
    assert not missing, f"{path.name}: " + "; ".join(f"{w} needs @pytest.mark.{m} ({why})" for w, m, why in missing)
