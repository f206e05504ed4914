"""How well the base's motion vocabulary covers motion it was never trained on.

    python -m anyact_training.eval.tokenizer_coverage --tokenizer runs/encoder/best.pt --tokenizer runs/tokenizer_ft/best.pt \
        --out results/tokenizer_coverage.md

For each tokenizer checkpoint (an encoder trained against the shipped codebooks, with its
decoder: `train_tokenizer --frozen-decoder [--tune-decoder]`) this encodes and decodes (all 6
layers, and the base layer alone — the only layer the cue adapter steers) and reports the
root-relative MPJPE of the forward-kinematics joints (mm) on: Bandai-Namco val takes (the data it
knows), the procedural families (held-out seed), and HDM05 cut actions per class (real motion
never trained on; evaluation only, `make ood-data`). A cue cannot be followed to a pose that the
vocabulary cannot express: this table bounds what any adapter can do.

A second table says how far each set's *features* sit from the data the tokenizer was trained
on, which the reconstruction error inherits: per set, the mean of (feature - mean) / std (the
shipped decoder's normalisation) of the hips height, and the joints whose local rotation (6D)
is furthest off (the largest |mean| over its 6 components). CMU val takes are in this table too.
"""
from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from anyact_runtime.geometry.metrics import root_relative_mpjpe
from anyact_runtime.motion.features import FPS, features_to_motion, motion_to_features

from ..data.tokens import load_tokenizer
from ..errors import TrainingError, run_main
from ..models.recover import graph_weights


