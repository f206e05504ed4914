"""Store an ONNX graph's large float weights in fewer bytes (compute stays fp32), with a parity check.

    python -m anyact_export.compact models/condition/mask_transformer_cue.onnx   # in place
    make compact-models                                                          # every shipped graph

:func:`~anyact_export.fp16_storage.store_fp16` (:mod:`anyact_export.fp16_storage`) rewrites a
graph: every float32 initializer with at least ``min_elements`` values is stored as float16 under
a new name, and a ``Cast(to=FLOAT)`` node in front of the graph gives back the original name, so
every consumer still reads fp32. onnxruntime's constant folding (the runtime's sessions run with
full graph optimisation) turns each Cast into an fp32 initializer at session creation: the
arithmetic is fp32 on the fp16-rounded weights (bit for bit the same outputs as the fp32 graph
with its weights rounded through fp16), as fast as before. Tensors fp16 cannot hold (|x| > 65504,
or a relative error above ``max_rel_error`` of the tensor's largest magnitude, e.g. values under
fp16's range) stay fp32, as do small tensors (biases, norms: nothing to gain). The graph's
metadata property ``weights_storage`` says how.

The fp16 tensor keeps the initializer's name (its consumers read the Cast's output), so a
reader of weights by name finds every weight; :func:`fp32_initializers` (and
``anyact_training.models.recover``, which reads the same storage nodes) gives the values the graph
computes with, the int8 correction included.

``residual=True`` (storage ``fp16+int8``, 3 bytes a weight instead of 2) also stores the fp16
rounding error, quantised to int8 with one fp32 scale per slice along the first axis, and the
graph adds it back (``Cast(hi) + Cast(lo) * scale``, folded the same way): the weights come
back within 1/254 of the largest rounding error of their slice, some 30-50x closer to fp32 than
fp16 alone. That is for graphs where fp16 alone does not pass the parity check.

:func:`compact` (the command line) works in place: it tries ``fp16``, then ``fp16+int8``, and
keeps the first that passes the parity check of the graph's kind against the fp32 original;
if neither does, the graph stays fp32. The checks run the runtime's own code
(:mod:`anyact_export.parity`, which describes the check of each kind of graph).

Then it updates the model card beside the graph: the entry that holds the graph's sha256
(wherever that card keeps it) gets the new ``bytes``/``sha256`` (the fp32 one is kept as
``fp32_sha256``), ``"weights_storage"`` and, under ``"storage_parity"``, the numbers of every
storage tried. A graph the card records as failing every storage is not checked again
(``--retry``); an export writes a fresh card, so a re-exported graph is.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import onnx

from anyact_runtime.cards import read_card, write_card

from .fp16_storage import (
    FP16_INT8,
    FP32,
    STORAGE_KEY,
    STORAGES,
    CompactError,
    storage,
    store_fp16,
)
from .parity import check_parity, sibling_dir

# ------------------------------------------------------------------------------------------------
# in place, with the card

def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _card_entry(graph: Path, sha: str) -> tuple[Path, dict, dict]:
    """The model card beside ``graph`` and its entry (a dict) that records ``sha``."""
    def find(node):
        if isinstance(node, dict):
            if node.get("sha256") == sha:
                return node
            for v in node.values():
                if (hit := find(v)) is not None:
                    return hit
        elif isinstance(node, list):
            for v in node:
                if (hit := find(v)) is not None:
                    return hit
        return None

    for card_path in sorted(graph.parent.glob("*.json")):
        card = read_card(card_path)
        entry = find(card)
        if entry is not None:
            return card_path, card, entry
    raise CompactError(f"no model card in {graph.parent} records the sha256 of {graph.name} ({sha[:12]}...): "
                       f"the card is stale (re-export the graph) or missing")


def _storages_for(graph: Path, storages: tuple, log) -> tuple:
    """The cue graph holds the base masked transformer's weights, and the runtime takes its u/t
    guidance rows from the base graph when the two agree (BaseGenerator.split_rows_match): so it
    is stored only the way ``base/mask_transformer.onnx`` is (the same weights then come out
    the same), or stays fp32 alongside an fp32 base."""
    if graph.name != "mask_transformer_cue.onnx":
        return storages
    base = sibling_dir(graph, "base") / "mask_transformer.onnx"
    if not base.is_file():
        return storages
    like = storage(onnx.load(str(base), load_external_data=False))
    if like not in storages:
        log(f"{graph}: stays fp32: its base part must be stored like {base} ({like})")
        return ()
    return (like,)


def compact(graph: str | Path, *, check: bool = True, retry: bool = False, storages=STORAGES, log=print,
            **check_kwargs) -> dict:
    """Store ``graph``'s weights in place in the first of ``storages`` whose parity check passes
    (none passing: it stays fp32), and record the outcome in its model card. A graph already
    stored compactly, or one its card records as failing every storage, is left alone
    (``retry`` checks it again). Returns the fields written to the card entry."""
    graph = Path(graph)
    if not graph.is_file():
        raise CompactError(f"{graph}: no such graph")
    current = storage(onnx.load(str(graph), load_external_data=False))
    if current != FP32:
        log(f"{graph}: already stored as {current}, nothing to do")
        return {STORAGE_KEY: current, "unchanged": True}
    old_sha = _sha256(graph)
    card_path, card, entry = _card_entry(graph, old_sha)
    tried = entry.get("storage_parity") or {}
    if not retry and entry.get(STORAGE_KEY) == FP32 and tried and all(v.get("passed") is False for v in tried.values()):
        log(f"{graph}: kept fp32, every storage failed its parity check before ("
            + "; ".join(f"{k}: {_summary(v)}" for k, v in tried.items()) + "); --retry checks again")
        return {STORAGE_KEY: FP32, "unchanged": True}
    storages = _storages_for(graph, tuple(storages), log)
    results: dict[str, dict] = {}
    chosen = FP32
    with tempfile.TemporaryDirectory(prefix="anyact_compact_") as d:
        for mode in storages:
            cand = Path(d) / mode.replace("+", "_") / graph.name
            cand.parent.mkdir()
            t0 = time.perf_counter()
            report = store_fp16(graph, cand, residual=mode == FP16_INT8)
            if not report["converted"]:
                log(f"{graph}: no float weights worth storing as {mode}, left as it is")
                return {STORAGE_KEY: FP32, "unchanged": True}
            log(f"{graph}: {mode}: {report['converted']} tensors, {report['bytes_before'] / 1e6:.1f} -> "
                f"{report['bytes_after'] / 1e6:.1f} MB" + (f"; kept fp32: {report['kept_fp32']}" if report["kept_fp32"] else ""))
            parity = {"passed": None, "check": "skipped (--no-check)"}
            if check:
                parity = check_parity(graph, cand, **check_kwargs)
                parity["seconds"] = round(time.perf_counter() - t0, 1)
            parity["bytes"] = report["bytes_after"]
            results[mode] = parity
            log(f"{graph}: {mode}: parity {({True: 'passed', False: 'FAILED', None: 'not checked'})[parity['passed']]}"
                f" ({_summary(parity)})")
            if parity["passed"] is not False:
                chosen = mode
                tmp = graph.with_name(graph.name + ".tmp")
                shutil.copyfile(cand, tmp)
                os.replace(tmp, graph)
                from anyact_runtime.sessions import clear_cache
                clear_cache()
                break
    if not storages:
        return {STORAGE_KEY: FP32, "unchanged": True}
    if chosen != FP32:
        if "bytes" in entry:
            entry["bytes"] = graph.stat().st_size
        entry["sha256"] = _sha256(graph)
        entry.setdefault("fp32_sha256", old_sha)
        log(f"{graph}: stored as {chosen}")
    else:
        log(f"{graph}: kept fp32 (no storage passed its parity check)")
    fields = {STORAGE_KEY: chosen, "storage_parity": results}
    entry.update(fields)
    write_card(card_path, card)
    log(f"{card_path}: updated")
    return fields


def _summary(parity: dict) -> str:
    keys = ("cases", "sequences_differing", "logits_max_abs_diff", "split_rows_match", "features_max_abs",
            "local_joints_max_abs_mm", "hips_drift_max_per_path", "min_cosine", "max_px_confident",
            "points_over_tolerance", "threshold_flips")
    if parity.get("passed") is None:
        return parity.get("check", "")
    return ", ".join(f"{k} {parity[k]:.3g}" if isinstance(parity[k], float) else f"{k} {parity[k]}"
                     for k in keys if k in parity)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Store ONNX graphs' large float weights as fp16 (or fp16 + an int8 "
                                             "correction), compute fp32, in place where the graph's parity check "
                                             "passes; updates the model cards.")
    ap.add_argument("graphs", nargs="+", type=Path, help="ONNX graphs (e.g. models/condition/mask_transformer_cue.onnx)")
    ap.add_argument("--no-check", action="store_true", help="skip the parity check (not for shipped graphs)")
    ap.add_argument("--retry", action="store_true", help="check again a graph whose card records failed checks")
    ap.add_argument("--storage", choices=STORAGES, action="append",
                    help=f"storages to try, in order (default: {', '.join(STORAGES)})")
    args = ap.parse_args(argv)
    try:
        for g in args.graphs:
            compact(g, check=not args.no_check, retry=args.retry, storages=tuple(args.storage or STORAGES))
    except CompactError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
