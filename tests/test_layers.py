"""Static layer rules for the three packages, read with ``ast`` (no project module is imported).

(a) runtime/anyact_runtime never imports anyact_training or anyact_export, in any form:
    ``import x``, ``from x import y``, relative forms, ``importlib.import_module("x")`` /
    ``__import__`` / ``find_spec`` / ``run_module`` / ``resolve_name`` string literals, and
    ``["-m", "x..."]`` command lines;
(b) anyact_training imports anyact_export only where it does today (KNOWN_TRAINING_TO_EXPORT);
(c) inside anyact_runtime a module imports only its own layer or lower ones (LAYERS), and the import
    graph has no cycle, except the edges in KNOWN_LAYER_EXCEPTIONS;
(d) no module of the three packages reaches into another module's private names (``from x import
    _name``, ``x._name`` on an imported project module, reads and writes), except KNOWN_PRIVATE.

Every import counts, also the lazy ones inside functions: a lazy import is still a dependency.
Each known exception is keyed by file and target (not line numbers, which move with edits), so any
new occurrence elsewhere fails with its file:line. ``python tests/test_layers.py`` prints the graph.
"""
from __future__ import annotations

import ast
import itertools
import warnings
from dataclasses import dataclass
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {
    "anyact_runtime": "runtime/anyact_runtime",
    "anyact_training": "training/anyact_training",
    "anyact_export": "export/anyact_export",
}
TORCH_SIDE = ("anyact_training", "anyact_export")
DYNAMIC_IMPORTERS = {"import_module", "__import__", "find_spec", "run_module", "resolve_name"}

# ---- (b) anyact_training -> anyact_export, as of today: (file, imported module) -----------------
KNOWN_TRAINING_TO_EXPORT = {
    # recover.py rebuilds torch modules from the shipped graphs and checks them with the exporter
    # itself (generator._export, example_inputs; the cue graph's CueMaskGraph / export_cue_graph)
    ("training/anyact_training/models/recover.py", "anyact_export.generator"),
    ("training/anyact_training/models/recover.py", "anyact_export.adapter"),
}

# ---- (c) the runtime's layers, lowest first; a module may import its own layer or lower ----------
LAYERS: list[tuple[str, set[str]]] = [
    # the top-level foundation modules: errors, progress bars, where the models are, their cards, onnxruntime
    # sessions, the strict JSON parser
    ("foundation", {"errors", "progress", "resources", "sessions", "cards", "strict_json"}),
    # motion/: the skeleton, rotations, the Motion type, BVH files, features, edits
    ("motion", {"motion", "motion.*"}),
    # cue/: the Cue and its normalisation, keypoints files, the heads' keypoint sets
    ("cue", {"cue", "cue.*"}),
    # geometry/: the camera model and projection, the JD view set, metrics
    ("geometry", {"geometry", "geometry.*"}),
    # vfe/: video input, tracking (path A), the learned heads and BlazePose (path B), the router
    ("vfe", {"vfe", "vfe.*"}),
    # render/: video writers, the cue overlay, motion previews
    ("render", {"render", "render.*"}),
    # testing/: synthetic test clips and the hard tracking cases (they write through render.writers)
    ("testing", {"testing", "testing.*"}),
    # generation/: text encoder, sampling, windows, refine, the generator (text / cue / video -> Motion)
    ("generation", {"generation", "generation.*"}),
    # the batch server (every module under server/) and `anyact batch` (reuses the server's checks)
    ("server", {"server", "server.*", "batch"}),
    # entry points: the CLI and the package facade (anyact_runtime/__init__.py)
    ("entry", {"cli", ""}),
]

# (importer, imported) edges of anyact_runtime that break the layers or close a cycle, as of today
KNOWN_LAYER_EXCEPTIONS = {
    # Motion.render() imports preview.render lazily, and preview imports Motion: motion -> render,
    # and the only cycle in the graph; kept because Motion.render() is the documented API (the
    # import is lazy, so importing motion never loads the renderer)
    ("anyact_runtime.motion.motion", "anyact_runtime.render.preview"),
}

# ---- (d) reaching into a private name of another module, as of today: (file, module, name) -------
KNOWN_PRIVATE: set[tuple[str, str, str]] = set()


