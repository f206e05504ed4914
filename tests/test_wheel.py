"""The product installs like a library: the wheel holds the models and the demo example, fits in
100 MB, and, installed into a fresh virtual environment (no system site-packages, the checkout
off sys.path, cwd a temporary folder), `anyact generate`, `generate(video=...)` on the shipped
demo clip and `anyact serve --help` work (and `anyact serve` itself, without the
`[server]` extra, exits 2 naming it). Also the resolver (anyact_runtime.resources) itself.

The fresh environment gets the wheel's runtime dependencies from this test's own environment:
their installed files are linked (or copied) in, with their metadata, and then pip installs the
wheel with --no-index, so pip's resolver checks the wheel's declared dependencies against
exactly those (nothing else, torch included, is importable there). Building copies only what
pyproject.toml names (package folders, readme) to a temporary tree: a stale build/ in the
checkout can neither leak into the wheel nor be written there.
"""
from __future__ import annotations

import hashlib
import importlib.metadata as md
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
import tomllib

from anyact_runtime import resources
from anyact_runtime.errors import AnyActError

ROOT = Path(__file__).resolve().parents[1]
MAX_WHEEL_BYTES = 100 * 10**6
DEMO_CLIP, DEMO_KEYPOINTS = "demo_kangaroo.mp4", "demo_kangaroo_keypoints.json"


# ------------------------------------------------------------------------------------------------
# the resolver (fast)

def test_resolver_finds_the_package_data(monkeypatch):
    monkeypatch.delenv("ANYACT_MODELS", raising=False)
    monkeypatch.delenv("ANYACT_EXAMPLES", raising=False)
    import anyact_runtime.models
    m = resources.models_dir()
    assert m == Path(anyact_runtime.models.__file__).parent and m.is_dir()
    for kind in resources.MODEL_KINDS:
        assert resources.model_path(kind).is_dir(), kind
    assert resources.model_path("base", "base.json").is_file()
    assert resources.example_path(DEMO_CLIP).is_file() and resources.example_path(DEMO_KEYPOINTS).is_file()
    assert resources.examples_dir() == resources.example_path(DEMO_CLIP).parent
    from anyact_runtime.generation.text import DEFAULT_MODEL_DIR
    assert DEFAULT_MODEL_DIR == m / "text_encoder"


def test_resolver_env_overrides_and_errors(monkeypatch, tmp_path):
    monkeypatch.setenv("ANYACT_MODELS", str(tmp_path))
    monkeypatch.setenv("ANYACT_EXAMPLES", str(tmp_path))
    assert resources.models_dir() == tmp_path and resources.model_path("vfe", "human.onnx") == tmp_path / "vfe" / "human.onnx"
    assert resources.example_path("keypoints/cockatoo.json") == tmp_path / "keypoints" / "cockatoo.json"
    from anyact_runtime.generation.generator import BaseGenerator
    with pytest.raises(AnyActError, match="base generator not found"):
        BaseGenerator()
    monkeypatch.setenv("ANYACT_MODELS", str(tmp_path / "nowhere"))
    with pytest.raises(AnyActError, match=r"\$ANYACT_MODELS = .*nowhere.* is not a folder"):
        resources.models_dir()
    with pytest.raises(ValueError, match="unknown model kind"):
        resources.model_path("bases")
    for bad in ("../base/base.json", "/etc/passwd", "", "a//b"):
        with pytest.raises(ValueError, match="relative path"):
            resources.example_path(bad)


def test_resolver_says_what_is_missing(monkeypatch):
    monkeypatch.delenv("ANYACT_MODELS", raising=False)
    monkeypatch.setattr(resources, "MODELS_PACKAGE", "anyact_runtime.no_such_models")
    with pytest.raises(AnyActError, match=r"shipped models are not installed.*pip install -e \..*ANYACT_MODELS"):
        resources.models_dir()


def test_every_caller_uses_the_resolver():
    """No module finds the models or examples by walking up from its own file any more."""
    offenders = []
    for folder in ("runtime", "training", "export"):
        for p in (ROOT / folder).rglob("*.py"):
            text = p.read_text(encoding="utf-8")
            for needle in ("parents[2]", 'ANYACT_MODELS"', 'ANYACT_EXAMPLES"', "def models_dir", "def examples_dir"):
                if needle in text and p.name != "resources.py":
                    offenders.append(f"{p.relative_to(ROOT)}: {needle}")
    assert not offenders, offenders


# ------------------------------------------------------------------------------------------------
# the wheel (slow)