def mpjpe(tok, mean, std, feats: np.ndarray) -> tuple[float, float]:
    f = feats[: len(feats) // 4 * 4].astype(np.float32)
    with torch.no_grad():
        idx = tok.encode(torch.from_numpy((f - mean) / std)[None])
        full = tok.decode(idx)[0].numpy() * std + mean
        idx0 = idx.clone()
        idx0[..., 1:] = -1
        base = tok.decode(idx0)[0].numpy() * std + mean
    jg = features_to_motion(f.astype(np.float64), FPS).joints()
    out = []
    for rec in (full, base):
        out.append(root_relative_mpjpe(features_to_motion(rec.astype(np.float64), FPS).joints(), jg))
    return out[0], out[1]


def sets(processed: Path, hdm05: Path, per_class: int, seed: int) -> dict[str, list[np.ndarray]]:
    out: dict[str, list[np.ndarray]] = {}
    d = np.load(processed / "val.npz")
    manifest = json.loads((processed / "manifest.json").read_text())
    src = {t["file"]: t.get("source", "bandai") for t in manifest["takes"]}
    feats, names, starts, lengths = d["features"], d["names"], d["starts"], d["lengths"]
    rng = np.random.default_rng(seed)
    bandai = [i for i, n in enumerate(names) if src.get(str(n)) == "bandai"]
    out["bandai val"] = [feats[starts[i]:starts[i] + lengths[i]] for i in rng.permutation(bandai)[:60]]
    from ..synth.motion import synthetic_takes
    for t in synthetic_takes(seed + 1000, 2):
        out.setdefault(f"procedural {t.family}", []).append(motion_to_features(t.motion))
    if hdm05.exists():
        from ..data.ood_data import load_hdm05
        by = defaultdict(list)
        for t in load_hdm05(hdm05):
            by[t["cls"]].append(t)
        for cls, ts in sorted(by.items()):
            out[f"HDM05 {cls}"] = [motion_to_features(ts[i]["motion"]) for i in rng.permutation(len(ts))[:per_class]]
    return out


ROT6D = 4  # features: dtheta, 2 root velocities, hips height, then 21 joints x 6D local rotations


def offset_table(data: dict[str, list[np.ndarray]], mean: np.ndarray, std: np.ndarray, processed: Path) -> list[str]:
    """Markdown lines: per set, the hips height's mean z-score and the 4 joints furthest off."""
    from anyact_runtime.motion import skeleton as sk
    sets_ = dict(data)
    d = np.load(processed / "val.npz")
    src = {t["file"]: t.get("source", "bandai") for t in json.loads((processed / "manifest.json").read_text())["takes"]}
    cmu = [d["features"][s:s + n] for nm, s, n in zip(d["names"], d["starts"], d["lengths"]) if src.get(str(nm)) == "cmu"]
    if cmu:
        sets_["CMU val"] = cmu
    groups = {"procedural (all families)": [k for k in sets_ if k.startswith("procedural")],
              "HDM05 (all classes)": [k for k in sets_ if k.startswith("HDM05")]}
    rows = {k: sets_[k] for k in ("bandai val", "CMU val") if k in sets_}
    rows.update({g: [f for k in ks for f in sets_[k]] for g, ks in groups.items() if ks})
    lines = ["\nFeature offsets (mean z-score against the shipped decoder's normalisation; 0 = the training data's "
             "mean, 1 = one standard deviation):\n",
             "| set | takes | hips height | local rotations furthest off (joint: largest \\|mean z\\| of its 6D) |",
             "|---|---|---|---|"]
    for name, feats in rows.items():
        z = (np.concatenate(feats) - mean) / std
        per = [(sk.JOINT_NAMES[j], float(np.abs(z[:, ROT6D + 6 * (j - 1):ROT6D + 6 * j].mean(0)).max()))
               for j in range(1, sk.NUM_JOINTS)]
        worst = ", ".join(f"{n} {v:.1f}" for n, v in sorted(per, key=lambda x: -x[1])[:4])
        lines.append(f"| {name} | {len(feats)} | {z[:, 3].mean():+.1f} | {worst} |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tokenizer", type=Path, action="append", required=True, help="checkpoint (repeat to compare)")
    ap.add_argument("--data", type=Path, default=Path("data/processed"))
    ap.add_argument("--hdm05", type=Path, default=Path("data/ood/hdm05"))
    ap.add_argument("--per-class", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("results/tokenizer_coverage.md"))
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    data = sets(args.data, args.hdm05, args.per_class, args.seed)
    cols = {}
    for ckpt in args.tokenizer:
        st = torch.load(ckpt, map_location="cpu", weights_only=False)
        graph = st["config"].get("frozen_decoder")
        if not graph:
            raise TrainingError(f"error: {ckpt} was not trained against the shipped codebooks (--frozen-decoder)")
        ini = graph_weights(Path(graph))
        tok = load_tokenizer(ckpt)
        cols[str(ckpt)] = {k: np.mean([mpjpe(tok, ini["mean"], ini["std"], f) for f in v], axis=0).tolist()
                           for k, v in data.items()}
    lines = ["# Tokenizer coverage: reconstruction of motion the base never saw\n",
             "Command: `python -m anyact_training.eval.tokenizer_coverage " + " ".join(f"--tokenizer {c}" for c in cols)
             + f" --per-class {args.per_class}` (root-relative MPJPE of FK joints, mm; all 6 layers / base layer only).\n",
             "| set | takes | " + " | ".join(f"`{c}`" for c in cols) + " |", "|---|---|" + "---|" * len(cols)]
    for k in data:
        lines.append(f"| {k} | {len(data[k])} | " + " | ".join(f"{v[k][0]:.0f} / {v[k][1]:.0f}" for v in cols.values()) + " |")
    hd = [k for k in data if k.startswith("HDM05")]
    if hd:
        lines.append("| **HDM05 median over classes** | | " + " | ".join(
            f"**{np.median([v[k][0] for k in hd]):.0f}** / {np.median([v[k][1] for k in hd]):.0f}" for v in cols.values()) + " |")
    lines += offset_table(data, ini["mean"], ini["std"], args.data)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    args.out.with_suffix(".json").write_text(json.dumps(cols, indent=1))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