# ---- the reader ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Source:
    path: Path
    rel: str  # path relative to the repository root
    module: str
    is_pkg: bool

    @property
    def package(self) -> str:
        return self.module if self.is_pkg else self.module.rpartition(".")[0]


@dataclass(frozen=True)
class Import:
    src: Source
    line: int
    target: str  # absolute module name (a submodule when `from pkg import sub` names one)
    name: str | None  # the imported attribute for `from target import name`, else None
    how: str

    @property
    def where(self) -> str:
        return f"{self.src.rel}:{self.line}"


@cache
def sources() -> tuple[Source, ...]:
    out = []
    for pkg, folder in PACKAGES.items():
        base = ROOT / folder
        assert (base / "__init__.py").is_file(), f"{base} is not a package"
        for p in sorted(base.rglob("*.py")):
            rel_parts = p.relative_to(base).with_suffix("").parts
            if any(not (base.joinpath(*rel_parts[:i]) / "__init__.py").is_file() for i in range(1, len(rel_parts))):
                continue  # a folder that is not a package (data, static files)
            is_pkg = p.name == "__init__.py"
            parts = [pkg, *rel_parts[:-1]] if is_pkg else [pkg, *rel_parts]
            out.append(Source(p, p.relative_to(ROOT).as_posix(), ".".join(parts), is_pkg))
    return tuple(out)


@cache
def module_names() -> frozenset[str]:
    return frozenset(s.module for s in sources())


@cache
def tree(src: Source) -> ast.Module:
    return ast.parse(src.path.read_text(encoding="utf-8"), filename=str(src.path))


def _absolute(src: Source, level: int, name: str | None) -> str:
    if level == 0:
        return name or ""
    base = src.package.split(".")
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def _dynamic_target(src: Source, node: ast.Call) -> str | None:
    f = node.func
    fname = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
    if fname not in DYNAMIC_IMPORTERS or not node.args:
        return None
    a = node.args[0]
    if not (isinstance(a, ast.Constant) and isinstance(a.value, str)):
        return None
    text = a.value.partition(":")[0]  # resolve_name("pkg.mod:attr")
    dots = len(text) - len(text.lstrip("."))
    return _absolute(src, dots, text[dots:] or None) if dots else text


