"""Export the frozen base masked transformer + the 2D local adapter as ONE graph.

    python -m anyact_export.adapter --base models/base/mask_transformer.onnx \
        --adapter runs/adapter2/best.pt --out models/condition

Graph `mask_transformer_cue.onnx`: (tokens (B,N) int64, text (B,384), drop (B,), lengths (B,)
int64, cue (B,4N,30) float32 = normalised 2D cue 10x2 + mask 10 per frame, cue_drop (B,)) ->
logits (B,N,C). cue_drop = 1 switches the adapter off (the row is then the plain base), so the
three guidance rows u / t / tc run batched in one session.run. One graph (base + adapter) was
chosen over an adapter graph feeding per-layer residuals into the base graph: the latter has to
move n_layers x (B, N+1, D) tensors between two sessions per step for no saving.
"""
from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import torch
import torch.nn as nn

from anyact_runtime.cards import read_card, write_card
from anyact_runtime.cue.layout import LOCAL2D_DIM, TOKEN_STRIDE
from anyact_training.adapters.adapter import Adapter, adapted_logits

from .generator import export_onnx


class CueMaskGraph(nn.Module):
    def __init__(self, base, adapter: Adapter):
        super().__init__()
        self.base, self.adapter = base.eval(), adapter.eval()

    def forward(self, tokens, text, drop, lengths, cue, cue_drop):
        res = self.adapter(self.base.embed(tokens, text, drop), cue, lengths, cue_drop)
        return adapted_logits(self.base, tokens, text, drop, lengths, [res])


def export_cue_module(module: nn.Module, path: Path) -> None:
    """Write a CueMaskGraph (base + local adapter) as the cue graph."""
    c = module.base.c
    g = torch.Generator().manual_seed(0)
    b, n = 3, 7
    args = (torch.randint(0, c.num_codes, (b, n), generator=g), torch.randn(b, c.text_dim, generator=g),
            torch.tensor([1.0, 0.0, 0.0]), torch.full((b,), n, dtype=torch.long),
            torch.randn(b, TOKEN_STRIDE * n, LOCAL2D_DIM, generator=g), torch.tensor([1.0, 1.0, 0.0]))
    bn = {0: "batch", 1: "tokens"}
    export_onnx(module, args, path, ["tokens", "text", "drop", "lengths", "cue", "cue_drop"], ["logits"],
                {"tokens": bn, "text": {0: "batch"}, "drop": {0: "batch"}, "lengths": {0: "batch"},
                 "cue": {0: "batch", 1: "frames"}, "cue_drop": {0: "batch"}, "logits": bn})


def export_cue_graph(out: Path, base, adapter: Adapter, card: dict | None = None) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    path = out / "mask_transformer_cue.onnx"
    export_cue_module(CueMaskGraph(base, adapter), path)
    card = dict(card or {})
    card["graph"] = {"file": path.name, "bytes": path.stat().st_size, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    card["cue_channels"] = "per frame: 10 x (x, y) normalised cue joints (order of CUE_JOINT_NAMES), then 10 mask flags"
    write_card(out / "condition.json", card)
    return card


def main(argv=None) -> int:
    from anyact_training.stages.train_adapters import AdapterBundle, load_base
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, default=Path("models/base/mask_transformer.onnx"),
                    help="the frozen base: the shipped graph (recovered exactly) or a runs/mask/best.pt")
    ap.add_argument("--adapter", type=Path, default=Path("runs/adapter2/best.pt"))
    ap.add_argument("--out", type=Path, default=Path("models/condition"))
    ap.add_argument("--results", type=Path, default=Path("results/condition.json"),
                    help="make eval's numbers, copied into the card")
    ap.add_argument("--ood-results", type=Path, default=Path("results/condition_ood.json"),
                    help="make eval-ood's numbers (its whole store, or a JSON summary of the runs that matter)")
    ap.add_argument("--recipe", default=None, help="the card's recipe (default: make train-adapter1/2's)")
    ap.add_argument("--command", default="make export-condition", help="the card's command (how this graph was written)")
    args = ap.parse_args(argv)
    base = load_base(args.base)
    st = torch.load(args.adapter, map_location="cpu", weights_only=False)
    bundle = AdapterBundle(base, 2, st["config"]["ablation"])
    bundle.load_state_dict(st["model"])
    previous = None
    old_card = args.out / "condition.json"
    if old_card.exists():
        old = read_card(old_card)
        previous = old.get("previous") if old.get("training", {}).get("val") == st["eval"] else {
            k: old[k] for k in ("name", "data", "recipe", "training", "evaluation") if k in old}
    card = {"name": "AnyAct 2D local adapter (2D-LA) on the frozen base", "command": args.command,
            "data": "make data -> make adapter-data: the train split of Bandai-Namco Research Motion Dataset 1+2 "
                    "(CC BY-NC 4.0) + CMU subjects 1-7 (retargeted) + procedural families (anyact_training.synth.motion), "
                    "each take plus 2 motion-level augmented copies (time warp, smooth warp, mirror, recombination); "
                    "4 random virtual cameras per take with the cue-level augmentation (non-human proportions, "
                    "crouched root, arms to the ground, head forward) on top of the session-2 one",
            "recipe": "frozen base recovered from models/base; stage 1 (make train-adapter1): 3D-LA (blocks warm-started "
                      "from the session-2 2D-LA) + 3D-GA, CE + 0.01 L_O; stage 2 (make train-adapter2): 2D-LA (warm-started "
                      "from the session-2 2D-LA) + 3D-GA with 3D-LA frozen, CE + 0.01 L_O + 10 L_3D; batch 32, AdamW "
                      "lr 2e-4 cosine, cue dropout 0.1, 3D-GA input dropout 0.3, text dropout on cue rows 0.3 neutral "
                      "/ 0.2 empty",
            "training": {"steps": st["step"], "val": st["eval"], "config": st["config"]}}
    if args.recipe:
        card["recipe"] = args.recipe
    if args.results and args.results.exists():
        card["evaluation"] = {"command": "make eval", **json.loads(args.results.read_text())}
    if args.ood_results and args.ood_results.exists():
        card["evaluation_ood"] = {"command": "make eval-ood", **json.loads(args.ood_results.read_text())}
    if previous:
        card["previous"] = previous
    print(json.dumps(export_cue_graph(args.out, base, bundle.local, card), indent=1)[:2000])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