def _build_tree(dst: Path) -> Path:
    """The files pyproject.toml builds from (package folders, readme), without caches."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    dst.mkdir()
    shutil.copy2(ROOT / "pyproject.toml", dst)
    shutil.copy2(ROOT / cfg["project"]["readme"], dst)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for rel in sorted(set(cfg["tool"]["setuptools"]["package-dir"].values())):
        shutil.copytree(ROOT / rel, dst / rel, ignore=ignore, dirs_exist_ok=True)
    return dst


def _closure(requirements: list[str]) -> list[md.Distribution]:
    """The installed distributions the requirements need (no extras), recursively."""
    from packaging.requirements import Requirement
    seen: dict[str, md.Distribution] = {}
    todo = [Requirement(r) for r in requirements]
    while todo:
        req = todo.pop()
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue
        key = req.name.lower().replace("_", "-")
        if key in seen:
            continue
        dist = md.distribution(req.name)
        assert req.specifier.contains(dist.version, prereleases=True), f"{req} but {dist.version} is installed"
        seen[key] = dist
        todo += [Requirement(r) for r in dist.requires or []]
    return list(seen.values())


def _link_in(dist: md.Distribution, site: Path) -> int:
    """Put an installed distribution's files (those inside site-packages) into `site`."""
    base = Path(dist.locate_file("")).resolve()
    n = 0
    for f in dist.files or []:
        src = Path(dist.locate_file(f)).resolve()
        try:
            rel = src.relative_to(base)
        except ValueError:  # console scripts in bin/: not needed
            continue
        if not src.is_file() or "__pycache__" in rel.parts:
            continue
        out = site / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(src, out)
        except OSError:
            shutil.copy2(src, out)
        n += 1
    return n


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(wheel path, venv python, venv bin, timings)."""
    tmp = tmp_path_factory.mktemp("wheel")
    times = {}
    t0 = time.perf_counter()
    tree = _build_tree(tmp / "src")
    cmd = [sys.executable, "-m", "pip", "wheel", str(tree), "--no-deps", "-w", str(tmp / "dist"), "-q"]
    if importlib.util.find_spec("setuptools") is not None:
        cmd.append("--no-build-isolation")  # this environment's setuptools: no download
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ANYACT_MODELS", "ANYACT_EXAMPLES")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=str(tmp), timeout=900)
    assert out.returncode == 0, out.stdout + out.stderr
    (wheel,) = (tmp / "dist").glob("anyact-*.whl")
    times["build_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    with zipfile.ZipFile(wheel) as z:
        meta = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        requires = [line.split(":", 1)[1].strip() for line in z.read(meta).decode().splitlines()
                    if line.startswith("Requires-Dist:")]
    for dist in _closure(requires):
        _link_in(dist, site)
    out = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-index", str(wheel), "-q"],
                         capture_output=True, text=True, env=env, cwd=str(tmp), timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    times["install_s"] = time.perf_counter() - t0
    work = tmp / "work"
    work.mkdir()
    yield wheel, py, venv / "bin", env, work, times
    print("\nwheel test timings: " + ", ".join(f"{k} {v:.1f}" for k, v in times.items()))


@pytest.mark.slow
def test_wheel_holds_the_models_and_fits(installed):
    wheel, *_ = installed
    size = wheel.stat().st_size
    assert size <= MAX_WHEEL_BYTES, f"{wheel.name}: {size / 1e6:.1f} MB > {MAX_WHEEL_BYTES / 1e6:.0f} MB"
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for kind in resources.MODEL_KINDS:
            for f in (resources.models_dir() / kind).iterdir():
                if f.suffix in (".onnx", ".json", ".txt"):
                    arc = f"anyact_runtime/models/{kind}/{f.name}"
                    assert arc in names, arc
                    assert hashlib.sha256(z.read(arc)).hexdigest() == hashlib.sha256(f.read_bytes()).hexdigest(), arc
        for f in (DEMO_CLIP, DEMO_KEYPOINTS):
            assert f"anyact_runtime/examples/{f}" in names
        assert not [n for n in names if n.startswith(("tests/", "data/", "models/", "examples/")) or "__pycache__" in n]


def _run(label, cmd, installed, timeout=600):
    wheel, py, bin_, env, work, times = installed
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=str(work), timeout=timeout)
    times[label] = time.perf_counter() - t0
    assert out.returncode == 0, f"{cmd} -> {out.returncode}\n{out.stdout}\n{out.stderr}"
    return out.stdout


@pytest.mark.slow
def test_installed_package_is_self_contained(installed):
    _, py, _, _, work, _ = installed
    code = ("import json, sys, anyact_runtime\n"
            "from anyact_runtime import resources\n"
            "print(json.dumps({'file': anyact_runtime.__file__, 'models': str(resources.models_dir()),"
            " 'examples': str(resources.examples_dir()), 'path': sys.path,"
            " 'torch': __import__('importlib').util.find_spec('torch') is not None}))")
    info = json.loads(_run("import_s", [str(py), "-c", code], installed))
    venv = str(py.parent.parent)
    for key in ("file", "models", "examples"):
        assert info[key].startswith(venv), info
    assert not [p for p in info["path"] if p and Path(p).resolve().is_relative_to(ROOT)], info["path"]
    assert info["torch"] is False


@pytest.mark.slow
def test_installed_cli_generates(installed):
    _, _, bin_, _, work, _ = installed
    _run("cli_generate_s", [str(bin_ / "anyact"), "generate", "--text", "a person walks forward", "-o", "a.bvh", "--quiet"],
         installed)
    text = (work / "a.bvh").read_text()
    assert text.startswith("HIERARCHY") and "MOTION" in text
    assert "usage" in _run("serve_help_s", [str(bin_ / "anyact"), "serve", "--help"], installed).lower()
    # installed without the [server] extra: `anyact serve` names it and exits 2
    _, _, _, env, _, _ = installed
    out = subprocess.run([str(bin_ / "anyact"), "serve", "--port", "0", "--data", "srv"], capture_output=True,
                         text=True, env=env, cwd=str(work), timeout=120)
    assert out.returncode == 2 and "pip install 'anyact[server]'" in out.stderr, (out.stdout, out.stderr)


@pytest.mark.slow
def test_installed_generate_from_the_shipped_demo_clip(installed):
    _, py, _, _, _, _ = installed
    code = ("import json, anyact_runtime\n"
            "from anyact_runtime.resources import example_path\n"
            f"m = anyact_runtime.generate(video=example_path({DEMO_CLIP!r}), keypoints=example_path({DEMO_KEYPOINTS!r}))\n"
            "print(json.dumps({'frames': m.num_frames, 'fps': m.fps}))")
    res = json.loads(_run("generate_video_s", [str(py), "-c", code], installed).strip().splitlines()[-1])
    assert res == {"frames": 100, "fps": 20.0}  # the 5 s clip at the model's 20 fps
