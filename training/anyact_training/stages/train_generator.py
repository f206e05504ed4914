"""Train the base generator: the masked transformer, the residual transformer, the length
estimator (one stage per call; each resumes from runs/<stage>/last.pt).

    python -m anyact_training.stages.train_generator --stage mask     [--steps N]
    python -m anyact_training.stages.train_generator --stage residual [--steps N]
    python -m anyact_training.stages.train_generator --stage length   [--steps N]

Needs data/tokens (python -m anyact_training.data.tokens), or any build with the same arrays (e.g.
`make adapter-data`'s union of Bandai, CMU, the procedural families and their augmented copies,
whose base layer is the frozen base's own dialect since session 8). `--init` warm-starts the mask or
residual transformer from a shipped graph (recovered exactly, models/recover.py) or a checkpoint,
to fine-tune the frozen base on more motion:

    python -m anyact_training.stages.train_generator --stage mask --tokens data/adapter_s8 \
        --init models/base/mask_transformer.onnx --out runs/mask_union --lr 1e-4 --steps 2000

(`make tune-base`). Conditioning: one of the take's four captions at random; with probability
0.1 the text is dropped (drop flag 1 -> the zero vector, the explicit unconditional embedding used
by guidance).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..common import train_loop
from ..models.generator import (
    LengthEstimator,
    MaskTransformer,
    ResidualTransformer,
    TransformerConfig,
    cosine_mask_ratio,
    load_transformer,
)

COND_DROP = 0.1


class TokenSet:
    def __init__(self, root: Path, split: str):
        d = np.load(root / f"{split}.npz")
        self.tokens = d["tokens"].astype(np.int64)
        self.starts, self.lengths = d["starts"], d["lengths"]
        self.caption_ids = d["caption_ids"]
        self.names = list(d["names"])
        self.text = np.load(root / "captions.npz")["vectors"]

    def __len__(self):
        return len(self.lengths)

    def batch(self, rng: np.random.Generator, size: int, max_tokens: int, pad_id: int, takes=None):
        """(tokens (B, N, Q), lengths (B,), text (B, 384), drop (B,)) with random crops."""
        ok = np.flatnonzero(self.lengths >= 2)
        takes = rng.choice(ok, size=size) if takes is None else np.asarray(takes)
        lens = np.minimum(self.lengths[takes], max_tokens)
        n = int(lens.max())
        q = self.tokens.shape[1]
        out = np.full((len(takes), n, q), pad_id, dtype=np.int64)
        for b, (t, ln) in enumerate(zip(takes, lens)):
            off = int(rng.integers(0, self.lengths[t] - ln + 1))
            s = self.starts[t] + off
            out[b, :ln] = self.tokens[s:s + ln]
        caps = self.caption_ids[takes, rng.integers(0, self.caption_ids.shape[1], size=len(takes))]
        return (torch.from_numpy(out), torch.from_numpy(lens.astype(np.int64)),
                torch.from_numpy(self.text[caps]), torch.from_numpy((rng.random(len(takes)) < COND_DROP).astype(np.float32)))


def masked_token_loss(logits, y, where):
    """Cross-entropy (label smoothing 0.1) and accuracy of ``logits`` (B, N, C) against the codes
    ``y`` (B, N) at the positions ``where`` (B, N) bool: the loss every transformer stage and the
    adapters train and validate with."""
    loss = F.cross_entropy(logits[where], y[where], label_smoothing=0.1)
    return loss, (logits[where].argmax(-1) == y[where]).float().mean()


def corrupt(tokens0, lengths, cfg: TransformerConfig, rng: np.random.Generator):
    """MoMask/BERT corruption of the base layer: per row a cosine-schedule share of the valid
    positions is chosen; of those 80% -> MASK, 10% -> random code, 10% kept. Returns the input
    and the boolean target mask."""
    b, n = tokens0.shape
    u = torch.from_numpy(rng.random(b).astype(np.float32))
    n_mask = torch.clamp((cosine_mask_ratio(u) * lengths).ceil().long(), min=1)
    scores = torch.from_numpy(rng.random((b, n)).astype(np.float32))
    valid = torch.arange(n)[None] < lengths[:, None]
    scores = scores.masked_fill(~valid, 2.0)
    ranks = scores.argsort(1).argsort(1)
    target = ranks < n_mask[:, None]
    r = torch.from_numpy(rng.random((b, n)).astype(np.float32))
    x = tokens0.clone()
    x[target & (r < 0.8)] = cfg.mask_id
    rand = target & (r >= 0.8) & (r < 0.9)
    x[rand] = torch.from_numpy(rng.integers(0, cfg.num_codes, size=int(rand.sum())))
    return x, target


def initial_weights(stage: str, path: Path):
    """The mask or residual transformer to start from: a graph (recovered and parity-checked) or a
    checkpoint of this script."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--init {path}: no such file (a .onnx graph or a runs/<stage>/*.pt checkpoint)")
    cls = {"mask": MaskTransformer, "residual": ResidualTransformer}[stage]
    if path.suffix == ".onnx":
        from ..models.recover import mask_transformer_from_onnx, residual_transformer_from_onnx
        return {"mask": mask_transformer_from_onnx, "residual": residual_transformer_from_onnx}[stage](path)
    return load_transformer(path, cls)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", choices=["mask", "residual", "length"], required=True)
    ap.add_argument("--tokens", type=Path, default=Path("data/tokens"))
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--init", type=Path, default=None,
                    help="warm start (mask / residual): a shipped graph (.onnx) or a checkpoint (.pt); ignored on resume")
    args = ap.parse_args(argv)
    if args.init is not None and args.stage == "length":
        ap.error("--init is for the mask and residual stages")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    out = args.out or Path("runs") / args.stage
    cfg = TransformerConfig()
    train, val = TokenSet(args.tokens, "train"), TokenSet(args.tokens, "val")
    model = {"mask": MaskTransformer, "residual": ResidualTransformer, "length": LengthEstimator}[args.stage](cfg)
    if args.init is not None and not (out / "last.pt").exists():
        model.load_state_dict(initial_weights(args.stage, args.init).state_dict())
        print(f"{args.stage}: warm start from {args.init}", flush=True)
    print(f"{args.stage}: {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters", flush=True)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, betas=(0.9, 0.99),
                            weight_decay=1e-5 if args.stage != "length" else 1e-3)

    def losses(tok, lens, text, drop, rng):
        if args.stage == "mask":
            x, target = corrupt(tok[..., 0], lens, cfg, rng)
            logits = model(x, text, drop, lens)
            loss, acc = masked_token_loss(logits, tok[..., 0], target)
        elif args.stage == "residual":
            q = torch.from_numpy(rng.integers(1, cfg.num_quantizers, size=len(lens)))
            logits = model(tok, q, text, drop, lens)
            valid = torch.arange(tok.shape[1])[None] < lens[:, None]
            loss, acc = masked_token_loss(logits, tok[torch.arange(len(lens)), :, q], valid)
        else:
            logits = model(text)
            loss = F.cross_entropy(logits, lens)
            acc = (logits.argmax(-1) == lens).float().mean()
        return loss, acc

    def step_fn(step: int) -> dict:
        rng = np.random.default_rng(args.seed * 1_000_003 + step)
        tok, lens, text, drop = train.batch(rng, args.batch, cfg.max_tokens, cfg.pad_id)
        if args.stage == "length":  # the length of the whole take, from text only
            takes = rng.choice(len(train), size=args.batch)
            tok, _, text, _ = train.batch(rng, args.batch, cfg.max_tokens, cfg.pad_id, takes)
            lens = torch.from_numpy(np.minimum(train.lengths[takes], cfg.max_tokens))
        loss, acc = losses(tok, lens, text, drop, rng)
        return {"loss": loss, "acc": acc.detach()}

    def eval_fn() -> dict:
        rng = np.random.default_rng(12345)
        tot, accs = [], []
        for start in range(0, len(val), 128):
            takes = np.arange(start, min(start + 128, len(val)))
            tok, lens, text, _ = val.batch(rng, len(takes), cfg.max_tokens, cfg.pad_id, takes)
            if args.stage == "length":
                lens = torch.from_numpy(np.minimum(val.lengths[takes], cfg.max_tokens))
            loss, acc = losses(tok, lens, text, torch.zeros(len(takes)), rng)
            tot.append(float(loss)); accs.append(float(acc))
        return {"val_loss": float(np.mean(tot)), "val_acc": float(np.mean(accs)), "score": float(np.mean(tot))}

    config = {"transformer": cfg.to_dict(), "stage": args.stage, "args": {k: str(v) for k, v in vars(args).items()}}
    final = train_loop(out=out, model=model, opt=opt, steps=args.steps, lr=args.lr,
                       warmup=200 if args.stage != "length" else 50, step_fn=step_fn, eval_fn=eval_fn,
                       config=config, eval_every=250)
    print(json.dumps(final))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
