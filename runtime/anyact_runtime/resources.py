"""Where the shipped models and example inputs are: the one resolver every caller uses.

* :func:`models_dir`: ``$ANYACT_MODELS`` if set, else the package data ``anyact_runtime.models``
  (read through :mod:`importlib.resources`). :func:`model_path` names one file in it.
* :func:`examples_dir`: ``$ANYACT_EXAMPLES`` if set, else the package data
  ``anyact_runtime.examples`` (the demo clip and its keypoints, the keypoint files of the
  ``../shared`` clips). :func:`example_path` names one file in it.

Both data packages are the repository's ``models/`` and ``examples/`` folders, mapped into the
package by ``pyproject.toml`` (``[tool.setuptools] package-dir``): a wheel holds them inside
``anyact_runtime/``; the editable install (``pip install -e .``, what ``make`` runs) maps them to
the checkout's folders, so ``make export`` writes straight to what the runtime reads.
Paths returned are real directories (onnxruntime and OpenCV need file names): an install that
keeps the package zipped is refused with a message saying to set the environment variables.
"""
from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from .errors import AnyActError

__all__ = ["MODEL_KINDS", "MODELS_ENV", "EXAMPLES_ENV", "models_dir", "examples_dir", "model_path",
           "example_path"]

MODELS_ENV = "ANYACT_MODELS"
EXAMPLES_ENV = "ANYACT_EXAMPLES"
MODELS_PACKAGE = "anyact_runtime.models"
EXAMPLES_PACKAGE = "anyact_runtime.examples"
# the model folders (each with its graphs and its JSON model card)
MODEL_KINDS = ("base", "condition", "text_encoder", "vfe")


def _data_dir(package: str, env: str, what: str) -> Path:
    value = os.environ.get(env)
    if value:
        path = Path(value).expanduser()
        if not path.is_dir():
            raise AnyActError(f"${env} = {value!r} is not a folder (it should hold the {what})")
        return path
    try:
        root = resources.files(package)
    except ModuleNotFoundError:
        raise AnyActError(f"the {what} are not installed: the package data {package} is missing "
                          f"(reinstall anyact: `pip install anyact-*.whl`, or `pip install -e .` in a "
                          f"checkout; or set ${env} to a folder holding them)") from None
    if not isinstance(root, Path) or not root.is_dir():
        raise AnyActError(f"the {what} ({package}) are not a folder on disk ({root!r}): install the "
                          f"package unzipped, or set ${env} to a folder holding them")
    return root


def models_dir() -> Path:
    """The folder of the shipped models (``base/``, ``condition/``, ``text_encoder/``, ``vfe/``):
    ``$ANYACT_MODELS``, else the installed package data ``anyact_runtime.models``."""
    return _data_dir(MODELS_PACKAGE, MODELS_ENV, "shipped models")


def examples_dir() -> Path:
    """The folder of the shipped example inputs: ``$ANYACT_EXAMPLES``, else the installed package
    data ``anyact_runtime.examples``."""
    return _data_dir(EXAMPLES_PACKAGE, EXAMPLES_ENV, "shipped examples")


def _relative(name: str, what: str) -> str:
    """A relative path inside the folder (no absolute path, no ``..``)."""
    parts = name.replace(os.sep, "/").split("/") if isinstance(name, str) else None
    if not parts or name.startswith(("/", os.sep)) or any(p in ("", ".", "..") for p in parts):
        raise ValueError(f"{what} must be a relative path inside the folder, got {name!r}")
    return name


def model_path(kind: str, name: str | None = None) -> Path:
    """``models_dir() / kind`` (one of :data:`MODEL_KINDS`), or the file ``name`` in it. The
    path may not exist: each loader says what is missing and which command makes it."""
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}; expected one of {MODEL_KINDS}")
    d = models_dir() / kind
    return d if name is None else d / _relative(name, "a model file")


def example_path(name: str) -> Path:
    """The shipped example file ``name`` (``demo_kangaroo.mp4``, ``keypoints/cockatoo.json``)."""
    return examples_dir() / _relative(name, "an example file")
