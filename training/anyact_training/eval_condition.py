"""`make eval`: motion condition learning on held-out test takes.

Each test take is projected by a seeded random camera (training augmentation off) into a cue;
every method generates from the take's first caption (and the cue), with the same seed, through
the same torch sampling loop (anyact_training.reference, identical to the runtime's numpy loop
by the parity tests) and the tokenizer's decoder. Reported per method: JD-Min (100 views), and
Jitter / FSR / FFL / FSD plus their ratios to method (a) (the R-metrics); and the rhythm check
(dominant frequency of the generated sparse joints in the best JD view vs the cue's, within
10%) on periodic takes (walk, run, wave).

Methods: (a) text-only base; (b) 2D-LA (full, the shipped adapter); (b') the full method under the
ablation protocol; (c) without L_3D; (d) without 3D-GA; (e) without L_O; (f) 3D-GA frozen in
stage 2; (g) 3D-LA fed ground-truth 3D (upper bound). The ablation protocol (`make
train-ablations`) is a short stage 2 from the one shared stage-1 run, so (c)-(f) compare with (b'),
not with (b). Methods whose checkpoint is missing are reported as missing, never silently skipped.

    python -m anyact_training.eval_condition [--takes 100] --out results/condition.md
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from anyact_runtime.cue import normalized
from anyact_runtime.features import FPS, features_to_motion
from anyact_runtime.metrics import JD_VIEWS, _ortho_project, compute_metrics, dominant_frequency
from anyact_runtime.projection import AugmentParams, project_cue
from anyact_runtime.skeleton import CUE_JOINT_INDICES

from .common import FeatureSet
from .generator import ResidualTransformer, load_transformer
from .reference import reference_tokens
from .tokens import load_tokenizer
from .train_adapters import AdapterBundle, ConditionSet, load_base

METHODS = {
    "a": ("text-only base", None),
    "b": ("2D-LA (full method, shipped)", "adapter2"),
    "b'": ("2D-LA, ablation protocol", "adapter2_short"),
    "c": ("without L_3D", "adapter2_no_l3d"),
    "d": ("without 3D-GA", "adapter2_no_ga"),
    "e": ("without L_O", "adapter2_no_lo"),
    "f": ("3D-GA frozen in stage 2", "adapter2_ga_frozen"),
    "g": ("3D-LA fed ground-truth 3D (upper bound)", "adapter1"),
}
PERIODIC = ("walk", "run", "wave")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/processed"))
    ap.add_argument("--tokens", type=Path, default=Path("data/tokens"))
    ap.add_argument("--condition", type=Path, default=Path("data/condition"))
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--takes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("results/condition.md"))
    ap.add_argument("--methods", default=None, help="comma-separated subset, e.g. b,g (default: all; (a) always runs)")
    ap.add_argument("--cue-scale", type=float, default=2.0, help="the cue guidance scale (the runtime's default 2)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    base = load_base(args.runs / "mask" / "best.pt")
    residual = load_transformer(args.runs / "residual" / "best.pt", ResidualTransformer)
    tok = load_tokenizer(args.runs / "tokenizer" / "best.pt")
    fs = FeatureSet(args.data, "test")
    cs = ConditionSet(args.tokens, args.condition, "test")
    adapters, missing, trained = {}, [], {"a": "-"}
    wanted = set(args.methods.split(",")) if args.methods else set(METHODS)
    for key, (_, run) in METHODS.items():
        if run is None or key not in wanted:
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
    rng = np.random.default_rng(args.seed)
    order = rng.permutation(len(fs))[: args.takes]
    rows = {k: [] for k in METHODS if k == "a" or k in adapters}  # (a), the reference, always
    rhythm = {k: [] for k in rows}
    for count, i in enumerate(order):
        name = fs.names[i]
        info = fs.info[name]
        n_tok = min(int(cs.lengths[i]), base.c.max_tokens)
        frames = 4 * n_tok
        gt = features_to_motion((fs.take(i) * fs.std + fs.mean)[:frames])
        cue = project_cue(gt.joints(), FPS, np.random.default_rng([args.seed, count]), augment=AugmentParams.none())
        cj, cm = normalized(cue)
        feat2d = np.concatenate([cj.reshape(frames, -1), cm.astype(np.float32)], axis=1)
        feat3d = cs.local3d[cs.fstarts[i]:cs.fstarts[i] + frames]
        text = cs.text[cs.caption_ids[i, 0]]
        periodic = any(info["content"].startswith(p) for p in PERIODIC)
        cue_f = dominant_frequency(cj.reshape(frames, -1), FPS) if periodic and frames >= 2 * FPS / 0.3 else None
        for key in rows:
            draws = np.random.default_rng([args.seed, count, 7])
            kw = {}
            if key != "a":
                kw = {"adapter": adapters[key], "cue": feat3d if key == "g" else feat2d, "cue_scale": args.cue_scale}
            tokens = reference_tokens(base, residual, text, n_tok, lambda s: draws.random(s), **kw)
            with torch.no_grad():
                out = tok.decode(torch.from_numpy(tokens)[None])[0].numpy() * fs.std + fs.mean
            joints = features_to_motion(out).joints()
            met = compute_metrics(joints, FPS, cj, cm)
            rows[key].append(met)
            if cue_f is not None:
                yaw, pitch = JD_VIEWS[met["jd_min_view"]]
                proj = _ortho_project(joints[:, list(CUE_JOINT_INDICES)] - joints[:, [1]], yaw, pitch)
                gen_f = dominant_frequency(proj.reshape(frames, -1), FPS)
                rhythm[key].append(abs(gen_f - cue_f) <= 0.1 * cue_f)
        print(f"{count + 1}/{len(order)} {name}", flush=True)
    summary = {}
    for key, mets in rows.items():
        mean = {m: float(np.mean([r[m] for r in mets])) for m in ("jd_min", "jitter", "fsr", "ffl", "fsd")}
        mean["rhythm_share"] = float(np.mean(rhythm[key])) if rhythm[key] else float("nan")
        mean["rhythm_cases"] = len(rhythm[key])
        summary[key] = mean
    a = summary["a"]
    lines = [f"# Motion condition learning — evaluation\n",
             f"Command: `python -m anyact_training.eval_condition --takes {args.takes} --seed {args.seed}"
             f"{' --methods ' + args.methods if args.methods else ''}{' --cue-scale %g' % args.cue_scale if args.cue_scale != 2 else ''}` "
             f"({len(order)} test takes, seeded camera, augmentation off, same seed per method).\n",
             "| method | steps | JD-Min | JD-Min / (a) | Jitter | R-Jitter | FSR | R-FSR | FFL | R-FFL | FSD | R-FSD | rhythm within 10% |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, s in summary.items():
        r = lambda m: s[m] / a[m] if a[m] > 0 else float("nan")  # noqa: E731
        lines.append(f"| ({key}) {METHODS[key][0]} | {trained[key]} | {s['jd_min']:.4f} | {r('jd_min'):.3f} | {s['jitter']:.2f} | {r('jitter'):.3f} | "
                     f"{s['fsr']:.4f} | {r('fsr'):.3f} | {s['ffl']:.4f} | {r('ffl'):.3f} | {s['fsd']:.4f} | {r('fsd'):.3f} | "
                     f"{s['rhythm_share']:.2f} ({s['rhythm_cases']}) |")
    for m in missing:
        lines.append(f"\nMissing: {m}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    args.out.with_suffix(".json").write_text(json.dumps({"summary": summary, "trained": trained, "missing": missing}, indent=1))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
