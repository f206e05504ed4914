"""Write a models folder whose base masked / residual transformers are fine-tuned checkpoints,
the rest of the base (decoder, length estimator) and the other kinds taken from a source folder.

    python -m anyact_export.base_update --mask runs/mask_union/best.pt \\
        --residual runs/residual_union/best.pt --out runs/models_union

`<out>/base/` gets the two new graphs (parity-checked against torch), copies of the source's
decoder and length estimator, and a base.json that keeps the source card's training record under
`previous` beside the fine-tunes' own (steps, validation, arguments). text_encoder and vfe are
symlinked from the source, so `ANYACT_MODELS=<out>` runs the runtime on the new base. condition is
NOT taken over: a cue graph carries its own copy of the base, so the source's would guide the cue
row with the old base and the text rows with the new one. Export one for the new base with
`anyact_export.adapter --base <out>/base/mask_transformer.onnx --out <out>/condition`. To ship,
run `anyact_export.compact` on the result and copy `base/` and `condition/` into models/.
"""
from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import shutil
from pathlib import Path

import torch

from anyact_runtime.cards import BaseCard
from anyact_runtime.resources import MODEL_KINDS
from anyact_training.models.generator import MaskTransformer, ResidualTransformer, load_transformer
from anyact_training.models.recover import check_parity

from .generator import export_mask_graph, export_residual_graph


def _record(path: Path) -> dict:
    st = torch.load(path, map_location="cpu", weights_only=False)
    return {"checkpoint": str(path), "steps": st["step"], "val": st.get("eval"), "args": st["config"].get("args")}


def update_base(src: Path, out: Path, mask: Path | None, residual: Path | None, note: str = "") -> dict:
    if mask is None and residual is None:
        raise ValueError("nothing to update: give --mask and/or --residual")
    src, out = Path(src), Path(out)
    card = json.loads((src / "base" / "base.json").read_text())
    base = out / "base"
    base.mkdir(parents=True, exist_ok=True)
    for name in ("decoder.onnx", "length_estimator.onnx", "mask_transformer.onnx", "residual_transformer.onnx"):
        shutil.copyfile(src / "base" / name, base / name)
    parity, tuned = {}, {}
    for stage, ckpt, cls, export in (("mask", mask, MaskTransformer, export_mask_graph),
                                     ("residual", residual, ResidualTransformer, export_residual_graph)):
        if ckpt is None:
            continue
        model = load_transformer(ckpt, cls)
        if model.c.to_dict() != card["config"]["transformer"]:
            raise ValueError(f"{ckpt}: its transformer config differs from {src / 'base' / 'base.json'}'s")
        path = base / f"{stage}_transformer.onnx"
        export(model, path)
        parity[stage] = check_parity(path, lambda *a, m=model: m(*a), stage, model.c)
        tuned[stage] = _record(Path(ckpt))
    card["previous"] = {"exported": card.get("exported"), "commit": card.get("commit"), "training": card["training"],
                        **({"previous": card["previous"]} if "previous" in card else {})}
    card["training"] = {**card["training"], **{k: {**v, "fine_tuned_from": "previous"} for k, v in tuned.items()}}
    card["exported"] = datetime.date.today().isoformat()
    card["command"] = "python -m anyact_export.base_update (fine-tuned " + ", ".join(tuned) + ")"
    card["parity_max_abs"] = parity
    if note:
        card["note"] = note
    card["graphs"] = {p.name: {"bytes": p.stat().st_size, "sha256": hashlib.sha256(p.read_bytes()).hexdigest()}
                      for p in sorted(base.glob("*.onnx"))}
    BaseCard.from_dict(card).write(base / "base.json")
    for kind in MODEL_KINDS:
        if kind not in ("base", "condition") and (src / kind).exists() and not (out / kind).exists():
            (out / kind).symlink_to((src / kind).resolve())
    return card


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, default=Path("models"), help="the source models folder")
    ap.add_argument("--mask", type=Path, default=None, help="a train_generator --stage mask checkpoint")
    ap.add_argument("--residual", type=Path, default=None, help="a train_generator --stage residual checkpoint")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--note", default="")
    args = ap.parse_args(argv)
    card = update_base(args.models, args.out, args.mask, args.residual, args.note)
    print(json.dumps({k: card[k] for k in ("command", "parity_max_abs", "training")}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
