"""Are an adapter-data build's tokens the frozen base's own tokens?

    python -m anyact_training.eval.token_dialect --tokens data/adapter_s8 --tokens data/adapter_s7 \
        --out results/token_dialect.md

The adapters learn to move the frozen masked transformer towards the base-layer tokens of
`make adapter-data`. Those tokens come from an encoder (`--encoder` of `adapter_data`). If that
encoder is not the one the base was trained on, the same motion gets other codes, and every
adapter trained on the build spends its capacity shifting the base to that other "dialect"
instead of following the cue. The session-2 encoder is lost (runs/ does not survive a machine);
`make encoder` trains one against the shipped decoder and codebooks, `make tune-decoder` then
fine-tunes encoder *and* decoder, so its tokens are meant for its own decoder.

For each build this reports, on the Bandai val takes (what the base was trained and validated on):

* the shipped base's masked-token cross-entropy and accuracy with each take's caption, exactly as
  `train_generator`'s validation (the same corruption, label smoothing 0.1), averaged over 3
  seeded corruptions; the base card's own validation numbers (on the session-2 tokens) are the
  reference line;
* the shipped decoder's root-relative MPJPE (mm) decoding the build's tokens (all layers)
  against the take's own joints, the median over the takes;
* the share of base-layer tokens equal to the first build's.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from anyact_runtime.geometry.metrics import root_relative_mpjpe
from anyact_runtime.motion.features import FPS, features_to_motion
from anyact_runtime.sessions import session

from ..errors import TrainingError, run_main
from ..models.recover import mask_transformer_from_onnx
from ..stages.train_adapters import ConditionSet
from ..stages.train_generator import corrupt, masked_token_loss

REPEATS = 3
BATCH = 128


def base_ce(base, cs: ConditionSet, takes: np.ndarray) -> tuple[float, float]:
    """Mean masked-token CE (label smoothing 0.1) and accuracy of the base, text-conditioned."""
    c = base.c
    ces, accs = [], []
    for rep in range(REPEATS):
        rng = np.random.default_rng(12345 + rep)
        for s in range(0, len(takes), BATCH):
            tok, lens, text, *_ = cs.cond_batch(rng, len(takes[s:s + BATCH]), c.max_tokens, c.pad_id, takes[s:s + BATCH])
            x, target = corrupt(tok, lens, c, rng)
            with torch.no_grad():
                logits = base(x, text, torch.zeros(len(lens)), lens)
            ce, acc = masked_token_loss(logits, tok, target)
            ces.append(float(ce))
            accs.append(float(acc))
    return float(np.mean(ces)), float(np.mean(accs))


def decoder_mpjpe(decoder, tokens: np.ndarray, joints: np.ndarray) -> float:
    """Root-relative MPJPE (mm) of the shipped decoder's motion from (N, Q) tokens against (F, 22, 3) joints."""
    feats = decoder.run(None, {"tokens": tokens[None].astype(np.int64)})[0][0]
    jp = features_to_motion(feats.astype(np.float64), FPS).joints()
    n = min(len(jp), len(joints))
    return root_relative_mpjpe(jp[:n], joints[:n])


def truth_joints(processed: Path) -> dict[str, np.ndarray]:
    d = np.load(processed / "val.npz")
    return {str(n): features_to_motion(d["features"][s:s + k].astype(np.float64), FPS).joints()
            for n, s, k in zip(d["names"], d["starts"], d["lengths"])}


def measure(builds: list[Path], processed: Path, base_graph: Path, decoder_graph: Path, limit: int | None) -> dict:
    base = mask_transformer_from_onnx(base_graph).eval()
    decoder = session(decoder_graph)
    truth = truth_joints(processed)
    rows, first = [], None
    for build in builds:
        if not (build / "val.npz").exists():
            raise TrainingError(f"--tokens {build}: no val.npz (is it `make adapter-data`'s output?)")
        cs = ConditionSet(build, None, "val")
        takes = np.array([i for i in range(len(cs.names)) if cs.sources[i] == "bandai"], np.int64)[:limit]
        if not len(takes):
            raise TrainingError(f"--tokens {build}: no Bandai val take")
        ce, acc = base_ce(base, cs, takes)
        per_take = {cs.names[i]: cs.tokens[cs.starts[i]:cs.starts[i] + cs.lengths[i]] for i in takes}
        missing = [n for n in per_take if n not in truth]
        if missing:
            raise TrainingError(f"--tokens {build}: val take {missing[0]!r} is not in {processed}/val.npz "
                                f"(built from another `make data`)")
        mm = float(np.median([decoder_mpjpe(decoder, t, truth[n][: 4 * len(t)]) for n, t in per_take.items()]))
        if first is None:
            first = per_take
        common = [n for n in per_take if n in first]
        agree = float(np.mean(np.concatenate([first[n][:, 0] == per_take[n][:, 0] for n in common])))
        summary = json.loads((build / "summary.json").read_text()) if (build / "summary.json").exists() else {}
        rows.append({"build": str(build), "encoder": summary.get("encoder", "not recorded"), "takes": len(takes),
                     "base_ce": ce, "base_acc": acc, "decoder_mpjpe_mm": mm, "agree_with_first": agree})
    return {"rows": rows}


def report(res: dict, base_card: Path, command: str) -> str:
    raw = json.loads(base_card.read_text()) if base_card.exists() else {}
    card = raw.get("training", {}).get("mask", {}).get("val", {})
    lines = ["# Token dialect: are the adapters' target tokens the base's own?", "",
             f"Command: `{command}`. Base: `{base_card.parent}`. Bandai val takes; module docstring for the definitions.", "",
             "| tokens | encoder | base CE | base accuracy | shipped decoder MPJPE (mm) | base tokens equal to the first row's |",
             "|---|---|---|---|---|---|"]
    if card and "previous" in raw:  # a fine-tuned base (anyact_export.base_update): its card's val is its own build's
        build = raw["training"]["mask"].get("args", {}).get("tokens", "?")
        lines.append(f"| the fine-tune's own val (card `{base_card}`: {build}, all its sources) | | "
                     f"{card['val_loss']:.3f} | {card['val_acc']:.3f} | | |")
    elif card:
        lines.append(f"| session-2 tokens (base card, `{base_card}`) | runs/tokenizer (lost) | "
                     f"{card['val_loss']:.3f} | {card['val_acc']:.3f} | | |")
    for r in res["rows"]:
        lines.append(f"| `{r['build']}` ({r['takes']} takes) | `{r['encoder']}` | {r['base_ce']:.3f} | {r['base_acc']:.3f} | "
                     f"{r['decoder_mpjpe_mm']:.1f} | {r['agree_with_first']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tokens", type=Path, action="append", required=True, help="an adapter-data build (repeatable)")
    ap.add_argument("--data", type=Path, default=Path("data/processed"))
    ap.add_argument("--base", type=Path, default=Path("models/base/mask_transformer.onnx"))
    ap.add_argument("--decoder", type=Path, default=Path("models/base/decoder.onnx"))
    ap.add_argument("--limit", type=int, default=None, help="first N Bandai val takes (a smoke test)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    res = measure(args.tokens, args.data, args.base, args.decoder, args.limit)
    command = "python -m anyact_training.eval.token_dialect " + " ".join(map(str, sys.argv[1:] if argv is None else argv))
    text = report(res, args.base.with_name("base.json"), command)
    print(text)
    if args.out:
        args.out.write_text(text)
        args.out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
