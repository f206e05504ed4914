"""Train the RVQ-VAE motion tokenizer.

    python -m anyact_training.stages.train_tokenizer --data data/processed --out runs/tokenizer [--steps N]

    python -m anyact_training.stages.train_tokenizer --frozen-decoder models/base/decoder.onnx --out runs/encoder

Resumes from runs/tokenizer/last.pt if present. With `--frozen-decoder` only a new encoder is
trained, against the shipped decoder and codebooks (`recover.decoder_from_onnx`), so that the
tokens it gives are those of the frozen base generator: this is how motion that the base was
never trained on (new data, augmented takes) gets base tokens for the adapters. Features are then
normalised by the graph's own mean / std, not by the current data build's statistics. Eval on the val split every 500 steps:
root-aligned MPJPE (mm) of the forward-kinematics joints of decoded features (what the BVH
gets), global MPJPE, and foot-contact accuracy.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from anyact_runtime.motion.features import SL_CONTACT, features_to_motion

from ..common import FeatureSet, train_loop
from ..models.tokenizer import RVQVAE, TokenizerConfig

HIPS = 1
FROZEN_COMMIT = 0.25  # commitment weight when the codebooks are fixed (--frozen-decoder)


def evaluate_tokenizer(model: RVQVAE, val: FeatureSet, max_takes: int | None = None) -> dict:
    """Reconstruction metrics on whole val takes (cropped to a multiple of 4 frames)."""
    errs, gerrs, acc = [], [], []
    n = len(val) if max_takes is None else min(max_takes, len(val))
    for i in range(n):
        x = val.take(i)
        x = x[: len(x) // 4 * 4]
        if len(x) < 4:
            continue
        idx = model.encode(torch.from_numpy(x)[None])
        rec = model.decode(idx)[0].numpy()
        gt = x * val.std + val.mean
        pr = rec * val.std + val.mean
        jg = features_to_motion(gt).joints()
        jp = features_to_motion(pr).joints()
        errs.append(np.linalg.norm((jp - jp[:, HIPS:HIPS + 1]) - (jg - jg[:, HIPS:HIPS + 1]), axis=-1).mean())
        gerrs.append(np.linalg.norm(jp - jg, axis=-1).mean())
        acc.append(((pr[:, SL_CONTACT] > 0.5) == (gt[:, SL_CONTACT] > 0.5)).mean())
    return {"mpjpe_mm": 1000 * float(np.mean(errs)), "global_mpjpe_mm": 1000 * float(np.mean(gerrs)),
            "contact_acc": float(np.mean(acc)), "takes": len(errs), "score": 1000 * float(np.mean(errs))}


class _Concat:
    """Train windows over the data build plus extra (normalised) takes."""

    def __init__(self, base: FeatureSet, extra: list[np.ndarray]):
        self.mean, self.std, self.names, self.info = base.mean, base.std, base.names, base.info
        self.features = np.concatenate([base.features] + extra)
        lengths = np.concatenate([base.lengths, [len(x) for x in extra]]).astype(np.int64)
        self.lengths = lengths
        self.starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)

    windows = FeatureSet.windows
    take = FeatureSet.take

    def __len__(self):
        return len(self.lengths)


def with_synthetic(train: FeatureSet, per_family: int, seed: int):
    """Train windows plus the procedural families (seed `seed`), and a held-out set of them (another seed)."""
    from anyact_runtime.motion.features import motion_to_features

    from ..synth.motion import synthetic_takes

    def feats(s, n):
        return [((motion_to_features(t.motion) - train.mean) / train.std).astype(np.float32) for t in synthetic_takes(s, n)]
    held = _Concat(train, [])
    held.features = np.zeros((0, train.features.shape[1]), np.float32)
    extra_val = feats(seed + 1000, 1)
    held.features = np.concatenate(extra_val)
    held.lengths = np.array([len(x) for x in extra_val], np.int64)
    held.starts = np.concatenate([[0], np.cumsum(held.lengths)[:-1]]).astype(np.int64)
    return _Concat(train, feats(seed, per_family)), held


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/processed"))
    ap.add_argument("--out", type=Path, default=Path("runs/tokenizer"))
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--window", type=int, default=32)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frozen-decoder", type=Path, default=None,
                    help="train only an encoder against this shipped decoder graph (models/base/decoder.onnx)")
    ap.add_argument("--tune-decoder", action="store_true",
                    help="with --frozen-decoder: fine-tune the decoder too; the codebooks stay fixed, so the frozen "
                         "transformers' tokens keep their meaning while the decoder learns motion outside the data")
    ap.add_argument("--init-encoder", type=Path, default=None, help="start the encoder from this checkpoint")
    ap.add_argument("--synthetic", type=int, default=0,
                    help="add this many procedural takes per family (synth_motion) to the train windows")
    ap.add_argument("--eval-takes", type=int, default=None, help="limit val takes per eval (default: all)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    if args.frozen_decoder:
        from ..models.recover import decoder_from_onnx
        model, mean, std = decoder_from_onnx(args.frozen_decoder)
        cfg = model.c
        model.rvq.frozen = True
        if args.init_encoder:  # e.g. runs/encoder/best.pt, before fine-tuning the decoder as well
            st = torch.load(args.init_encoder, map_location="cpu", weights_only=False)
            model.encoder.load_state_dict({k[len("encoder."):]: v for k, v in st["model"].items() if k.startswith("encoder.")})
        for p in list(model.decoder.parameters()):
            p.requires_grad_(bool(args.tune_decoder))
        params = list(model.encoder.parameters()) + (list(model.decoder.parameters()) if args.tune_decoder else [])
    else:
        cfg = TokenizerConfig()
        model = RVQVAE(cfg)
        mean = std = None
        params = list(model.parameters())
    train, val = FeatureSet(args.data, "train", mean, std), FeatureSet(args.data, "val", mean, std)
    synth_val = None
    if args.synthetic:
        train, synth_val = with_synthetic(train, args.synthetic, args.seed)
    opt = torch.optim.AdamW(params, lr=args.lr, betas=(0.9, 0.99), weight_decay=0.0)

    def rec_loss(rec, x):
        return (F.smooth_l1_loss(rec, x)
                + 0.5 * F.smooth_l1_loss(rec[:, 1:, 4:190] - rec[:, :-1, 4:190], x[:, 1:, 4:190] - x[:, :-1, 4:190]))

    def step_fn(step: int) -> dict:
        rng = np.random.default_rng(args.seed * 1_000_003 + step)
        x = torch.from_numpy(train.windows(rng, args.batch, args.window))
        if not args.frozen_decoder:
            rec, _, commit = model(x)
            l_rec = F.smooth_l1_loss(rec, x)
            l_vel = F.smooth_l1_loss(rec[:, 1:, 4:190] - rec[:, :-1, 4:190], x[:, 1:, 4:190] - x[:, :-1, 4:190])
            loss = l_rec + 0.5 * l_vel + cfg.commit_beta * commit
            return {"loss": loss, "rec": l_rec.detach(), "vel": l_vel.detach(), "commit": commit.detach()}
        # Fixed codebooks cannot follow the encoder (no EMA), so the straight-through gradient alone
        # lets its output drift off the codebook lattice: the decoder also reads the unquantised
        # output (a gradient that means something), and a VQ-VAE-strength commitment (0.25) holds
        # the output near the codes. The quantised reconstruction is the objective that counts.
        z = model.encoder(x)
        zq, _, commit = model.rvq(z)
        l_q = rec_loss(model.decoder(zq), x)
        l_c = rec_loss(model.decoder(z), x)
        loss = l_q + 0.5 * l_c + FROZEN_COMMIT * commit
        return {"loss": loss, "rec_q": l_q.detach(), "rec_cont": l_c.detach(), "commit": commit.detach()}

    config = {"tokenizer": cfg.to_dict(), "frozen_decoder": str(args.frozen_decoder or ""),
              "args": {k: str(v) for k, v in vars(args).items()}}
    def eval_fn() -> dict:
        res = evaluate_tokenizer(model, val, args.eval_takes)
        if synth_val is not None:
            res["synthetic_val_mpjpe_mm"] = evaluate_tokenizer(model, synth_val)["mpjpe_mm"]
        return res

    final = train_loop(out=args.out, model=model, opt=opt, steps=args.steps, lr=args.lr, warmup=300,
                       step_fn=step_fn, eval_fn=eval_fn,
                       config=config)
    print(json.dumps(final))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
