"""The parity checks of :mod:`anyact_export.compact`: a candidate graph (e.g. its weights stored
as fp16) against the fp32 original, run by the runtime's own code. :func:`check_parity` picks the
check of the graph's kind (its file name, :data:`CHECKS`):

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
"""
from __future__ import annotations

import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .fp16_storage import CompactError

# the parity bars (see the module docstring); the numbers measured are written to the cards by compact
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


def sibling_dir(graph: Path, kind: str) -> Path:
    """The ``kind`` folder beside the graph's own (models/<kind>), else the installed one."""
    d = graph.resolve().parent.parent / kind
    if d.is_dir():
        return d
    from anyact_runtime.resources import model_path
    return model_path(kind)


def _text_vectors(graph: Path, prompts) -> list[np.ndarray]:
    from anyact_runtime.generation.text import TEXT_DIM, TextEncoder
    enc = TextEncoder(sibling_dir(graph, "text_encoder"))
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
    base = sibling_dir(graph, "base")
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
    gen = BaseGenerator(sibling_dir(graph, "base"))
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
