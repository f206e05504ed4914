"""The one place that creates onnxruntime sessions.

Every graph the runtime runs goes through :func:`session`: sessions are created once per
process and path (cached), with ``intra_op_num_threads=2``, ``inter_op_num_threads=1``,
sequential execution and full graph optimisation, on the CPU provider.
"""
from __future__ import annotations

import threading
from pathlib import Path

import onnxruntime as ort

from .errors import AnyActError

INTRA_OP_THREADS = 2
INTER_OP_THREADS = 1

_lock = threading.Lock()
_cache: dict[str, ort.InferenceSession] = {}


def session_options() -> ort.SessionOptions:
    so = ort.SessionOptions()
    so.intra_op_num_threads = INTRA_OP_THREADS
    so.inter_op_num_threads = INTER_OP_THREADS
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3
    return so


def session(path: str | Path) -> ort.InferenceSession:
    """The process-wide session for an ONNX file (created on first use)."""
    key = str(Path(path).resolve())
    with _lock:
        s = _cache.get(key)
        if s is None:
            if not Path(key).is_file():
                raise AnyActError(f"model graph not found: {path}")
            try:
                s = ort.InferenceSession(key, sess_options=session_options(), providers=["CPUExecutionProvider"])
            except Exception as e:  # onnxruntime raises its own exception types
                raise AnyActError(f"cannot load model graph {path}: {e}") from e
            _cache[key] = s
        return s


def clear_cache() -> None:
    with _lock:
        _cache.clear()
