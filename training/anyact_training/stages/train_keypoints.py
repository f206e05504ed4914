"""Train a keypoint head (human COCO-17 or animal AP-10K) on the synthetic renders.

    python -m anyact_training.synth.keypoints --processed data/processed --out data/vfe   # the images
    python -m anyact_training.stages.train_keypoints --kind human  [--steps 1500 --threads 1]
    python -m anyact_training.stages.train_keypoints --kind animal

Reads data/vfe/{kind}_{train,val}.npz (images (N, S, S, 3) uint8, keypoints (N, 17, 2) px,
visible and in_frame (N, 17)); the heatmap targets are the in-frame keypoints (hidden ones
included); writes runs/keypoints_{kind}/{best,last}.pt (resumable). Augmentation on the
fly, one affine warp per sample (rotation +-30 deg, scale 0.75-1.25, shift +-12%, horizontal flip
with the left/right keypoints swapped) applied to image and keypoints alike, plus colour jitter
and grey-scale. A quarter of each batch are negatives: the other head's renders with all-zero
targets. Validation: PCK@0.1 on the held-out renders (`pck`), defined in its docstring.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from anyact_runtime.cue.keypoint_sets import KEYPOINT_SETS, flip_permutation
from anyact_runtime.vfe.heads import decode_heatmaps

from ..common import train_loop
from ..errors import TrainingError, run_main
from ..models.keypoint_head import HeadConfig, KeypointNet, gaussian_targets, heatmap_loss

NEG_SHARE = 0.25


def load_split(root: Path, kind: str, split: str) -> dict:
    path = root / f"{kind}_{split}.npz"
    if not path.exists():
        raise TrainingError(f"{path} missing: run `python -m anyact_training.synth.keypoints` (make vfe-data)")
    z = np.load(path)
    return {"images": z["images"], "keypoints": z["keypoints"].astype(np.float32), "visible": z["visible"].astype(bool),
            "in_frame": z["in_frame"].astype(bool)}


def augment(images: np.ndarray, kp: np.ndarray, vis: np.ndarray, rng: np.random.Generator, perm: np.ndarray,
            scale_range: tuple[float, float] = (0.75, 1.25)):
    """uint8 (B, S, S, 3), kp (B, K, 2) px, vis (B, K) -> float tensors, augmented."""
    b, s = images.shape[0], images.shape[1]
    x = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255.0
    ang = np.deg2rad(rng.uniform(-30, 30, b))
    scale = rng.uniform(*scale_range, b)
    shift = rng.uniform(-0.12, 0.12, (b, 2)) * s
    flip = rng.random(b) < 0.5
    kp, vis = kp.copy(), vis.copy()
    kp[flip] = kp[flip][:, perm]
    vis[flip] = vis[flip][:, perm]
    kp[flip, :, 0] = s - kp[flip, :, 0]
    # forward map (continuous px, about the centre): p' = scale R p_c + c + shift
    cos, sin = np.cos(ang), np.sin(ang)
    rot = np.stack([np.stack([cos, -sin], -1), np.stack([sin, cos], -1)], -2) * scale[:, None, None]  # (B, 2, 2)
    c = s / 2
    kp = np.einsum("bij,bkj->bki", rot, kp - c) + c + shift[:, None]
    inside = (kp >= 0).all(-1) & (kp <= s).all(-1)
    vis = vis & inside
    # grid_sample needs the inverse map in normalised coordinates (align_corners=False: [-1, 1]
    # spans the image edges, which is our continuous pixel convention scaled by 2/s)
    inv = np.linalg.inv(rot)
    t = -np.einsum("bij,bj->bi", inv, shift) * 2 / s
    theta = torch.from_numpy(np.concatenate([inv, t[:, :, None]], axis=2)).float()
    xs = torch.where(torch.from_numpy(flip)[:, None, None, None], x.flip(-1), x)
    grid = F.affine_grid(theta, (b, 3, s, s), align_corners=False)
    out = F.grid_sample(xs, grid, mode="bilinear", padding_mode="border", align_corners=False)
    # colour: per-channel gain, brightness, contrast, sometimes grey
    gain = torch.from_numpy(rng.uniform(0.7, 1.3, (b, 3, 1, 1))).float()
    bright = torch.from_numpy(rng.uniform(-0.15, 0.15, (b, 1, 1, 1))).float()
    out = (out * gain + bright).clamp(0, 1)
    grey = torch.from_numpy(rng.random(b) < 0.15)[:, None, None, None]
    out = torch.where(grey, out.mean(1, keepdim=True).expand_as(out), out)
    return out, torch.from_numpy(kp.astype(np.float32)), torch.from_numpy(vis)


def predict(model: KeypointNet, images: np.ndarray, batch: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """uint8 (N, S, S, 3) -> keypoints (N, K, 2) px and confidences (N, K), decoded like the runtime."""
    pts, conf = [], []
    with torch.no_grad():
        for i in range(0, len(images), batch):
            x = torch.from_numpy(images[i:i + batch]).permute(0, 3, 1, 2).float() / 255.0
            for hm in model(x).numpy():
                p, c = decode_heatmaps(hm, model.c.stride)
                pts.append(p)
                conf.append(c)
    return np.stack(pts), np.stack(conf)


def pck(pred: np.ndarray, conf: np.ndarray, kp: np.ndarray, vis: np.ndarray, alpha: float = 0.1,
        threshold: float = 0.3, in_frame: np.ndarray | None = None) -> dict:
    """PCK@alpha: over visible ground-truth keypoints, the share predicted within alpha x the
    longer side of the visible keypoints' bounding box (per image). Also: `detected` = share of
    the keypoints the head is trained to report (``in_frame`` if given, else the visible ones)
    with confidence >= threshold; `false_positive` = share of the others (outside the image)
    reported anyway."""
    hits, total = 0, 0
    for p, k, v in zip(pred, kp, vis):
        if v.sum() < 2:
            continue
        side = float((k[v].max(0) - k[v].min(0)).max())
        if side <= 0:
            continue
        d = np.linalg.norm(p[v] - k[v], axis=1)
        hits += int((d <= alpha * side).sum())
        total += int(v.sum())
    pos = vis if in_frame is None else in_frame
    return {f"pck@{alpha:g}": hits / max(total, 1), "keypoints": total,
            "detected": float((conf[pos] >= threshold).mean()) if pos.any() else float("nan"),
            "false_positive": float((conf[~pos] >= threshold).mean()) if (~pos).any() else float("nan")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", choices=["human", "animal"], required=True)
    ap.add_argument("--data", type=Path, default=Path("data/vfe"))
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    train, val = load_split(args.data, args.kind, "train"), load_split(args.data, args.kind, "val")
    other = "animal" if args.kind == "human" else "human"
    # negatives: the other head's renders with all-zero targets, so that a head's confidence
    # says "this is my kind of character" and the router can compare the two heads
    neg_train, neg_val = load_split(args.data, other, "train"), load_split(args.data, other, "val")
    size = train["images"].shape[1]
    cfg = HeadConfig(num_keypoints=len(KEYPOINT_SETS[args.kind]), input_size=size)
    model = KeypointNet(cfg)
    print(f"{args.kind} head: {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters, "
          f"{len(train['images'])} train / {len(val['images'])} val images of {size} px", flush=True)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    perm = flip_permutation(args.kind)

    def step_fn(step):
        rng = np.random.default_rng([args.seed, step])
        idx = rng.integers(0, len(train["images"]), args.batch)
        # targets: every keypoint inside the image, hidden ones too (as COCO labels occluded
        # joints; the cue's training projections keep self-occluded joints valid as well)
        imgs, kps, pos = train["images"][idx], train["keypoints"][idx], train["in_frame"][idx].copy()
        neg = rng.random(args.batch) < NEG_SHARE
        if neg.any():
            j = rng.integers(0, len(neg_train["images"]), int(neg.sum()))
            imgs = imgs.copy()
            imgs[neg] = neg_train["images"][j]
            pos[neg] = False
        x, kp, vis = augment(imgs, kps, pos, rng, perm)
        target = gaussian_targets(kp, vis, size, cfg.stride)
        pred = model(x)
        return {"loss": heatmap_loss(pred, target)}

    def eval_fn():
        vi, vk, vv, vf = val["images"], val["keypoints"], val["visible"], val["in_frame"]
        with torch.no_grad():
            x = torch.from_numpy(vi[:256]).permute(0, 3, 1, 2).float() / 255.0
            loss = float(heatmap_loss(model(x), gaussian_targets(torch.from_numpy(vk[:256]), torch.from_numpy(vf[:256]),
                                                                 size, cfg.stride)))
        p, c = predict(model, vi)
        res = pck(p, c, vk, vv, in_frame=vf)
        _, cn = predict(model, neg_val["images"][:200])
        res["other_kind_median_conf"] = float(np.median(np.median(cn, axis=1)))
        res["own_kind_median_conf"] = float(np.median(np.median(c, axis=1)))
        res.update(val_loss=loss, score=-res["pck@0.1"])
        return res

    config = {"kind": args.kind, "head": cfg.to_dict(), "keypoints": list(KEYPOINT_SETS[args.kind]),
              "args": {k: str(v) for k, v in vars(args).items()}}
    out = args.out or Path("runs") / f"keypoints_{args.kind}"
    final = train_loop(out=out, model=model, opt=opt, steps=args.steps, lr=args.lr, warmup=100, step_fn=step_fn,
                       eval_fn=eval_fn, config=config, eval_every=500, ckpt_every=250)
    print(json.dumps(final))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
