"""Motion evaluator: a content/style classifier used only to measure the generator honestly.

    python -m anyact_training.models.evaluator train --out runs/evaluator     # ~ minutes on 2 cores
    python -m anyact_training.models.evaluator eval-base                       # `make eval-base`

eval-base generates one motion per val take from its first caption, at the take's length, with
the shipped ONNX base generator (the runtime path), and prints: evaluator accuracy on the real
val motions and on the generated ones (content, style), the ratio (target >= 0.8), and the
Frechet distance between the evaluator's embeddings of real and generated motions.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from anyact_runtime.geometry.metrics import root_relative_mpjpe
from anyact_runtime.motion.features import FPS, motion_to_features

from ..common import FeatureSet, train_loop

WINDOW = 160  # frames (8 s); longer takes are cropped, shorter ones padded with their last frame


class MotionClassifier(nn.Module):
    def __init__(self, n_content: int, n_style: int, feature_dim: int = 257, width: int = 128, embed: int = 128):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv1d(feature_dim, width, 5, padding=2), nn.GELU(),
            nn.Conv1d(width, width, 5, stride=2, padding=2), nn.GELU(),
            nn.Conv1d(width, width, 5, stride=2, padding=2), nn.GELU(),
            nn.Conv1d(width, embed, 3, padding=1))
        self.content = nn.Linear(embed, n_content)
        self.style = nn.Linear(embed, n_style)

    def embed(self, x, lengths):  # x (B, T, D) normalised features; masked mean over time
        h = self.net(x.transpose(1, 2))  # (B, E, T/4)
        t = torch.arange(h.shape[-1])[None] < ((lengths + 3) // 4)[:, None]
        return (h * t[:, None]).sum(-1) / t.sum(-1, keepdim=True).clamp(min=1)

    def forward(self, x, lengths):
        e = self.embed(x, lengths)
        return self.content(F.gelu(e)), self.style(F.gelu(e)), e


def labels(fs: FeatureSet):
    content = [f"{fs.info[n]['dataset']}_{fs.info[n]['content']}" for n in fs.names]
    style = [f"{fs.info[n]['dataset']}_{fs.info[n]['style']}" for n in fs.names]
    return content, style


def pad_batch(seqs: list[np.ndarray]):
    lens = np.array([min(len(s), WINDOW) for s in seqs])
    out = np.zeros((len(seqs), int(lens.max()), seqs[0].shape[1]), np.float32)
    for i, s in enumerate(seqs):
        out[i, :lens[i]] = s[:lens[i]]
        out[i, lens[i]:] = s[lens[i] - 1]
    return torch.from_numpy(out), torch.from_numpy(lens)


@torch.no_grad()
def classify(model: MotionClassifier, seqs: list[np.ndarray]):
    model.eval()
    cs, ss, es = [], [], []
    for i in range(0, len(seqs), 64):
        x, lens = pad_batch(seqs[i:i + 64])
        c, s, e = model(x, lens)
        cs.append(c.argmax(-1).numpy()); ss.append(s.argmax(-1).numpy()); es.append(e.numpy())
    return np.concatenate(cs), np.concatenate(ss), np.concatenate(es)


def frechet(a: np.ndarray, b: np.ndarray) -> float:
    mu1, mu2 = a.mean(0), b.mean(0)
    c1, c2 = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    w1, v1 = np.linalg.eigh(c1)
    s1 = (v1 * np.sqrt(np.clip(w1, 0, None))) @ v1.T
    m = s1 @ c2 @ s1
    tr_sqrt = np.sqrt(np.clip(np.linalg.eigvalsh((m + m.T) / 2), 0, None)).sum()
    return float(((mu1 - mu2) ** 2).sum() + np.trace(c1) + np.trace(c2) - 2 * tr_sqrt)


def train(args) -> int:
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    tr, va = FeatureSet(args.data, "train"), FeatureSet(args.data, "val")
    tc, ts = labels(tr)
    vc, vs = labels(va)
    contents, styles = sorted(set(tc)), sorted(set(ts))
    ci, si = {c: i for i, c in enumerate(contents)}, {s: i for i, s in enumerate(styles)}
    ytc, yts = np.array([ci[c] for c in tc]), np.array([si[s] for s in ts])
    yvc, yvs = np.array([ci[c] for c in vc]), np.array([si[s] for s in vs])
    model = MotionClassifier(len(contents), len(styles))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-2)

    def step_fn(step):
        rng = np.random.default_rng(step)
        idx = rng.choice(len(tr), size=64)
        seqs = []
        for i in idx:
            x = tr.take(i)
            off = int(rng.integers(0, max(1, len(x) - WINDOW + 1)))
            seqs.append(x[off:off + WINDOW])
        x, lens = pad_batch(seqs)
        c, s, _ = model(x, lens)
        loss = F.cross_entropy(c, torch.from_numpy(ytc[idx])) + F.cross_entropy(s, torch.from_numpy(yts[idx]))
        return {"loss": loss}

    def eval_fn():
        pc, ps, _ = classify(model, [va.take(i) for i in range(len(va))])
        acc_c, acc_s = float((pc == yvc).mean()), float((ps == yvs).mean())
        return {"content_acc": acc_c, "style_acc": acc_s, "score": -(acc_c + acc_s)}

    cfg = {"contents": contents, "styles": styles, "window": WINDOW}
    final = train_loop(out=args.out, model=model, opt=opt, steps=args.steps, lr=1e-3, warmup=50,
                       step_fn=step_fn, eval_fn=eval_fn, config=cfg, eval_every=250)
    print(json.dumps(final))
    return 0


def load_evaluator(path: Path) -> tuple[MotionClassifier, dict]:
    st = torch.load(path, map_location="cpu", weights_only=False)
    cfg = st["config"]
    m = MotionClassifier(len(cfg["contents"]), len(cfg["styles"]))
    m.load_state_dict(st["model"])
    return m.eval(), cfg


def eval_base(args) -> int:
    from anyact_runtime.generation.generator import BaseGenerator

    torch.set_num_threads(args.threads)
    model, cfg = load_evaluator(args.evaluator / "best.pt")
    va = FeatureSet(args.data, "val")
    vc, vs = labels(va)
    ci, si = {c: i for i, c in enumerate(cfg["contents"])}, {s: i for i, s in enumerate(cfg["styles"])}
    yc, ys = np.array([ci[c] for c in vc]), np.array([si[s] for s in vs])
    from anyact_runtime.generation.generator import SampleOptions
    gen = BaseGenerator(args.models / "base" if args.models else None)
    opts = SampleOptions(residual_layers=args.residual_layers, temperature=args.temperature)
    real = [va.take(i) for i in range(len(va))]
    fake = []
    for i, name in enumerate(va.names):
        seconds = min(len(real[i]) / FPS, gen.max_seconds)
        m = gen.generate(va.info[name]["captions"][0], seconds=seconds, seed=i, opts=opts)
        fake.append(((motion_to_features(m) - va.mean) / va.std).astype(np.float32))
    rc, rs, re = classify(model, real)
    gc, gs, ge = classify(model, fake)
    tr = FeatureSet(args.data, "train")
    _, _, te = classify(model, [tr.take(i) for i in range(len(tr))])
    res = {"val_takes": len(real),
           "real_content_acc": float((rc == yc).mean()), "gen_content_acc": float((gc == yc).mean()),
           "real_style_acc": float((rs == ys).mean()), "gen_style_acc": float((gs == ys).mean()),
           "fid_real_vs_gen": frechet(re, ge),
           "fid_real_train_vs_real_val": frechet(te, re),  # the scale of this embedding's FID
           "sampling": {"residual_layers": opts.residual_layers if opts.residual_layers is not None
                        else gen.default_residual_layers, "temperature": opts.temperature}}
    res["content_ratio"] = res["gen_content_acc"] / max(res["real_content_acc"], 1e-9)
    res["target_content_ratio"] = 0.8
    print("| metric | value |\n|---|---|")
    for k, v in res.items():
        print(f"| {k} | {v:.4f} |" if isinstance(v, float) else f"| {k} | {v} |")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


def residual_check(args) -> int:
    """How much do the residual layers help? Val takes (every 3rd, <= 200 frames): encode with
    the tokenizer, keep the true base layer, then decode with (i) the base layer only, (ii) the
    residual transformer's greedy layers, (iii) its sampled layers (top 10%, temperature 1),
    (iv) all true layers. Prints root-aligned MPJPE (mm) of the FK joints for each."""
    from anyact_runtime.motion.features import features_to_motion

    from ..data.tokens import load_tokenizer
    from .generator import ResidualTransformer, load_transformer

    torch.set_num_threads(args.threads)
    tok = load_tokenizer(args.runs / "tokenizer" / "best.pt")
    res = load_transformer(args.runs / "residual" / "best.pt", ResidualTransformer)
    va = FeatureSet(args.data, "val")
    text = np.load(args.tokens / "captions.npz")["vectors"]
    cap = np.load(args.tokens / "val.npz")["caption_ids"]
    out = {"base_layer_only": [], "residual_greedy": [], "residual_sampled": [], "all_true_layers": []}
    nq = res.c.num_quantizers
    for i in range(0, len(va), 3):
        x = va.take(i)
        x = x[: len(x) // 4 * 4][:200]
        idx = tok.encode(torch.from_numpy(x)[None])
        jg = features_to_motion(x * va.std + va.mean).joints()

        def mpjpe(ix, jg=jg):
            with torch.no_grad():
                rec = tok.decode(ix)[0].numpy()
            return root_relative_mpjpe(features_to_motion(rec * va.std + va.mean).joints(), jg)

        q0 = idx.clone()
        q0[..., 1:] = -1
        out["base_layer_only"].append(mpjpe(q0))
        out["all_true_layers"].append(mpjpe(idx))
        tv, n = torch.from_numpy(text[cap[i, 0]])[None], idx.shape[1]
        for key in ("residual_greedy", "residual_sampled"):
            t = q0.clone()
            g = torch.Generator().manual_seed(i)
            for q in range(1, nq):
                with torch.no_grad():
                    lg = res(t, torch.tensor([q]), tv, torch.zeros(1), torch.tensor([n]))
                if key == "residual_greedy":
                    t[..., q] = lg.argmax(-1)
                else:
                    kth = torch.topk(lg, max(1, lg.shape[-1] // 10), -1).values[..., -1:]
                    probs = lg.masked_fill(lg < kth, -1e9).softmax(-1)[0]
                    t[0, :, q] = torch.multinomial(probs, 1, generator=g)[:, 0]
            out[key].append(mpjpe(t))
    res_ = {k: round(float(np.mean(v)), 2) for k, v in out.items()}
    res_["takes"] = len(out["base_layer_only"])
    print(json.dumps(res_, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(res_, indent=1))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("--data", type=Path, default=Path("data/processed"))
    t.add_argument("--out", type=Path, default=Path("runs/evaluator"))
    t.add_argument("--steps", type=int, default=1500)
    t.add_argument("--threads", type=int, default=2)
    e = sub.add_parser("eval-base")
    e.add_argument("--data", type=Path, default=Path("data/processed"))
    e.add_argument("--evaluator", type=Path, default=Path("runs/evaluator"))
    e.add_argument("--models", type=Path, default=None)
    e.add_argument("--threads", type=int, default=2)
    e.add_argument("--json", default=None)
    e.add_argument("--residual-layers", type=int, default=None, help="default: the model card's")
    e.add_argument("--temperature", type=float, default=1.0)
    r = sub.add_parser("residual-check")
    r.add_argument("--data", type=Path, default=Path("data/processed"))
    r.add_argument("--tokens", type=Path, default=Path("data/tokens"))
    r.add_argument("--runs", type=Path, default=Path("runs"))
    r.add_argument("--threads", type=int, default=2)
    r.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    return {"train": train, "eval-base": eval_base, "residual-check": residual_check}[args.cmd](args)


if __name__ == "__main__":
    raise SystemExit(main())
