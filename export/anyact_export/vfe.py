"""Export the keypoint heads to ONNX with their cards (models/vfe/{human,animal}.{onnx,json}).

    python -m anyact_export.vfe --runs runs --out models/vfe

Graph: ``image`` (B, 3, S, S) float32 RGB in [0, 1] -> ``heatmaps`` (B, K, S/4, S/4). The card
holds the input size, stride, keypoint names, the training command/steps and the validation
PCK of the checkpoint (and the graph's sha256).
"""
from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import torch

from anyact_runtime.cards import HeadCard
from anyact_training.models.keypoint_head import HeadConfig, KeypointNet

from .generator import export_onnx


def export_head(model: KeypointNet, path: Path, card: dict | None = None) -> dict:
    path.parent.mkdir(parents=True, exist_ok=True)
    s = model.c.input_size
    x = torch.rand(2, 3, s, s, generator=torch.Generator().manual_seed(0))
    export_onnx(model.eval(), (x,), path, ["image"], ["heatmaps"], {"image": {0: "batch"}, "heatmaps": {0: "batch"}})
    card = dict(card or {})
    card.update(input_size=s, stride=model.c.stride, head=model.c.to_dict(),
                graph={"file": path.name, "bytes": path.stat().st_size,
                       "sha256": hashlib.sha256(path.read_bytes()).hexdigest()})
    HeadCard.from_dict(card).write(path.with_suffix(".json"))
    return card


def tiny_head(num_keypoints: int = 17, size: int = 64, seed: int = 0) -> KeypointNet:
    torch.manual_seed(seed)
    m = KeypointNet(HeadConfig(num_keypoints=num_keypoints, input_size=size, widths=(8, 8, 16, 16), blocks=(1, 1, 1, 1)))
    for mod in m.modules():  # non-trivial BatchNorm statistics so the folding is exercised
        if isinstance(mod, torch.nn.BatchNorm2d):
            mod.running_mean.uniform_(-0.2, 0.2)
            mod.running_var.uniform_(0.5, 1.5)
    return m.eval()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, default=Path("runs"))
    ap.add_argument("--out", type=Path, default=Path("models/vfe"))
    ap.add_argument("--kinds", nargs="+", default=["human", "animal"])
    args = ap.parse_args(argv)
    cards = {}
    for kind in args.kinds:
        st = torch.load(args.runs / f"keypoints_{kind}" / "best.pt", map_location="cpu", weights_only=False)
        model = KeypointNet(HeadConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in st["config"]["head"].items()}))
        model.load_state_dict(st["model"])
        card = {"name": f"AnyAct {kind} keypoint head", "kind": kind, "keypoints": st["config"]["keypoints"],
                "command": f"python -m anyact_training.stages.train_keypoints --kind {kind} (make train-vfe), "
                           f"then python -m anyact_export.vfe (make export-vfe)",
                "data": "synthetic pyrender renders (python -m anyact_training.synth.keypoints)",
                "training": {"steps": st["step"], "val": st["eval"], "args": st["config"]["args"]}}
        cards[kind] = export_head(model, args.out / f"{kind}.onnx", card)
    print(json.dumps(cards, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
