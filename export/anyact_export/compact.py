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
if neither does, the graph stays fp32. The checks run the runtime's own code:

* generator graphs (``mask_transformer``, ``residual_transformer``, ``mask_transformer_cue``,
  ``length_estimator``): the runtime's numpy sampling loop with the same seeded draws, several
  prompts (and for the cue graph several cues, among them the shipped demo clip's tracked cue):
  the tokens (lengths) must be identical. The cue graph repeats the base masked transformer's
  weights and the runtime takes two of its three guidance rows from the base graph when both
  agree, so it is only stored the way ``base/mask_transformer.onnx`` is;
* ``decoder``: features, root-relative joints and the hips' path of sampled tokens within
  :data:`DECODER_TOLERANCE`;
* ``text_encoder``: prompt vectors within :data:`TEXT_MIN_COSINE` of the fp32-stored graph's,
  and the tokens they give through the shipped base generator identical;
* keypoint heads (``human``, ``animal``): every confident keypoint within
  :data:`KEYPOINT_TOLERANCE_PX` (frame pixels).

Then it updates the model card beside the graph: the entry that holds the graph's sha256
(wherever that card keeps it) gets the new ``bytes``/``sha256`` (the fp32 one is kept as
``fp32_sha256``), ``"weights_storage"`` and, under ``"storage_parity"``, the numbers of every
storage tried. A graph the card records as failing every storage is not checked again
(``--retry``); an export writes a fresh card, so a re-exported graph is.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import onnx

from .fp16_storage import (
    FP16_INT8,
    FP32,
    STORAGE_KEY,
    STORAGES,
    CompactError,
    storage,
    store_fp16,
)

# the parity bars (see the module docstring); the numbers measured are written to the cards
# decoder: de-normalised features; FK joints relative to the hips; the hips' trajectory (which
# integrates the root velocities): 5 mm + 0.25 % of the distance travelled
DECODER_TOLERANCE = {"features_max_abs": 2e-3, "local_joints_max_abs_mm": 2.0, "hips_drift_mm": 5.0,
                     "hips_drift_per_path": 2.5e-3}
TEXT_MIN_COSINE = 0.99999
KEYPOINT_TOLERANCE_PX = 0.1

PROMPTS = ("a person walks forward", "a person hops forward", "a person waves the right hand",
           "someone runs in a circle", "a person jumps up and down", "a person sits down slowly",
           "a person kicks with the left leg", "a person dances happily")
SEEDS = (0, 1, 2)





# ------------------------------------------------------------------------------------------------
# the rewrite

# ------------------------------------------------------------------------------------------------
# parity checks: the fp32 graph (``graph``) against a candidate, run by the runtime's own code

@contextmanager
def _mirror(graph: Path):
    """A temporary folder mirroring ``graph``'s folder (symlinks, so the runtime's session cache
    shares the unchanged graphs); the caller writes the candidate as ``<folder>/<graph.name>``."""
    with tempfile.TemporaryDirectory(prefix="anyact_compact_") as d:
        d = Path(d)
        for f in graph.parent.iterdir():
            if f.is_file() and f.name != graph.name:
                (d / f.name).symlink_to(f.resolve())
        yield d


def _sibling(graph: Path, kind: str) -> Path:
    """The ``kind`` folder beside the graph's own (models/<kind>), else the installed one."""
    d = graph.resolve().parent.parent / kind
    if d.is_dir():
        return d
    from anyact_runtime.resources import model_path
    return model_path(kind)


def _text_vectors(graph: Path, prompts) -> list[np.ndarray]:
    from anyact_runtime.generation.text import TEXT_DIM, TextEncoder
    enc = TextEncoder(_sibling(graph, "text_encoder"))
    return [np.zeros(TEXT_DIM, np.float32) if p is None else enc.encode([p])[0] for p in prompts]


def _lengths(max_tokens: int) -> list[int]:
    return sorted({max(2, min(max_tokens, round(max_tokens * f))) for f in (0.25, 0.6, 1.0)})


def _token_parity(graph: Path, cand_dir: Path, prompts=PROMPTS + (None,), seeds=SEEDS) -> dict:
    """Text-only sampling (base layer + residual layers): identical tokens for the same draws."""
    from anyact_runtime.generation.generator import BaseGenerator, SampleOptions
    ref, cand = BaseGenerator(graph.parent), BaseGenerator(cand_dir)
    cases = differ = 0
    worst = 0.0
    for vec in _text_vectors(graph, prompts):
        for seed in seeds:
            for n in _lengths(ref.max_tokens):
                a = ref.sample_tokens(vec, n, np.random.default_rng(seed).random, SampleOptions())
                b = cand.sample_tokens(vec, n, np.random.default_rng(seed).random, SampleOptions())
                cases += 1
                differ += int(not np.array_equal(a, b))
                ids = np.where(np.arange(n) % 3 == 0, ref.mask_id, a[:, 0])  # a partly masked sequence
                drops = np.array([0.0, 1.0], np.float32)
                if graph.name.startswith("residual"):
                    la, lb = ref.residual_logits(a, 1, vec, drops), cand.residual_logits(a, 1, vec, drops)
                else:
                    la, lb = ref.mask_logits(ids, vec, drops), cand.mask_logits(ids, vec, drops)
                worst = max(worst, float(np.abs(la - lb).max()))
    return {"check": "text-only sampling, same draws: identical tokens", "cases": cases,
            "prompts": len(prompts), "seeds": list(seeds), "token_lengths": _lengths(ref.max_tokens),
            "sequences_differing": differ, "logits_max_abs_diff": worst, "passed": differ == 0}


def parity_cues(max_tokens: int, downsample: int = 4, fps: float = 20.0, demo: bool = True) -> list:
    """The cues of the cue-graph check: a procedural figure filmed by seeded random cameras at a
    few lengths (with the runtime's default 2D augmentation), and the shipped demo clip's
    tracked cue when ``demo`` (the product's own path)."""
    from anyact_runtime.geometry.projection import project_cue
    from anyact_runtime.testing.synthetic import procedural_figure
    cues = []
    for i, n in enumerate(_lengths(max_tokens)):
        joints = procedural_figure(n * downsample, fps, seed=i)
        cues.append(project_cue(joints, fps, np.random.default_rng(100 + i)))
    if demo:
        from anyact_runtime.cli import DEMO_CLIP, DEMO_KEYPOINTS
        from anyact_runtime.resources import example_path
        from anyact_runtime.vfe.router import extract_cue
        clip = example_path(DEMO_CLIP)
        if clip.is_file() and max_tokens * downsample / fps >= 5.0:  # the clip lasts 5 s
            cues.append(extract_cue(clip, example_path(DEMO_KEYPOINTS))[0])
    return cues


def _cue_parity(graph: Path, cand_dir: Path, prompts=PROMPTS[:6] + (None,), seeds=SEEDS, demo: bool = True) -> dict:
    """Cue-guided sampling (two-scale guidance on the base layer, then the residual layers):
    identical tokens for the same draws, for several cues and prompts."""
    from anyact_runtime.generation.generator import BaseGenerator, SampleOptions
    base = _sibling(graph, "base")
    ref, cand = BaseGenerator(base, cue_model_dir=graph.parent), BaseGenerator(base, cue_model_dir=cand_dir)
    cues = [ref.cue_features(c) for c in parity_cues(ref.max_tokens, ref.downsample, demo=demo)]
    cases = differ = 0
    worst = 0.0
    for vec in _text_vectors(graph, prompts):
        for feat in cues:
            for seed in seeds:
                a = ref.sample_tokens_cue(vec, feat, np.random.default_rng(seed).random, SampleOptions())
                b = cand.sample_tokens_cue(vec, feat, np.random.default_rng(seed).random, SampleOptions())
                cases += 1
                differ += int(not np.array_equal(a, b))
            ids = np.where(np.arange(len(feat) // ref.downsample) % 3 == 0, ref.mask_id, a[:, 0])
            worst = max(worst, float(np.abs(ref.cue_logits(ids, vec, feat) - cand.cue_logits(ids, vec, feat)).max()))
    split = getattr(cand, "split_rows_match", None)
    split = None if split is None else bool(split())  # the runtime's u/t rows from the base graph still hold
    return {"check": "cue-guided sampling, same draws: identical tokens", "cases": cases, "prompts": len(prompts),
            "cues": len(cues), "seeds": list(seeds), "sequences_differing": differ,
            "logits_max_abs_diff": worst, "split_rows_match": split, "passed": differ == 0 and split is not False}


def _length_parity(graph: Path, cand_dir: Path, prompts=PROMPTS + (None,), seeds=tuple(range(20))) -> dict:
    """The sampled motion length (``seconds=None``): identical for the same seeds."""
    from anyact_runtime.generation.generator import BaseGenerator
    ref, cand = BaseGenerator(graph.parent), BaseGenerator(cand_dir)
    cases = differ = 0
    worst = 0.0
    for vec in _text_vectors(graph, prompts):
        for seed in seeds:
            a = ref.estimate_tokens(vec, np.random.default_rng(seed))
            b = cand.estimate_tokens(vec, np.random.default_rng(seed))
            cases += 1
            differ += int(a != b)
        la = ref.length.run(None, {"text": vec[None]})[0]
        lb = cand.length.run(None, {"text": vec[None]})[0]
        worst = max(worst, float(np.abs(la - lb).max()))
    return {"check": "length estimator, same seeds: identical lengths", "cases": cases,
            "sequences_differing": differ, "logits_max_abs_diff": worst, "passed": differ == 0}


def _decoder_parity(graph: Path, cand_dir: Path, prompts=PROMPTS, seeds=SEEDS[:2],
                    tolerance=DECODER_TOLERANCE) -> dict:
    """Sampled tokens (the text-only loop) decoded by both: the features, the root-relative
    joint positions (FK of the features) and the hips' trajectory, which integrates the root
    velocities (so its bar grows with the distance travelled)."""
    from anyact_runtime.generation.generator import BaseGenerator, SampleOptions
    from anyact_runtime.motion.features import FPS, features_to_motion
    ref, cand = BaseGenerator(graph.parent), BaseGenerator(cand_dir)
    feat = local = drift = ratio = 0.0
    cases = 0
    ok = True
    for vec in _text_vectors(graph, prompts):
        for seed in seeds:
            for n in _lengths(ref.max_tokens):
                tokens = ref.sample_tokens(vec, n, np.random.default_rng(seed).random, SampleOptions())
                fa, fb = ref.decode(tokens), cand.decode(tokens)
                ja, jb = features_to_motion(fa, FPS).joints(), features_to_motion(fb, FPS).joints()
                f = float(np.abs(fa - fb).max())
                lo = float(np.abs((ja - ja[:, 1:2]) - (jb - jb[:, 1:2])).max()) * 1000.0
                dr = float(np.abs(ja[:, 1] - jb[:, 1]).max()) * 1000.0
                path = float(np.linalg.norm(np.diff(ja[:, 1, [0, 2]], axis=0), axis=1).sum()) * 1000.0
                feat, local, drift = max(feat, f), max(local, lo), max(drift, dr)
                ratio = max(ratio, dr / max(path, 1.0))
                ok &= (f <= tolerance["features_max_abs"] and lo <= tolerance["local_joints_max_abs_mm"]
                       and dr <= tolerance["hips_drift_mm"] + tolerance["hips_drift_per_path"] * path)
                cases += 1
    return {"check": "decoded features, root-relative joints (FK) and the hips' path of sampled tokens",
            "cases": cases, "features_max_abs": feat, "local_joints_max_abs_mm": local, "hips_drift_max_mm": drift,
            "hips_drift_max_per_path": ratio, "tolerance": dict(tolerance), "passed": bool(ok)}


TEXT_PARITY_PROMPTS = PROMPTS + (
    "a person hops forward on one leg", "walk", "someone waves", "a person crawls on the floor",
    "a man throws a ball", "a woman bows politely", "a person turns around and walks back",
    "a person stumbles and falls", "the person is angry and stomps", "a tired person walks slowly",
    "a kangaroo hops", "a cat beckons", "?", "ok", "jumping jacks", "a person boxes, punching forward")


def _text_parity(graph: Path, cand_dir: Path, prompts=TEXT_PARITY_PROMPTS, min_cosine=TEXT_MIN_COSINE,
                 token_prompts=PROMPTS, seeds=SEEDS) -> dict:
    """Prompt vectors (cosine), then what matters downstream: the tokens the shipped base
    generator samples from them with the same draws."""
    from anyact_runtime.generation.generator import BaseGenerator, SampleOptions
    from anyact_runtime.generation.text import TextEncoder
    ref, cand = TextEncoder(graph.parent), TextEncoder(cand_dir)
    a, b = ref.encode(list(prompts)), cand.encode(list(prompts))
    cos = (a * b).sum(1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    gen = BaseGenerator(_sibling(graph, "base"))
    cases = differ = 0
    for p in token_prompts:
        va, vb = ref.encode([p])[0], cand.encode([p])[0]
        for seed in seeds:
            for n in _lengths(gen.max_tokens):
                ta = gen.sample_tokens(va, n, np.random.default_rng(seed).random, SampleOptions())
                tb = gen.sample_tokens(vb, n, np.random.default_rng(seed).random, SampleOptions())
                cases += 1
                differ += int(not np.array_equal(ta, tb))
    return {"check": "prompt vectors (cosine to the fp32-stored graph's) and the base generator's tokens from "
                     "them, same draws", "prompts": len(prompts), "min_cosine": float(cos.min()),
            "max_abs_diff": float(np.abs(a - b).max()), "bar": min_cosine, "cases": cases,
            "sequences_differing": differ, "passed": bool(cos.min() >= min_cosine and differ == 0)}


def parity_frames(limit: int = 40) -> list[np.ndarray]:
    """BGR frames for the keypoint-head check: the shipped demo clip (an animal-like rig) and a
    procedural figure rendered by the runtime's synthetic renderer (a person), ``limit`` each."""
    from anyact_runtime.cli import DEMO_CLIP
    from anyact_runtime.resources import example_path
    from anyact_runtime.testing.synthetic import procedural_figure, render_clip
    from anyact_runtime.vfe.video import iter_frames
    frames = []
    clip = example_path(DEMO_CLIP)
    if clip.is_file():
        frames += [f for _, f in iter_frames(clip, stop=limit)]
    with tempfile.TemporaryDirectory(prefix="anyact_compact_") as d:
        rendered = render_clip(procedural_figure(limit, 20.0), Path(d) / "figure.mp4", seed=3)
        frames += [f for _, f in iter_frames(rendered.path, stop=limit)]
    return frames


def _keypoint_parity(graph: Path, cand_dir: Path, frames=None, tolerance_px=KEYPOINT_TOLERANCE_PX) -> dict:
    """Both heads on the same crops (the whole frame, then the fp32 head's refined box): the
    confident keypoints (either graph >= the runtime's threshold) in frame pixels."""
    import cv2

    from anyact_runtime.vfe.heads import THRESHOLD, KeypointHead, decode_heatmaps, letterbox
    kind = graph.stem
    ref, cand = KeypointHead(kind, graph.parent), KeypointHead(kind, cand_dir)
    frames = parity_frames() if frames is None else frames
    px = px_all = conf_err = 0.0
    flips = points = over = 0

    def run(head, rgb, box):
        crop, back = letterbox(rgb, box, head.size)
        pts, conf = decode_heatmaps(head.heatmaps(crop[None])[0], head.stride)
        return pts @ back[:, :2].T + back[:, 2], conf

    for frame in frames:
        rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
        h, w = rgb.shape[:2]
        boxes = [(w / 2, h / 2, max(w, h))]
        refined = ref._box(*run(ref, rgb, boxes[0]), THRESHOLD, w, h)
        if refined is not None:
            boxes.append(refined)
        for box in boxes:
            (pa, ca), (pb, cb) = run(ref, rgb, box), run(cand, rgb, box)
            ok = (ca >= THRESHOLD) | (cb >= THRESHOLD)
            d = np.linalg.norm(pa - pb, axis=1)
            px_all = max(px_all, float(d.max()))
            if ok.any():
                px = max(px, float(d[ok].max()))
                over += int((d[ok] > tolerance_px).sum())
            conf_err = max(conf_err, float(np.abs(ca - cb).max()))
            flips += int(((ca >= THRESHOLD) != (cb >= THRESHOLD)).sum())
            points += int(ok.sum())
    return {"check": "keypoints in frame pixels on the demo clip and a rendered figure (same crops)",
            "frames": len(frames), "confident_points": points, "max_px_confident": px, "max_px_all": px_all,
            "points_over_tolerance": over, "max_conf_diff": conf_err, "threshold_flips": flips,
            "tolerance_px": tolerance_px,
            "passed": px <= tolerance_px and flips == 0}


CHECKS = {
    "mask_transformer.onnx": _token_parity,
    "residual_transformer.onnx": _token_parity,
    "mask_transformer_cue.onnx": _cue_parity,
    "length_estimator.onnx": _length_parity,
    "decoder.onnx": _decoder_parity,
    "text_encoder.onnx": _text_parity,
    "human.onnx": _keypoint_parity,
    "animal.onnx": _keypoint_parity,
}


def check_parity(graph: str | Path, candidate: str | Path, **kwargs) -> dict:
    """Compare ``candidate`` (e.g. the fp16-stored graph) with ``graph`` using the check of the
    graph's kind (its file name, see :data:`CHECKS`); ``kwargs`` go to that check (smaller case
    sets in tests). Returns the numbers and ``passed``."""
    graph, candidate = Path(graph), Path(candidate)
    check = CHECKS.get(graph.name)
    if check is None:
        raise CompactError(f"{graph}: no parity check for this graph (known: {', '.join(CHECKS)})")
    from anyact_runtime.sessions import clear_cache
    with _mirror(graph) as d:
        (d / graph.name).symlink_to(candidate.resolve())
        try:
            return check(graph, d, **kwargs)
        finally:
            clear_cache()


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
        card = json.loads(card_path.read_text())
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
    base = _sibling(graph, "base") / "mask_transformer.onnx"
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
    card_path.write_text(json.dumps(card, indent=1))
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
