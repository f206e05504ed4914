"""`make eval`: motion condition learning on held-out test takes.

Each test take is projected by a seeded random camera (training augmentation off) into a cue;
every method generates from the take's first caption (and the cue), with the same seed, through
the same torch sampling loop (anyact_training.models.reference, identical to the runtime's numpy loop
by the parity tests) and the tokenizer's decoder. Reported per method: JD-Min (100 views), and
Jitter / FSR / FFL / FSD plus their ratios to method (a) (the R-metrics); and the rhythm check
(dominant frequency of the generated sparse joints in the best JD view vs the cue's, within
10%) on periodic takes (walk, run, wave).

Methods: (a) text-only base; (b) 2D-LA (full, the shipped adapter); (b') the full method under the
ablation protocol; (c) without L_3D; (d) without 3D-GA; (e) without L_O; (f) 3D-GA frozen in
stage 2; (g) 3D-LA fed ground-truth 3D (upper bound). The ablation protocol (`make
train-ablations`) is a short stage 2 from the one shared stage-1 run, so (c)-(f) compare with (b'),
not with (b). Methods whose checkpoint is missing are reported as missing, never silently skipped.
Row (gt) is the test take itself against its own cue (the floor a perfect motion reaches: the cue's
perspective camera is not among the 100 orthographic views). ``--refine S`` / ``--cleanup SIGMA``
add each method after the runtime's post-processes as rows of their own ('+refine', '+cleanup';
the clean-up rows include text-only, cleaned the same way).

    python -m anyact_training.eval.condition [--takes 100] --out results/condition.md
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from anyact_runtime.cue.cue import normalize_local_3d, normalized
from anyact_runtime.cue.layout import NUM_CUE_JOINTS, TOKEN_STRIDE, condition_rows
from anyact_runtime.generation.cleanup import clean_motion
from anyact_runtime.generation.refine import refine_to_cue
from anyact_runtime.geometry.metrics import compute_metrics, dominant_frequency
from anyact_runtime.geometry.projection import AugmentParams, project_cue
from anyact_runtime.geometry.views import JD_VIEWS, orthographic_view_project
from anyact_runtime.motion.features import FPS, features_to_motion
from anyact_runtime.motion.skeleton import CUE_JOINT_INDICES

from ..common import FeatureSet
from ..data.tokens import embed_texts
from ..models.reference import reference_tokens
from ..stages.train_adapters import AdapterBundle
from .paired import describe, paired_difference

METHODS = {
    "a": ("text-only base", None),
    "b0": ("2D-LA as shipped in models/condition", "onnx:condition/mask_transformer_cue.onnx"),  # under --models
    "b": ("2D-LA (full method)", "adapter2"),
    "b'": ("2D-LA, ablation protocol", "adapter2_short"),
    "c": ("without L_3D", "adapter2_no_l3d"),
    "d": ("without 3D-GA", "adapter2_no_ga"),
    "e": ("without L_O", "adapter2_no_lo"),
    "f": ("3D-GA frozen in stage 2", "adapter2_ga_frozen"),
    "g": ("3D-LA fed ground-truth 3D (upper bound)", "adapter1"),
}
PERIODIC = ("walk", "run", "wave")
NEUTRAL = "a person moves"


def load_frozen_base(models: Path):
    """The frozen base (masked + residual transformers, decoder), recovered exactly from the
    shipped graphs (`recover.py`), and the feature mean / std the decoder works in."""
    from ..models.recover import decoder_from_onnx, mask_transformer_from_onnx, residual_transformer_from_onnx
    base = mask_transformer_from_onnx(models / "base" / "mask_transformer.onnx").eval()
    residual = residual_transformer_from_onnx(models / "base" / "residual_transformer.onnx").eval()
    tok, mean, std = decoder_from_onnx(models / "base" / "decoder.onnx")
    for p in list(base.parameters()) + list(residual.parameters()):
        p.requires_grad_(False)
    return base, residual, tok, mean, std


def _method(key: str) -> str:
    """The method of a row key: '(b0+refine+cleanup)' -> 'b0'."""
    return key.split("+")[0]


def _label(key: str, args) -> str:
    if key == "gt":
        return "the test take itself (ground truth, reference)"
    base, *post = key.split("+")
    label = "text-only base, true caption (reference)" if base == "a_caption" else METHODS[base][0]
    for p in post:
        label += (f" + cue-fit refinement {args.refine:g} (post-process)" if p == "refine"
                  else f" + clean-up filter {args.cleanup:g} (post-process)")
    return label


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/processed"))
    ap.add_argument("--models", type=Path, default=Path("models"), help="the shipped frozen base (and session-2 2D-LA)")
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--takes", type=int, default=100)
    ap.add_argument("--source", default="bandai", help="test takes of this data source only (the in-distribution set)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("results/condition.md"))
    ap.add_argument("--methods", default=None, help="comma-separated subset, e.g. b,g (default: all; (a) always runs)")
    ap.add_argument("--cue-scale", type=float, default=2.0, help="the cue guidance scale (the runtime's default 2)")
    ap.add_argument("--cue-cond-scale", type=float, default=4.0,
                    help="the text guidance scale of the cue methods (the runtime's default 4; (a) has --text-cond-scale)")
    ap.add_argument("--text-cond-scale", type=float, default=4.0,
                    help="the text guidance scale of the text-only rows (a) (the runtime's default 4)")
    ap.add_argument("--cue-first", action="store_true",
                    help="cue-first guidance: rows u, uc (cue, no text), tc; u + cue_scale (uc - u) + cond_scale (tc - uc)")
    ap.add_argument("--prompt", choices=["caption", "neutral", "none"], default="caption",
                    help="neutral: every method gets 'a person moves', none: no text (the unconditional vector, "
                         "generate(text=None)); with either, (a) with the true caption is added as the reference")
    ap.add_argument("--refine", type=float, default=0.0,
                    help="also report each cue method with the cue-fit refinement (anyact_runtime.generation.refine) at this "
                         "strength, as its own row '(k)+refine' (0: off)")
    ap.add_argument("--cleanup", type=float, default=0.0,
                    help="also report every method (text-only included) after the clean-up filter "
                         "(anyact_runtime.generation.cleanup) of this sigma in frames, as rows '(k)+cleanup' (0: off)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    base, residual, tok, fmean, fstd = load_frozen_base(args.models)
    fs = FeatureSet(args.data, "test", fmean, fstd)
    adapters, missing, trained = {}, [], {"a": "-", "a_caption": "-"}
    wanted = set(args.methods.split(",")) if args.methods else set(METHODS)
    for key, (_, run) in METHODS.items():
        if run is None or key not in wanted:
            continue
        if run.startswith("onnx:"):
            from ..models.recover import cue_adapter_from_onnx
            path = args.models / run[5:]
            if not path.exists():
                missing.append(f"({key}) {METHODS[key][0]}: {path} missing")
                continue
            adapters[key] = cue_adapter_from_onnx(path, base)
            trained[key] = "shipped graph"
            continue
        path = args.runs / run / "best.pt"
        if not path.exists():
            missing.append(f"({key}) {METHODS[key][0]}: {path} missing")
            continue
        s = torch.load(path, map_location="cpu", weights_only=False)
        b = AdapterBundle(base, s["config"]["stage"], s["config"]["ablation"])
        b.load_state_dict(s["model"])
        adapters[key] = b.local.eval()
        trained[key] = f"stage {s['config']['stage']}: {s['config']['args']['steps']} (best {s['step']})"
    pool = [i for i in range(len(fs)) if fs.info[fs.names[i]].get("source", "bandai") == args.source]
    rng = np.random.default_rng(args.seed)
    order = [pool[j] for j in rng.permutation(len(pool))[: args.takes]]
    keys = ["a"] + (["a_caption"] if args.prompt != "caption" else []) + [k for k in METHODS if k in adapters]
    refined = [k for k in keys if k not in ("a", "a_caption")] if args.refine > 0 else []
    learned = keys + [f"{k}+refine" for k in refined]
    cleaned = [f"{k}+cleanup" for k in learned] if args.cleanup > 0 else []
    rows = {k: [] for k in ["gt"] + learned + cleaned}  # (a) and the take itself (gt), the references, always
    rhythm = {k: [] for k in rows}
    texts = sorted({c for i in order for c in fs.info[fs.names[i]]["captions"][:1]} | {NEUTRAL})
    vec = dict(zip(texts, embed_texts(texts)))
    vec[None] = np.zeros_like(vec[NEUTRAL])  # no text: the unconditional vector (TextEncoder.unconditional)
    for count, i in enumerate(order):
        name = fs.names[i]
        info = fs.info[name]
        n_tok = min(len(fs.take(i)) // TOKEN_STRIDE, base.c.max_tokens)
        frames = TOKEN_STRIDE * n_tok
        gt = features_to_motion((fs.take(i) * fs.std + fs.mean)[:frames])
        gj = gt.joints()
        cue = project_cue(gj, FPS, np.random.default_rng([args.seed, count]), augment=AugmentParams.none())
        cj, cm = normalized(cue)
        feat2d = condition_rows(cj, cm)
        l3, m3 = normalize_local_3d(gj[:, list(CUE_JOINT_INDICES)], np.ones((frames, NUM_CUE_JOINTS), bool))
        feat3d = condition_rows(l3, m3).astype(np.float32)
        caption = info["captions"][0]
        periodic = any(info["content"].startswith(p) for p in PERIODIC)
        cue_f = dominant_frequency(cj.reshape(frames, -1), FPS) if periodic and frames >= 2 * FPS / 0.3 else None
        rows["gt"].append(compute_metrics(gj, FPS, cj, cm))
        for key in keys:
            draws = np.random.default_rng([args.seed, count, 7])
            text = vec[caption if (args.prompt == "caption" or key == "a_caption") else NEUTRAL if args.prompt == "neutral"
                       else None]
            kw = {"cond_scale": args.text_cond_scale}
            if key not in ("a", "a_caption"):
                kw = {"adapter": adapters[key], "cue": feat3d if key == "g" else feat2d, "cue_scale": args.cue_scale,
                      "cond_scale": args.cue_cond_scale, "cue_first": args.cue_first}
            tokens = reference_tokens(base, residual, text, n_tok, draws.random, **kw)
            with torch.no_grad():
                out = tok.decode(torch.from_numpy(tokens)[None])[0].numpy() * fs.std + fs.mean
            motion = features_to_motion(out)
            variants = [(key, motion)]
            if key in refined:
                variants.append((f"{key}+refine", refine_to_cue(motion, cj, cm, args.refine)[0]))
            if args.cleanup > 0:
                variants += [(f"{row}+cleanup", clean_motion(m, args.cleanup)[0]) for row, m in list(variants)]
            for row, m in variants:
                joints = m.joints()
                met = compute_metrics(joints, FPS, cj, cm)
                rows[row].append(met)
                if cue_f is not None:
                    yaw, pitch = JD_VIEWS[met["jd_min_view"]]
                    proj = orthographic_view_project(joints[:, list(CUE_JOINT_INDICES)] - joints[:, [1]], yaw, pitch)
                    gen_f = dominant_frequency(proj.reshape(frames, -1), FPS)
                    rhythm[row].append(abs(gen_f - cue_f) <= 0.1 * cue_f)
        print(f"{count + 1}/{len(order)} {name}", flush=True)
    summary = {}
    for key, mets in rows.items():
        mean = {m: float(np.mean([r[m] for r in mets])) for m in ("jd_min", "jitter", "fsr", "ffl", "fsd")}
        mean["rhythm_share"] = float(np.mean(rhythm[key])) if rhythm[key] else float("nan")
        mean["rhythm_cases"] = len(rhythm[key])
        summary[key] = mean
    a = summary["a"]
    prompt_note = ("the take's first caption" if args.prompt == "caption"
                   else (repr(NEUTRAL) if args.prompt == "neutral" else "no text") + " for every method but (a_caption)")
    lines = ["# Motion condition learning — evaluation\n",
             f"Command: `python -m anyact_training.eval.condition --takes {args.takes} --seed {args.seed}"
             f"{' --methods ' + args.methods if args.methods else ''}"
             f"{f' --cue-scale {args.cue_scale:g}' if args.cue_scale != 2 else ''}"
             f"{f' --cue-cond-scale {args.cue_cond_scale:g}' if args.cue_cond_scale != 4 else ''}"
             f"{f' --text-cond-scale {args.text_cond_scale:g}' if args.text_cond_scale != 4 else ''}"
             f"{' --cue-first' if args.cue_first else ''}"
             f"{' --prompt ' + args.prompt if args.prompt != 'caption' else ''}"
             f"{f' --refine {args.refine:g}' if args.refine else ''}"
             f"{f' --cleanup {args.cleanup:g}' if args.cleanup else ''}` "
             f"({len(order)} {args.source} test takes, seeded camera, augmentation off, same seed per method; "
             f"prompt: {prompt_note}; guidance of the cue methods: cond_scale {args.cue_cond_scale:g}, "
             f"cue_scale {args.cue_scale:g}; "
             f"the frozen base recovered from models/base).\n",
             "| method | steps | JD-Min | JD-Min / (a) | Jitter | R-Jitter | FSR | R-FSR | FFL | R-FFL | FSD | R-FSD | "
             "rhythm within 10% |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, s in summary.items():
        r = lambda m, s=s: s[m] / a[m] if a[m] > 0 else float("nan")  # noqa: E731
        lines.append(f"| ({key}) {_label(key, args)} | {trained.get(_method(key), '-')} | "
                     f"{s['jd_min']:.4f} | {r('jd_min'):.3f} | "
                     f"{s['jitter']:.2f} | {r('jitter'):.3f} | "
                     f"{s['fsr']:.4f} | {r('fsr'):.3f} | {s['ffl']:.4f} | {r('ffl'):.3f} | {s['fsd']:.4f} | {r('fsd'):.3f} | "
                     + (f"{s['rhythm_share']:.2f} ({s['rhythm_cases']}) |" if s['rhythm_cases'] else "- |"))
    if args.cleanup > 0:
        lines.append("\nWith the clean-up filter on every row (R-Jitter against (a+cleanup), the text-only base cleaned "
                     "the same way): " + ", ".join(f"({k}) {summary[k]['jitter'] / summary['a+cleanup']['jitter']:.3f}"
                                         for k in cleaned if k != "a+cleanup"))
    if args.prompt != "caption":
        ref = summary["a_caption"]["jd_min"]
        what = "neutral prompt" if args.prompt == "neutral" else "no text"
        lines.append(f"\nCue + {what} against text-only with the true caption (target <= 0.8): " + ", ".join(
            f"({k}) {summary[k]['jd_min'] / ref:.3f}" for k in summary if k not in ("gt", "a", "a_caption")
            and not k.startswith(("a+", "a_caption+"))))
    paired = {}
    if "b0" in rows:  # every other cue method against the shipped graph, take by take
        for k in rows:
            if k not in ("gt", "a", "a_caption", "b0") and "+" not in k:  # the learned rows (no post-process)
                paired[k] = paired_difference([r["jd_min"] for r in rows[k]], [r["jd_min"] for r in rows["b0"]])
                lines.append("\nPaired over takes: " + describe(paired[k], k, "b0"))
    for m in missing:
        lines.append(f"\nMissing: {m}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    per_take = {k: [r["jd_min"] for r in v] for k, v in rows.items()}
    guidance = {"cond_scale": args.cue_cond_scale, "cue_scale": args.cue_scale}
    args.out.with_suffix(".json").write_text(json.dumps({"summary": summary, "trained": trained, "missing": missing,
                                                         "paired_vs_b0": paired, "jd_min_per_take": per_take,
                                                         "guidance": guidance}, indent=1))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
