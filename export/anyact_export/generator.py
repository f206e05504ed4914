"""Export the base generator to ONNX (+ model card) and check parity with torch.

    python -m anyact_export.generator --runs runs --data data/processed --out models/base

Reads runs/{tokenizer,mask,residual,length}/best.pt and data/processed/stats.npz.
"""
from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import subprocess
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from anyact_runtime.cards import BaseCard
from anyact_training.models.generator import LengthEstimator, MaskTransformer, ResidualTransformer, TransformerConfig
from anyact_training.models.tokenizer import RVQVAE, TokenizerConfig

OPSET = 17


class DecoderGraph(nn.Module):
    """tokens (B, N, Q) -> de-normalised features (B, 4N, 257)."""

    def __init__(self, tokenizer: RVQVAE, mean: np.ndarray, std: np.ndarray):
        super().__init__()
        self.tok = tokenizer
        self.register_buffer("mean", torch.from_numpy(np.asarray(mean, np.float32)))
        self.register_buffer("std", torch.from_numpy(np.asarray(std, np.float32)))

    def forward(self, tokens):
        return self.tok.decode(tokens) * self.std + self.mean


def export_onnx(module: nn.Module, args: tuple, path: Path, inputs: list[str], outputs: list[str], dyn: dict) -> None:
    module.eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, args, str(path), input_names=inputs, output_names=outputs,
                          dynamic_axes=dyn, opset_version=OPSET, dynamo=False)