@cache
def imports(src: Source) -> tuple[Import, ...]:
    mods = module_names()
    out = []
    for node in ast.walk(tree(src)):
        if isinstance(node, ast.Import):
            out += [Import(src, node.lineno, a.name, None, "import") for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(src, node.level, node.module)
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in mods:
                    out.append(Import(src, node.lineno, sub, None, "from-import"))
                else:
                    out.append(Import(src, node.lineno, base, a.name, "from-import"))
        elif isinstance(node, ast.Call):
            t = _dynamic_target(src, node)
            if t:
                out.append(Import(src, node.lineno, t, None, "dynamic"))
        elif isinstance(node, (ast.List, ast.Tuple)):
            els = node.elts
            for i in range(len(els) - 1):
                if (isinstance(els[i], ast.Constant) and els[i].value == "-m"
                        and isinstance(els[i + 1], ast.Constant) and isinstance(els[i + 1].value, str)):
                    out.append(Import(src, node.lineno, els[i + 1].value, None, "python -m"))
    return tuple(out)


def _top(module: str) -> str:
    return module.partition(".")[0]


def _in_package(module: str, pkg: str) -> bool:
    return module == pkg or module.startswith(pkg + ".")


def _of(pkg: str) -> list[Source]:
    return [s for s in sources() if _in_package(s.module, pkg)]


def _report(title: str, lines: list[str], hint: str) -> str:
    return f"{title} ({len(lines)}):\n  " + "\n  ".join(sorted(set(lines))) + f"\n{hint}"


def _stale(kind: str, known: set, used: set) -> None:
    # a known exception that no longer occurs: the list should shrink with it (a warning in pytest's
    # summary, not a failure, so that a fix made elsewhere never breaks this test)
    for k in sorted(known - used):
        warnings.warn(f"{kind}: known exception {k} no longer occurs; remove it from tests/test_layers.py", stacklevel=2)


# ---- (a) -----------------------------------------------------------------------------------------
def test_runtime_never_imports_training_or_export():
    bad = [f"{i.where}: {i.how} {i.target}" + (f" ({i.name})" if i.name else "")
           for s in _of("anyact_runtime") for i in imports(s) if _top(i.target) in TORCH_SIDE]
    assert not bad, _report("anyact_runtime imports the torch-side packages", bad,
                            "the runtime is numpy + onnxruntime + opencv only: move the code, or ship what it needs")


# ---- (b) -----------------------------------------------------------------------------------------
def test_training_imports_export_only_where_it_does_today():
    bad, used = [], set()
    for s in _of("anyact_training"):
        for i in imports(s):
            if _top(i.target) == "anyact_export":
                key = (s.rel, i.target)
                if key in KNOWN_TRAINING_TO_EXPORT:
                    used.add(key)
                else:
                    bad.append(f"{i.where}: {i.how} {i.target}" + (f" ({i.name})" if i.name else ""))
    _stale("training -> export", KNOWN_TRAINING_TO_EXPORT, used)
    assert not bad, _report("new anyact_training -> anyact_export imports", bad,
                            "training must not depend on the exporter; move the shared code down into anyact_training "
                            "(or, if it truly belongs there, add it to KNOWN_TRAINING_TO_EXPORT with a reason)")


# ---- (c) -----------------------------------------------------------------------------------------
def layer_of(module: str) -> int | None:
    rest = module[len("anyact_runtime."):] if module != "anyact_runtime" else ""
    for i, (_, names) in enumerate(LAYERS):
        for n in names:
            if rest == n or (n.endswith(".*") and rest.startswith(n[:-1])):
                return i
    return None


def runtime_graph() -> dict[str, dict[str, list[Import]]]:
    """importer -> imported module -> the import statements (runtime modules only)."""
    g: dict[str, dict[str, list[Import]]] = {}
    runtime = {s.module for s in _of("anyact_runtime")}
    for s in _of("anyact_runtime"):
        g.setdefault(s.module, {})
        for i in imports(s):
            if i.target in runtime and i.target != s.module:
                g[s.module].setdefault(i.target, []).append(i)
    return g


def _find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    color: dict[str, int] = {}
    stack: list[str] = []

    def visit(u: str) -> list[str] | None:
        color[u] = 1
        stack.append(u)
        for v in sorted(g.get(u, ())):
            if color.get(v) == 1:
                return [*stack[stack.index(v):], v]
            if not color.get(v):
                c = visit(v)
                if c:
                    return c
        stack.pop()
        color[u] = 2
        return None

    for u in sorted(g):
        if not color.get(u):
            c = visit(u)
            if c:
                return c
    return None


def test_every_runtime_module_has_a_layer():
    missing = [s.rel for s in _of("anyact_runtime") if layer_of(s.module) is None]
    assert not missing, _report("runtime modules without a layer", missing,
                                "add each to LAYERS in tests/test_layers.py (the lowest layer that holds all it imports)")


def test_runtime_lower_layers_never_import_upper_ones():
    g = runtime_graph()
    bad, used = [], set()
    for u, deps in g.items():
        lu = layer_of(u)
        for v, stmts in deps.items():
            lv = layer_of(v)
            if lu is None or lv is None or lv <= lu:
                continue
            if (u, v) in KNOWN_LAYER_EXCEPTIONS:
                used.add((u, v))
                continue
            bad += [f"{i.where}: {u} ({LAYERS[lu][0]}) imports {v} ({LAYERS[lv][0]})" for i in stmts]
    cyc = _find_cycle({u: {v for v in deps if (u, v) not in KNOWN_LAYER_EXCEPTIONS} for u, deps in g.items()})
    used |= {(u, v) for (u, v) in KNOWN_LAYER_EXCEPTIONS if v in g.get(u, {})}
    _stale("runtime layers", KNOWN_LAYER_EXCEPTIONS, used)
    msg = []
    if bad:
        msg.append(_report("runtime imports against the layers (lowest first: " + " < ".join(n for n, _ in LAYERS) + ")",
                           bad, "move the shared code down, or pass it in; see LAYERS in tests/test_layers.py"))
    if cyc:
        where = [f"{i.where}: {a} imports {b}" for a, b in itertools.pairwise(cyc) for i in g[a][b]]
        msg.append(_report("import cycle " + " -> ".join(cyc), where, "break it (a cycle hides a layer violation)"))
    assert not msg, "\n".join(msg) + "\n" + format_graph()


# ---- (d) -----------------------------------------------------------------------------------------
def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _project(module: str) -> bool:
    return _top(module) in PACKAGES


def private_uses(src: Source) -> list[tuple[int, str, str, str]]:
    """(line, module, private name, how) for every reach into another project module's private names."""
    mods = module_names()
    out = []
    bound: dict[str, str] = {}  # local name -> project module it is bound to (anywhere in the file)
    for i in imports(src):
        if not _project(i.target) or i.target == src.module:
            continue
        if i.name is not None and _private(i.name):
            out.append((i.line, i.target, i.name, f"from {i.target} import {i.name}"))
        # a private module (pkg._impl) is private to its package
        parts = i.target.split(".")
        for k, p in enumerate(parts):
            if _private(p) and not _in_package(src.module, ".".join(parts[:k])):
                out.append((i.line, ".".join(parts[:k]), p, f"{i.how} {i.target}"))
                break
    for node in ast.walk(tree(src)):
        if isinstance(node, ast.Import):
            for a in node.names:
                if _project(a.name):  # `import a.b as x` binds x to a.b; `import a.b` binds a
                    bound[a.asname or _top(a.name)] = a.name if a.asname else _top(a.name)
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(src, node.level, node.module)
            for a in node.names:
                if f"{base}.{a.name}" in mods:
                    bound[a.asname or a.name] = f"{base}.{a.name}"
    for node in ast.walk(tree(src)):
        if not isinstance(node, ast.Attribute):
            continue
        chain, n = [], node
        while isinstance(n, ast.Attribute):
            chain.append(n.attr)
            n = n.value
        if not (isinstance(n, ast.Name) and n.id in bound):
            continue
        mod, path = bound[n.id], [n.id]
        for attr in reversed(chain):  # walk a.b.c down through submodules
            path.append(attr)
            if f"{mod}.{attr}" in mods:
                mod = f"{mod}.{attr}"
                continue
            if _private(attr) and mod != src.module:
                out.append((node.lineno, mod, attr, ".".join(path)))
            break
    return sorted(set(out))


def test_no_reaching_into_private_names():
    bad, used = [], set()
    for s in sources():
        for line, mod, name, how in private_uses(s):
            key = (s.rel, mod, name)
            if key in KNOWN_PRIVATE:
                used.add(key)
            else:
                bad.append(f"{s.rel}:{line}: {how}  ({mod}.{name} is private)")
    _stale("private names", KNOWN_PRIVATE, used)
    assert not bad, _report("reaches into another module's private names", bad,
                            "make the name public (drop the underscore, document it) or add a public function for it")


# ---- printing ------------------------------------------------------------------------------------
def format_graph() -> str:
    g = runtime_graph()
    short = lambda m: m[len("anyact_runtime."):] if m != "anyact_runtime" else "(package)"  # noqa: E731
    rows = []
    for i, (name, _) in enumerate(LAYERS):
        rows.append(f"[{i} {name}]")
        for u in sorted(m for m in g if layer_of(m) == i):
            deps = ", ".join(short(v) + ("!" if (layer_of(v) or 0) > i else "") for v in sorted(g[u]))
            rows.append(f"  {short(u)} -> {deps or '-'}")
    rows += ["[no layer]"] + [f"  {short(u)}" for u in sorted(g) if layer_of(u) is None]
    return "anyact_runtime import graph by layer ('!' = imports an upper layer):\n" + "\n".join(rows)


if __name__ == "__main__":
    print(format_graph())
    for s in sources():
        for line, _mod, _name, how in private_uses(s):
            print(f"private: {s.rel}:{line}: {how}")
    for s in _of("anyact_training"):
        for i in imports(s):
            if _top(i.target) == "anyact_export":
                print(f"training -> export: {i.where}: {i.target} {i.name or ''}")
