"""fp16 (and fp16 + int8 residual) weight storage for ONNX graphs: the rewrite itself.

:func:`store_fp16` writes the compact graph (compute stays fp32: a ``Cast`` in front of the graph
gives each weight back under its original name), :func:`storage` says how a graph stores its
weights, :func:`fp32_initializers` gives the values a graph computes with. The in-place command
with its model card is :mod:`anyact_export.compact` (its docstring explains the scheme), the
parity checks it runs are :mod:`anyact_export.parity` (its docstring gives their bars).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

MIN_ELEMENTS = 1024
MAX_REL_ERROR = 1e-3         # per tensor: max |fp16 - fp32| / max |fp32| (fp16 rounding is <= 2^-11)
FP16_MAX = 65504.0
STORAGE_KEY = "weights_storage"
FP32, FP16, FP16_INT8 = "fp32", "fp16", "fp16+int8"
STORAGES = (FP16, FP16_INT8)  # what compact tries, in this order
NODE_PREFIX = "fp16_storage_"


class CompactError(RuntimeError):
    """A graph that cannot be rewritten or checked (the message says why)."""


def storage(model: onnx.ModelProto) -> str:
    """How the graph stores its weights: ``fp16`` / ``fp16+int8`` (written by :func:`store_fp16`)
    or ``fp32``."""
    return {p.key: p.value for p in model.metadata_props}.get(STORAGE_KEY, FP32)


def fp32_bytes(model: onnx.ModelProto) -> int:
    return sum(numpy_helper.to_array(t).nbytes for t in model.graph.initializer if t.data_type == TensorProto.FLOAT)


def store_fp16(src: str | Path, dst: str | Path, *, residual: bool = False, min_elements: int = MIN_ELEMENTS,
               max_rel_error: float = MAX_REL_ERROR) -> dict:
    """Write ``src`` to ``dst`` with its large float32 initializers stored as float16, each read
    through a Cast to float32 (compute stays fp32); ``residual``: plus the int8-quantised fp16
    rounding error (see the module docstring). ``dst`` may be ``src``. Returns a report: tensors
    converted, those kept fp32 (and why), bytes before and after."""
    src, dst = Path(src), Path(dst)
    try:
        model = onnx.load(str(src))
    except Exception as e:  # onnx raises DecodeError / OSError
        raise CompactError(f"{src}: not a readable ONNX graph ({e})") from e
    if any(t.data_location == TensorProto.EXTERNAL for t in model.graph.initializer):
        raise CompactError(f"{src}: initializers in external data files are not supported")
    g = model.graph
    inputs = {i.name for i in g.input}
    names = {t.name for t in g.initializer} | {o for n in g.node for o in n.output} | inputs

    def fresh(base: str) -> str:
        name = base
        while name in names:
            name += "_"
        names.add(name)
        return name

    outputs = {o.name for o in g.output}
    keep, new_inits, nodes, kept = [], [], [], []
    renamed: dict[str, str] = {}  # initializer name -> the name its consumers read now
    for t in g.initializer:
        if t.data_type != TensorProto.FLOAT:
            keep.append(t)
            continue
        a = numpy_helper.to_array(t)
        why = None
        if a.size < min_elements:
            why = "small"
        elif t.name in inputs or t.name in outputs:
            why = "also a graph input or output"
        elif not np.isfinite(a).all() or np.abs(a).max() > FP16_MAX:
            why = "outside the fp16 range"
        else:
            h = a.astype(np.float16)
            scale = float(np.abs(a).max())
            err = float(np.abs(h.astype(np.float32) - a).max()) / scale if scale > 0 else 0.0
            if err > max_rel_error:
                why = f"fp16 relative error {err:.1e}"
        if why is not None:
            keep.append(t)
            if why != "small":
                kept.append({"name": t.name, "elements": int(a.size), "why": why})
            continue
        # the fp16 tensor keeps the initializer's name (a reader of weights by name finds every
        # weight); the consumers read the fp32 value under a new name
        i = len(renamed)
        x = t.name
        new_inits.append(numpy_helper.from_array(h, x))
        out = renamed[t.name] = fresh(t.name + "__fp32")
        if not residual:
            nodes.append(helper.make_node("Cast", [x], [out], to=TensorProto.FLOAT, name=f"{NODE_PREFIX}cast_{i}"))
        else:
            r = a - h.astype(np.float32)
            axes = tuple(range(1, a.ndim))
            step = (np.abs(r).max(axis=axes, keepdims=True) / 127.0).astype(np.float32)
            step[step == 0] = 1.0
            lo, sc = fresh(t.name + "__int8"), fresh(t.name + "__int8_scale")
            hi32, lo32, corr = fresh(t.name + "__hi32"), fresh(t.name + "__lo32"), fresh(t.name + "__corr")
            new_inits += [numpy_helper.from_array(np.clip(np.round(r / step), -127, 127).astype(np.int8), lo),
                          numpy_helper.from_array(step, sc)]
            nodes += [helper.make_node("Cast", [x], [hi32], to=TensorProto.FLOAT, name=f"{NODE_PREFIX}cast_{i}"),
                      helper.make_node("Cast", [lo], [lo32], to=TensorProto.FLOAT, name=f"{NODE_PREFIX}lo_{i}"),
                      helper.make_node("Mul", [lo32, sc], [corr], name=f"{NODE_PREFIX}mul_{i}"),
                      helper.make_node("Add", [hi32, corr], [out], name=f"{NODE_PREFIX}add_{i}")]
    before = src.stat().st_size
    if renamed:
        _rename_inputs(g, renamed)
        del g.initializer[:]
        g.initializer.extend(keep + new_inits)
        old = list(g.node)
        del g.node[:]
        g.node.extend(nodes + old)  # the new nodes read initializers only: topological order holds
        props = {p.key: p.value for p in model.metadata_props}
        props[STORAGE_KEY] = FP16_INT8 if residual else FP16
        del model.metadata_props[:]
        for k, v in props.items():
            model.metadata_props.append(onnx.StringStringEntryProto(key=k, value=v))
        onnx.checker.check_model(model)
    tmp = dst.with_name(dst.name + ".tmp")
    onnx.save(model, str(tmp))
    os.replace(tmp, dst)
    return {"storage": storage(model), "converted": len(renamed), "kept_fp32": kept, "bytes_before": before,
            "bytes_after": dst.stat().st_size, "fp32_weight_bytes_left": fp32_bytes(model)}


def _rename_inputs(graph: onnx.GraphProto, renamed: dict[str, str]) -> None:
    """Point every node input (also in subgraphs, which may read outer names) to the new names."""
    for node in graph.node:
        for j, name in enumerate(node.input):
            if name in renamed:
                node.input[j] = renamed[name]
        for attr in node.attribute:
            if attr.type == onnx.AttributeProto.GRAPH:
                _rename_inputs(attr.g, renamed)
            elif attr.type == onnx.AttributeProto.GRAPHS:
                for sub in attr.graphs:
                    _rename_inputs(sub, renamed)


def fp32_initializers(path: str | Path) -> dict[str, np.ndarray]:
    """Every initializer of a graph under its own name, float ones as float32 *as the graph
    computes with them*: for a graph written by :func:`store_fp16` the stored tensors with the
    storage undone (fp16 -> fp32, plus the int8 correction for ``fp16+int8``), exactly the values
    onnxruntime folds them to. For readers of weights by name (recovering torch modules from a
    shipped graph): the same answer for an fp32 graph and its compact copy."""
    model = onnx.load(str(path))
    vals = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    made: dict[str, np.ndarray] = {}
    source: dict[str, str] = {}  # a storage node's output -> the stored initializer it comes from
    for n in model.graph.node:
        if not n.name.startswith(NODE_PREFIX):
            continue
        args = [made[x] if x in made else vals[x] for x in n.input]
        if n.op_type == "Cast":
            made[n.output[0]] = args[0].astype(np.float32)
        elif n.op_type == "Mul":
            made[n.output[0]] = args[0] * args[1]
        elif n.op_type == "Add":
            made[n.output[0]] = args[0] + args[1]
        else:
            raise CompactError(f"{path}: unexpected storage node {n.name} ({n.op_type})")
        source[n.output[0]] = source.get(n.input[0], n.input[0])
    consumed = {x for n in model.graph.node if n.name.startswith(NODE_PREFIX) for x in n.input}
    final = {source[name]: value for name, value in made.items() if name not in consumed}  # weight name -> value
    stored = consumed & vals.keys()  # the fp16 parts (under the weights' names), int8 corrections, scales
    out = {k: v for k, v in vals.items() if k not in stored}
    out.update(final)
    return out