def example_inputs(c: TransformerConfig, b: int = 2, n: int = 7):
    g = torch.Generator().manual_seed(0)
    tokens = torch.randint(0, c.num_codes, (b, n, c.num_quantizers), generator=g)
    text = torch.randn(b, c.text_dim, generator=g)
    drop = torch.tensor([0.0, 1.0] * (b // 2) + [0.0] * (b % 2))
    lengths = torch.full((b,), n, dtype=torch.long)
    q = torch.arange(1, b + 1) % (c.num_quantizers - 1) + 1
    return tokens, text, drop, lengths, q


B_N = {0: "batch", 1: "tokens"}


def export_mask_graph(mask: MaskTransformer, path: Path) -> None:
    tokens, text, drop, lengths, _ = example_inputs(mask.c)
    export_onnx(mask, (tokens[..., 0], text, drop, lengths), path, ["tokens", "text", "drop", "lengths"], ["logits"],
                {"tokens": B_N, "text": {0: "batch"}, "drop": {0: "batch"}, "lengths": {0: "batch"}, "logits": B_N})


def export_residual_graph(residual: ResidualTransformer, path: Path) -> None:
    tokens, text, drop, lengths, q = example_inputs(residual.c)
    export_onnx(residual, (tokens, q, text, drop, lengths), path, ["tokens", "q", "text", "drop", "lengths"], ["logits"],
                {"tokens": B_N, "q": {0: "batch"}, "text": {0: "batch"}, "drop": {0: "batch"}, "lengths": {0: "batch"},
                 "logits": B_N})


def export_decoder_graph(decoder: nn.Module, num_quantizers: int, path: Path) -> None:
    """`decoder`: a DecoderGraph (tokens (B, N, Q) -> de-normalised features)."""
    tokens = torch.zeros(2, 7, num_quantizers, dtype=torch.long)
    export_onnx(decoder, (tokens,), path, ["tokens"], ["features"], {"tokens": B_N, "features": {0: "batch", 1: "frames"}})


def export_models(out: Path, tokenizer: RVQVAE, mask: MaskTransformer, residual: ResidualTransformer,
                  length: LengthEstimator, mean: np.ndarray, std: np.ndarray, card: dict | None = None) -> dict:
    """Write the four graphs and base.json into `out`; returns the card."""
    out.mkdir(parents=True, exist_ok=True)
    c = mask.c
    _, text, _, _, _ = example_inputs(c)
    export_mask_graph(mask, out / "mask_transformer.onnx")
    export_residual_graph(residual, out / "residual_transformer.onnx")
    export_decoder_graph(DecoderGraph(tokenizer, mean, std), c.num_quantizers, out / "decoder.onnx")
    export_onnx(length, (text,), out / "length_estimator.onnx", ["text"], ["logits"],
                {"text": {0: "batch"}, "logits": {0: "batch"}})
    card = dict(card or {})
    card["config"] = {"num_codes": c.num_codes, "num_quantizers": c.num_quantizers, "max_tokens": c.max_tokens,
                      "downsample": 2 ** tokenizer.c.down_t, "fps": 20.0, "feature_dim": tokenizer.c.feature_dim,
                      "transformer": c.to_dict(), "tokenizer": tokenizer.c.to_dict()}
    card["graphs"] = {p.name: {"bytes": p.stat().st_size, "sha256": hashlib.sha256(p.read_bytes()).hexdigest()}
                      for p in sorted(out.glob("*.onnx"))}
    BaseCard.from_dict(card).write(out / "base.json")
    return card


def tiny_models(seed: int = 0):
    """A tiny randomly initialised base generator (for parity tests independent of the weights)."""
    torch.manual_seed(seed)
    tc = TokenizerConfig(width=32, code_dim=16, num_quantizers=3, codebook_size=24, res_depth=1)
    tok = RVQVAE(tc).eval()
    for book in tok.rvq.books:  # random codes (an untrained EMA book is all ~0)
        book.codes.normal_()
    c = TransformerConfig(num_codes=24, d_model=32, n_layers=2, n_heads=2, max_tokens=12, num_quantizers=3, dropout=0.0)
    return tok, MaskTransformer(c).eval(), ResidualTransformer(c).eval(), LengthEstimator(c, hidden=16).eval()


def _load(path: Path, make):
    st = torch.load(path, map_location="cpu", weights_only=False)
    model = make(st["config"])
    model.load_state_dict(st["model"])
    return model.eval(), st


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--data", type=Path, default=Path("data/processed"))
    ap.add_argument("--out", type=Path, default=Path("models/base"))
    ap.add_argument("--residual-layers", type=int, default=0,
                    help="residual layers the runtime samples by default (0: base layer only; see "
                         "`python -m anyact_training.models.evaluator residual-check`)")
    ap.add_argument("--note", default="", help="free text for the card (e.g. measured numbers)")
    args = ap.parse_args(argv)
    tok, st_tok = _load(args.runs / "tokenizer" / "best.pt", lambda cfg: RVQVAE(TokenizerConfig(**cfg["tokenizer"])))
    tcfg = lambda cfg: TransformerConfig(**cfg["transformer"])  # noqa: E731
    mask, st_mask = _load(args.runs / "mask" / "best.pt", lambda cfg: MaskTransformer(tcfg(cfg)))
    res, st_res = _load(args.runs / "residual" / "best.pt", lambda cfg: ResidualTransformer(tcfg(cfg)))
    length, st_len = _load(args.runs / "length" / "best.pt", lambda cfg: LengthEstimator(tcfg(cfg)))
    stats = np.load(args.data / "stats.npz")
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:
        commit = "unknown"
    card = {
        "name": "AnyAct base generator (MoMask-style RVQ-VAE + masked/residual transformers)",
        "exported": datetime.date.today().isoformat(), "commit": commit,
        "command": "make export (python -m anyact_export.generator)",
        "data": "Bandai Namco Research Motion Dataset 1+2 (CC BY-NC 4.0), `make data` train split; non-commercial use",
        "training": {name: {"steps": st["step"], "val": st["eval"], "args": st["config"].get("args")}
                     for name, st in (("tokenizer", st_tok), ("mask", st_mask), ("residual", st_res), ("length", st_len))},
        "sampling": {"residual_layers": args.residual_layers, "steps": 10, "cond_scale": 4.0, "keep_ratio": 0.1,
                     "temperature": 1.0},
        "note": args.note,
    }
    card = export_models(args.out, tok, mask, res, length, stats["mean"], stats["std"], card)
    print(json.dumps({k: v for k, v in card.items() if k != "config"}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
