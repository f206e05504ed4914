"""`make adapter-data`: the adapters' training pairs (motion tokens of the frozen base + conditions).

    python -m anyact_training.data.adapter_data --data data/processed --encoder runs/encoder/best.pt --out data/adapter

The encoder must speak the frozen base's own "dialect": the one `make encoder` trains against the
shipped decoder and codebooks, never one fine-tuned with its decoder (`make tune-decoder`), which
picks other codes for the same motion (base CE on its Bandai val tokens 2.74 against 2.56:
`python -m anyact_training.eval.token_dialect`, results/token_dialect.md); such an encoder is refused.

For every take of every source of the data build (Bandai-Namco, CMU, ...) plus the procedural
families of `synth_motion` (source "synthetic", train split only), and for the train split
`--copies` motion-level augmented copies of each (`augment.random_motion_augment`: time warp,
smooth warp, mirror, recombination), this writes, frame-aligned (token i covers frames 4i..4i+3):

  tokens (T, Q) int16        base tokens from the encoder trained against the shipped decoder
                             (`train_tokenizer --frozen-decoder`): the frozen base's vocabulary
  local3d (F, 40), global_ (F, 5), local2d (K, F, 30)   as `condition_data.take_conditions`,
                             local2d with the cue-level augmentation (`augment_cue.augmented_views`:
                             non-human limb proportions, crouched root, arms to the ground, head
                             forward) on top of the virtual cameras
  caption_ids (takes, C), names, sources, starts/lengths (tokens), fstarts (frames)

and captions.npz (the unique captions, the neutral prompt among them, and their MiniLM vectors).
Derived from the shared data: git-ignored under data/, never committed. The share of each
source (takes, hours, augmented copies) is printed and written to data/adapter/summary.json.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from anyact_runtime.cue.cue import normalize_local_3d
from anyact_runtime.cue.layout import NUM_CUE_JOINTS, TOKEN_STRIDE, condition_rows, whole_tokens
from anyact_runtime.motion.features import FPS, HIPS, facing_angles, features_to_motion, motion_to_features
from anyact_runtime.motion.skeleton import CUE_JOINT_INDICES

from ..errors import TrainingError, run_main
from ..models.recover import graph_weights
from . import augment, augment_cue
from .tokens import embed_texts, load_tokenizer

CAPTIONS_PER_TAKE = 4
MIN_FRAMES = 8


def conditions(joints: np.ndarray, rng: np.random.Generator, views: int, cue_augment: bool):
    """(local3d (F, 40), global (F, 5), local2d (views, F, 30)) for (F, 22, 3) joints at 20 fps."""
    f = len(joints)
    l3, m3 = normalize_local_3d(joints[:, list(CUE_JOINT_INDICES)], np.ones((f, NUM_CUE_JOINTS), bool))
    local3d = condition_rows(l3, m3).astype(np.float32)
    yaw = facing_angles(joints)
    root = joints[:, HIPS]
    glob = np.stack([root[:, 0], root[:, 2], root[:, 1], np.sin(yaw), np.cos(yaw)], axis=1).astype(np.float32)
    local2d = augment_cue.augmented_views(joints, FPS, rng, views, cue_augment=cue_augment)
    return local3d, glob, local2d


def _captions(caps: list[str], mirrored: bool) -> list[str]:
    caps = [augment.mirror_caption(c) for c in caps] if mirrored else list(caps)
    return (caps * CAPTIONS_PER_TAKE)[:CAPTIONS_PER_TAKE]


def source_takes(processed: Path, split: str, synthetic: int, seed: int):
    """(name, source, Motion at 20 fps, captions) of one split: the data build, plus the procedural
    families for the train split."""
    manifest = json.loads((processed / "manifest.json").read_text())
    info = {t["file"]: t for t in manifest["takes"] if t["split"] == split}
    d = np.load(processed / f"{split}.npz")
    feats, names, starts, lengths = d["features"], d["names"], d["starts"], d["lengths"]  # read each array once
    out = []
    for name, s, n in zip(names, starts, lengths):
        t = info[str(name)]
        out.append((str(name), t.get("source", "bandai"), features_to_motion(feats[s:s + n].astype(np.float64), FPS),
                    list(t["captions"])))
    if split == "train" and synthetic > 0:
        from ..synth.motion import synthetic_takes
        for st in synthetic_takes(seed, synthetic):
            out.append((st.name, "synthetic", st.motion, list(st.captions)))
    return out


def build(processed: Path, encoder: Path, out: Path, copies: int = 2, views: int = 4, synthetic: int = 40,
          seed: int = 0, limit: int | None = None, log=print, cue_augment: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    st = torch.load(encoder, map_location="cpu", weights_only=False)
    graph = st["config"].get("frozen_decoder")
    if not graph:
        raise TrainingError(f"error: {encoder} is not an encoder trained against the shipped decoder "
                         f"(train_tokenizer --frozen-decoder): its tokens would not be the base's")
    if str(st["config"].get("args", {}).get("tune_decoder", "False")) == "True":
        raise TrainingError(f"error: {encoder} was fine-tuned together with its decoder (train_tokenizer --tune-decoder): "
                            f"its tokens are meant for that decoder, and the frozen base's transformers were trained on "
                            f"other codes for the same motion (results/token_dialect.md). Use the encoder trained "
                            f"against the frozen decoder alone (`make encoder`: runs/encoder/best.pt)")
    inits = graph_weights(Path(graph))
    mean, std = inits["mean"], inits["std"]
    tok = load_tokenizer(encoder)
    per_split, captions = {}, {augment.NEUTRAL_PROMPT}
    summary: dict = {"encoder": str(encoder), "cue_augment": cue_augment, "copies": copies, "views": views,
                     "synthetic_per_family": synthetic, "sources": {}}
    for si, split in enumerate(("train", "val", "test")):
        rng = np.random.default_rng([seed, si])
        takes = source_takes(processed, split, synthetic, seed)
        if limit:
            takes = takes[:limit] + [t for t in takes if t[1] == "synthetic"][:limit]
        pool = [m for _, src, m, _ in takes if src != "synthetic"]
        rows = []
        for name, src, motion, caps in takes:
            variants = [(name, motion, False, "")]
            if split == "train":
                for k in range(copies):
                    m2, applied = augment.random_motion_augment(motion, rng, pool)
                    tag = ",".join(k2 for k2, v in applied.items() if v)
                    variants.append((f"{name}#aug{k}", m2, bool(applied["mirror"]), tag))
            for vname, m, mirrored, tag in variants:
                feats = motion_to_features(m).astype(np.float32)
                feats = feats[: whole_tokens(len(feats))]
                if len(feats) < MIN_FRAMES or not np.isfinite(feats).all():
                    log(f"skipped {vname}: {len(feats)} frames" + ("" if np.isfinite(feats).all() else ", non-finite"))
                    continue
                joints = features_to_motion(feats.astype(np.float64), FPS).joints()
                l3, g, l2 = conditions(joints, rng, views, cue_augment=cue_augment and split == "train")
                with torch.no_grad():
                    idx = tok.encode(torch.from_numpy((feats - mean) / std)[None])[0].numpy().astype(np.int16)
                cs = _captions(caps, mirrored)
                captions.update(cs)
                rows.append({"name": vname, "source": src, "aug": tag, "tokens": idx, "l3": l3, "g": g, "l2": l2,
                             "captions": cs, "frames": len(feats)})
        per_split[split] = rows
        srcs: dict = {}
        for r in rows:
            s = srcs.setdefault(r["source"], {"takes": 0, "augmented": 0, "hours": 0.0})
            s["augmented" if r["aug"] or "#aug" in r["name"] else "takes"] += 1
            s["hours"] += r["frames"] / FPS / 3600
        summary["sources"][split] = {k: {**v, "hours": round(v["hours"], 3)} for k, v in srcs.items()}
        log(f"{split}: {len(rows)} takes ({time.time() - t0:.0f} s) " + json.dumps(summary["sources"][split]))
    caps = sorted(captions)
    cap_id = {c: i for i, c in enumerate(caps)}
    np.savez(out / "captions.npz", captions=np.array(caps), vectors=embed_texts(caps))
    for split, rows in per_split.items():
        lengths = np.array([len(r["tokens"]) for r in rows], np.int64)
        flen = TOKEN_STRIDE * lengths
        np.savez(out / f"{split}.npz", tokens=np.concatenate([r["tokens"] for r in rows]),
                 lengths=lengths, starts=np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64),
                 fstarts=np.concatenate([[0], np.cumsum(flen)[:-1]]).astype(np.int64),
                 names=np.array([r["name"] for r in rows]), sources=np.array([r["source"] for r in rows]),
                 caption_ids=np.array([[cap_id[c] for c in r["captions"]] for r in rows], np.int64),
                 local3d=np.concatenate([r["l3"] for r in rows]), global_=np.concatenate([r["g"] for r in rows]),
                 local2d=np.concatenate([r["l2"] for r in rows], axis=1))
    summary["neutral_prompt"] = augment.NEUTRAL_PROMPT
    summary["seconds"] = round(time.time() - t0, 1)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/processed"))
    ap.add_argument("--encoder", type=Path, default=Path("runs/encoder/best.pt"))
    ap.add_argument("--out", type=Path, default=Path("data/adapter"))
    ap.add_argument("--copies", type=int, default=2, help="motion-level augmented copies per train take")
    ap.add_argument("--views", type=int, default=4, help="virtual cameras per take")
    ap.add_argument("--synthetic", type=int, default=40, help="procedural takes per family (train only; 0: none)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cue-augment", type=int, choices=[0, 1], default=1,
                    help="the cue-level augmentation of the train views (0: the virtual cameras' own augmentation only)")
    ap.add_argument("--limit", type=int, default=None, help="first N takes per split (and N procedural ones): a smoke test")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    print(json.dumps(build(args.data, args.encoder, args.out, args.copies, args.views, args.synthetic, args.seed,
                           args.limit, cue_augment=bool(args.cue_augment)), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
