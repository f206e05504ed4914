"""An animal (or human) keypoint head on FROZEN features of the shipped BlazePose-lite landmark graph.

The from-scratch heads learn every feature from our renders; this one keeps the real-photo
features of ``models/vfe/blazepose.onnx`` (MediaPipe, Apache-2.0) and trains only a small head
(:class:`~anyact_training.models.keypoint_head.FeatureHead`) on them. The backbone is the
landmark graph cut (``onnx.utils.extract_model``) at two tensors: ``FINE`` (32 ch at S/4, the
features its own 39 heatmaps are a 1x1 conv of) and ``COARSE`` (576 ch at S/32). Because the
backbone is frozen, its features are computed once (onnxruntime) and the head trains on them:

    python -m anyact_training.synth.keypoints --out data/vfe_animal256 --size 256 --kinds animal --train 8000 --val 600
    python -m anyact_training.synth.keypoints --out data/vfe_animal256 --size 256 --kinds human --train 2000 --val 200
    python -m anyact_training.stages.train_keypoints_bp features --data data/vfe_animal256 --out data/vfe_bp
    python -m anyact_training.stages.train_keypoints_bp train --kind animal --features data/vfe_bp --out runs/keypoints_animal_bp
    python -m anyact_export.vfe_bp --run runs/keypoints_animal_bp --out runs/animal_bp     # one ONNX graph + card

Augmentation happens on the images before the features (``features``: one warped, colour-jittered
copy per train image with :func:`~anyact_training.stages.train_keypoints.augment`; val images as
rendered); negatives (the other kind's renders, all-zero targets, ``NEG_SHARE`` of each batch) and
validation (PCK@0.1, :func:`~anyact_training.stages.train_keypoints.pck`) as in train_keypoints.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from anyact_runtime.cue.keypoint_sets import KEYPOINT_SETS, flip_permutation
from anyact_runtime.resources import models_dir
from anyact_runtime.sessions import session
from anyact_runtime.vfe.heads import decode_heatmaps

from ..common import train_loop
from ..errors import TrainingError, run_main
from ..models.keypoint_head import FeatureHead, FeatureHeadConfig, gaussian_targets, heatmap_loss
from ..synth.bystanders import paste_bystanders
from .train_keypoints import NEG_SHARE, augment, load_split, pck

FINE = "model_1/model/add_11/add"     # (1, 32, 64, 64): feeds the landmark graph's heatmap conv
COARSE = "Relu6__106:0"               # (1, 576, 8, 8): the bottleneck before the regression branch
BACKBONE_INPUT = "input_1"            # (1, 256, 256, 3) NHWC RGB in [0, 1]


def blazepose_path() -> Path:
    return models_dir() / "vfe" / "blazepose.onnx"


def cut_backbone(dst: Path, src: Path | None = None) -> Path:
    """The BlazePose landmark graph up to (FINE, COARSE), as its own ONNX file."""
    import onnx.utils
    dst.parent.mkdir(parents=True, exist_ok=True)
    onnx.utils.extract_model(str(src or blazepose_path()), str(dst), [BACKBONE_INPUT], [FINE, COARSE])
    return dst


def run_backbone(sess, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """float (B, 3, S, S) in [0, 1] -> fine (B, 32, S/4, S/4), coarse (B, 576, S/32, S/32), float16."""
    fine, coarse = [], []
    for x in images:
        f, c = sess.run(None, {BACKBONE_INPUT: np.ascontiguousarray(x.transpose(1, 2, 0)[None], dtype=np.float32)})
        fine.append(f[0].astype(np.float16))
        coarse.append(c[0].astype(np.float16))
    return np.stack(fine), np.stack(coarse)


def features(args) -> int:
    """Backbone features of every render set in --data -> --out/{kind}_{split}.{fine,coarse}.npy +
    {kind}_{split}.npz (keypoints, visible, in_frame after the augmentation)."""
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    sess = session(cut_backbone(out / "backbone.onnx"))  # the runtime's session options (2 threads)
    torch.set_num_threads(args.threads)
    people = None
    if args.bystanders > 0:  # people pasted beside the animals (synth/bystanders.py)
        src = args.bystander_source or args.data
        z = np.load(src / "human_train.npz")
        if "masks" not in z:
            raise TrainingError(f"{src}/human_train.npz has no figure masks: render it again with this code "
                                f"(python -m anyact_training.synth.keypoints --kinds human ...)")
        people = (z["images"], z["masks"])
    pasted = 0
    for kind in args.kinds:
        perm = flip_permutation(kind)
        for split in ("train", "val"):
            if not (args.data / f"{kind}_{split}.npz").exists():
                continue
            d = load_split(args.data, kind, split)
            n = len(d["images"]) if args.limit is None else min(args.limit, len(d["images"]))
            fine = np.lib.format.open_memmap(out / f"{kind}_{split}.fine.npy", "w+", np.float16, (n, 32, 64, 64))
            coarse = np.lib.format.open_memmap(out / f"{kind}_{split}.coarse.npy", "w+", np.float16, (n, 576, 8, 8))
            kp, vis, inf = d["keypoints"][:n].copy(), d["visible"][:n].copy(), d["in_frame"][:n].copy()
            t0 = time.time()
            for i in range(0, n, 64):
                j = slice(i, min(i + 64, n))
                if split == "train":
                    rng = np.random.default_rng([args.seed, 0 if kind == "animal" else 1, i])
                    imgs = d["images"][j]
                    if people is not None and kind == "animal":
                        imgs, got = paste_bystanders(imgs, kp[j], inf[j], *people,
                                                     np.random.default_rng([args.seed, 2, i]), args.bystanders)
                        pasted += int(got.sum())
                    x, k2, f2 = augment(imgs, kp[j], inf[j], rng, perm, tuple(args.scale))
                    x, kp[j], inf[j] = x.numpy(), k2.numpy(), f2.numpy()
                    # the visible flags are not warped by augment: keep those still in frame
                    vis[j] = vis[j] & inf[j]
                else:
                    x = d["images"][j].transpose(0, 3, 1, 2).astype(np.float32) / 255.0
                fine[j], coarse[j] = run_backbone(sess, x)
            fine.flush()
            coarse.flush()
            np.savez(out / f"{kind}_{split}.npz", keypoints=kp, visible=vis, in_frame=inf)
            print(f"{kind}_{split}: {n} images, {time.time() - t0:.0f} s"
                  + (f", {pasted} with a bystander" if people is not None and kind == "animal" and split == "train" else ""),
                  flush=True)
    write_features_meta(out, args, pasted)
    return 0


def write_features_meta(out: Path, args, pasted: int) -> dict:
    """``out/features.json``: how a feature folder was made (the exporter copies it into the card)."""
    meta = {"data": str(args.data), "kinds": list(args.kinds), "scale": list(args.scale), "limit": args.limit,
            "seed": args.seed, "bystanders": args.bystanders,
            "bystander_source": str(args.bystander_source or args.data) if args.bystanders > 0 else None,
            "with_a_bystander": pasted}
    (out / "features.json").write_text(json.dumps(meta, indent=1) + "\n")
    return meta


def load_features(root: Path, kind: str, split: str) -> dict:
    if not (root / f"{kind}_{split}.npz").exists():
        raise TrainingError(f"{root}/{kind}_{split}.npz missing: run `train_keypoints_bp features` first")
    z = np.load(root / f"{kind}_{split}.npz")
    return {"fine": np.load(root / f"{kind}_{split}.fine.npy", mmap_mode="r"),
            "coarse": np.load(root / f"{kind}_{split}.coarse.npy", mmap_mode="r"),
            "keypoints": z["keypoints"].astype(np.float32), "visible": z["visible"], "in_frame": z["in_frame"]}


class Stacked:
    """Several memory-mapped (N_i, ...) arrays read as one, without copying."""

    def __init__(self, parts):
        self.parts = parts
        self.ends = np.cumsum([len(p) for p in parts])

    def __len__(self) -> int:
        return int(self.ends[-1])

    def __getitem__(self, idx):
        if isinstance(idx, slice):
            idx = np.arange(len(self))[idx]
        idx = np.asarray(idx)
        part = np.searchsorted(self.ends, idx, side="right")
        starts = np.concatenate([[0], self.ends[:-1]])
        return np.stack([self.parts[p][i - starts[p]] for p, i in zip(part, idx)])


def _t(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.asarray(a, dtype=np.float32))


def predict(model: FeatureHead, d: dict, n: int | None = None, batch: int = 64) -> tuple[np.ndarray, np.ndarray]:
    n = len(d["fine"]) if n is None else min(n, len(d["fine"]))
    pts, conf = [], []
    with torch.no_grad():
        for i in range(0, n, batch):
            for hm in model(_t(d["fine"][i:i + batch]), _t(d["coarse"][i:i + batch])).numpy():
                p, c = decode_heatmaps(hm, model.c.stride)
                pts.append(p)
                conf.append(c)
    return np.stack(pts), np.stack(conf)


def train(args) -> int:
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    other = "human" if args.kind == "animal" else "animal"
    tr, va = load_features(args.features, args.kind, "train"), load_features(args.features, args.kind, "val")
    if args.extra:  # more train sets (e.g. renders of another seed)
        sets = [tr] + [load_features(e, args.kind, "train") for e in args.extra]
        tr = {k: Stacked([d[k] for d in sets]) if k in ("fine", "coarse") else np.concatenate([d[k] for d in sets])
              for k in tr}
    ntr, nva = load_features(args.features, other, "train"), load_features(args.features, other, "val")
    cfg = FeatureHeadConfig(num_keypoints=len(KEYPOINT_SETS[args.kind]))
    model = FeatureHead(cfg)
    print(f"{args.kind} feature head: {sum(p.numel() for p in model.parameters()) / 1e6:.3f} M parameters, "
          f"{len(tr['fine'])} train / {len(va['fine'])} val, {len(ntr['fine'])} negatives", flush=True)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)

    def step_fn(step):
        rng = np.random.default_rng([args.seed, step])
        idx = np.sort(rng.integers(0, len(tr["fine"]), args.batch))
        fine, coarse = tr["fine"][idx].copy(), tr["coarse"][idx].copy()
        kp, pos = tr["keypoints"][idx], tr["in_frame"][idx].copy()
        neg = rng.random(args.batch) < NEG_SHARE
        if neg.any():
            j = rng.integers(0, len(ntr["fine"]), int(neg.sum()))
            fine[neg], coarse[neg], pos[neg] = ntr["fine"][j], ntr["coarse"][j], False
        target = gaussian_targets(torch.from_numpy(kp), torch.from_numpy(pos), cfg.input_size, cfg.stride)
        return {"loss": heatmap_loss(model(_t(fine), _t(coarse)), target)}

    def eval_fn():
        p, c = predict(model, va)
        res = pck(p, c, va["keypoints"][:len(p)], va["visible"][:len(p)], in_frame=va["in_frame"][:len(p)])
        _, cn = predict(model, nva, 200)
        res["other_kind_median_conf"] = float(np.median(np.median(cn, axis=1)))
        res["own_kind_median_conf"] = float(np.median(np.median(c, axis=1)))
        res["score"] = -res["pck@0.1"]
        return res

    config = {"kind": args.kind, "head": cfg.to_dict(), "keypoints": list(KEYPOINT_SETS[args.kind]),
              "backbone": {"graph": "models/vfe/blazepose.onnx", "fine": FINE, "coarse": COARSE},
              "args": {k: [str(x) for x in v] if isinstance(v, list) else str(v) for k, v in vars(args).items() if k != "fn"}}
    final = train_loop(out=args.out, model=model, opt=opt, steps=args.steps, lr=args.lr, warmup=100, step_fn=step_fn,
                       eval_fn=eval_fn, config=config, eval_every=args.eval_every, ckpt_every=250)
    print(json.dumps(final))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(required=True)
    f = sub.add_parser("features", help="backbone features of the renders")
    f.add_argument("--data", type=Path, default=Path("data/vfe_animal256"))
    f.add_argument("--out", type=Path, default=Path("data/vfe_bp"))
    f.add_argument("--kinds", nargs="+", choices=["animal", "human"], default=["animal", "human"])
    f.add_argument("--scale", type=float, nargs=2, default=[0.75, 1.25],
                   help="augmentation zoom range (below 1: the character smaller, as in a whole-frame pass)")
    f.add_argument("--limit", type=int, default=None, help="at most this many images per set")
    f.add_argument("--bystanders", type=float, default=0.0,
                   help="share of the animal train images that get a rendered person pasted beside the animal")
    f.add_argument("--bystander-source", type=Path, default=None,
                   help="folder whose human_train.npz (with masks) gives the people (default: --data)")
    f.add_argument("--threads", type=int, default=2)
    f.add_argument("--seed", type=int, default=0)
    f.set_defaults(fn=features)
    t = sub.add_parser("train", help="train the head on the features")
    t.add_argument("--kind", choices=["human", "animal"], default="animal")
    t.add_argument("--features", type=Path, default=Path("data/vfe_bp"))
    t.add_argument("--extra", type=Path, nargs="*", default=[], help="more feature folders (train sets only)")
    t.add_argument("--out", type=Path, default=Path("runs/keypoints_animal_bp"))
    t.add_argument("--steps", type=int, default=1500)
    t.add_argument("--batch", type=int, default=32)
    t.add_argument("--lr", type=float, default=2e-3)
    t.add_argument("--eval-every", type=int, default=500)
    t.add_argument("--threads", type=int, default=2)
    t.add_argument("--seed", type=int, default=0)
    t.set_defaults(fn=train)
    args = ap.parse_args(argv)
    return args.fn(args)


if __name__ == "__main__":
    raise SystemExit(run_main(main))
