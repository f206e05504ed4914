"""Re-export only the base's decoder after `train_tokenizer --frozen-decoder --tune-decoder`.

    python -m anyact_export.decoder --tokenizer runs/tokenizer_ft/last.pt --out models/base

The codebooks were fixed during that fine-tuning, so the shipped masked and residual transformers'
tokens keep their meaning; only `decoder.onnx` changes (same inputs, outputs and de-normalisation).
The card (base.json) gets the new graph's hash and a `decoder_finetune` entry with the run's
numbers; the previous decoder's training entry stays beside it.
"""
from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np
import torch

from anyact_runtime.cards import BaseCard
from anyact_training.data.tokens import load_tokenizer
from anyact_training.errors import TrainingError, run_main
from anyact_training.models.recover import graph_weights

from .generator import DecoderGraph, export_decoder_graph


def export_decoder(tokenizer_ckpt: Path, out: Path) -> dict:
    st = torch.load(tokenizer_ckpt, map_location="cpu", weights_only=False)
    graph = st["config"].get("frozen_decoder")
    if not graph:
        raise TrainingError(f"error: {tokenizer_ckpt} was not trained against a shipped decoder (--frozen-decoder)")
    old = graph_weights(Path(graph))
    tok = load_tokenizer(tokenizer_ckpt)
    for q, book in enumerate(tok.rvq.books):  # the point of the fine-tuning: the codebooks did not move
        # (up to fp16 rounding: the shipped graph may store its weights as fp16, anyact_export.compact)
        if not np.allclose(book.codes.numpy(), old[f"tok.rvq.books.{q}.codes"], rtol=2 ** -10, atol=1e-6):
            raise TrainingError(f"error: codebook {q} of {tokenizer_ckpt} differs from {graph}'s: "
                             "the base's tokens would change meaning")
    path = out / "decoder.onnx"
    export_decoder_graph(DecoderGraph(tok, old["mean"], old["std"]), tok.c.num_quantizers, path)
    card_path = out / "base.json"
    card = BaseCard.load(card_path).raw
    card.setdefault("graphs", {})[path.name] = {"bytes": path.stat().st_size,
                                               "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    card["decoder_finetune"] = {
        "command": "make tune-decoder, then python -m anyact_export.decoder",
        "what": "encoder trained against the shipped decoder, then encoder + decoder fine-tuned on the train split plus "
                "the procedural families (anyact_training.synth.motion) with the 6 codebooks fixed",
        "steps": st["step"], "val": st.get("eval"), "args": st["config"].get("args")}
    BaseCard.from_dict(card).write(card_path)
    return card["decoder_finetune"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tokenizer", type=Path, default=Path("runs/tokenizer_ft/last.pt"))
    ap.add_argument("--out", type=Path, default=Path("models/base"))
    args = ap.parse_args(argv)
    print(json.dumps(export_decoder(args.tokenizer, args.out), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
