"""Export a head trained on frozen BlazePose features as ONE keypoint-head graph + card.

    python -m anyact_export.vfe_bp --run runs/keypoints_animal_bp --out runs/animal_bp

Graph (what :class:`anyact_runtime.vfe.heads.KeypointHead` runs, unchanged): ``image`` (1, 3, 256,
256) float32 RGB in [0, 1] -> Transpose to NHWC -> the BlazePose-lite landmark graph cut at its
two feature tensors (:func:`anyact_training.stages.train_keypoints_bp.cut_backbone`, weights as
stored in models/vfe/blazepose.onnx) -> the trained :class:`FeatureHead` -> ``heatmaps`` (1, K,
64, 64). Batch 1: the runtime runs one crop at a time. Writes {kind}.onnx and {kind}.json.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import re
import tempfile
from pathlib import Path

import onnx
import onnx.compose
import torch
from onnx import TensorProto, helper

from anyact_runtime.cards import HeadCard
from anyact_training.models.keypoint_head import FeatureHead, FeatureHeadConfig
from anyact_training.stages.train_keypoints_bp import BACKBONE_INPUT, COARSE, FINE, cut_backbone

from .generator import export_onnx


def _nchw_to_nhwc(size: int, opset) -> onnx.ModelProto:
    node = helper.make_node("Transpose", ["image"], ["image_nhwc"], perm=[0, 2, 3, 1])
    g = helper.make_graph([node], "nchw_to_nhwc",
                          [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, size, size])],
                          [helper.make_tensor_value_info("image_nhwc", TensorProto.FLOAT, [1, size, size, 3])])
    return helper.make_model(g, opset_imports=opset)


def build_graph(model: FeatureHead, path: Path, backbone_src: Path | None = None) -> None:
    s = model.c.input_size
    with tempfile.TemporaryDirectory() as tmp:
        bb = onnx.load(str(cut_backbone(Path(tmp) / "backbone.onnx", backbone_src)))
        g = torch.Generator().manual_seed(0)
        fine = torch.rand(1, model.c.fine, s // 4, s // 4, generator=g)
        coarse = torch.rand(1, model.c.coarse, s // 32, s // 32, generator=g)
        export_onnx(model.eval(), (fine, coarse), Path(tmp) / "head.onnx", ["fine", "coarse"], ["heatmaps"], {})
        head = onnx.load(str(Path(tmp) / "head.onnx"))
    ir = max(bb.ir_version, head.ir_version)
    pre = _nchw_to_nhwc(s, list(bb.opset_import))
    for m in (bb, head, pre):
        m.ir_version = ir
    # keep the head's opset domains compatible with the backbone's (both ONNX opset 17)
    head.ClearField("opset_import")
    head.opset_import.extend(bb.opset_import)
    front = onnx.compose.merge_models(pre, bb, io_map=[("image_nhwc", BACKBONE_INPUT)])
    head = onnx.compose.add_prefix(head, "head/", rename_inputs=False, rename_outputs=False)
    full = onnx.compose.merge_models(front, head, io_map=[(FINE, "fine"), (COARSE, "coarse")],
                                     outputs=["heatmaps"])
    full.graph.name = "anyact_keypoint_head_bp"
    onnx.checker.check_model(full)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(full, str(path))


def features_meta(targs: dict) -> list[dict]:
    """The ``features.json`` of each feature folder a run trained on (``--features`` and ``--extra``;
    ``{"folder": ..., "recorded": False}`` for a folder made before the file was written)."""
    extra = targs.get("extra") or []
    if isinstance(extra, str):  # runs before session 14 kept the list's repr
        extra = re.findall(r"PosixPath\('([^']*)'\)", extra)
    out = []
    for folder in [targs["features"], *extra]:
        f = Path(folder) / "features.json"
        out.append({"folder": str(folder), **json.loads(f.read_text())} if f.is_file() else
                   {"folder": str(folder), "recorded": False})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, default=Path("runs/keypoints_animal_bp"))
    ap.add_argument("--out", type=Path, default=Path("runs/animal_bp"))
    args = ap.parse_args(argv)
    st = torch.load(args.run / "best.pt", map_location="cpu", weights_only=False)
    cfg = st["config"]
    model = FeatureHead(FeatureHeadConfig(**cfg["head"]))
    model.load_state_dict(st["model"])
    kind = cfg["kind"]
    path = args.out / f"{kind}.onnx"
    build_graph(model, path)
    targs = cfg["args"]
    feats = features_meta(targs)
    bys = sorted({f["bystanders"] for f in feats if f.get("bystanders")})
    card = {"name": f"AnyAct {kind} keypoint head on BlazePose-lite features", "kind": kind,
            "keypoints": cfg["keypoints"],
            "command": f"make vfe-bp-data{''.join(f' BYSTANDERS={b:g}' for b in bys)} (256-px renders: animals seed 0 "
                       "8000 + 600 val, seed 1 8000; humans 2000 + 200 as negatives; then train_keypoints_bp features"
                       f"{', a rendered person pasted beside a share of the animals' if bys else ''}), "
                       f"python -m anyact_training.stages.train_keypoints_bp train --kind {kind} --steps {targs['steps']} "
                       f"(make train-vfe-bp; all arguments in training.args), "
                       f"python -m anyact_export.vfe_bp --run {args.run} --out {args.out} (make export-vfe-bp)",
            "data": "synthetic pyrender renders (python -m anyact_training.synth.keypoints), 256 px",
            "backbone": {"graph": "models/vfe/blazepose.onnx (pose_landmark_lite, MediaPipe), frozen, weights as stored there",
                         "tensors": [FINE, COARSE]},
            "licence": "backbone: Apache-2.0 (MediaPipe BlazePose, Google; see blazepose.json); head: trained here on "
                       "our renders, CC BY-NC 4.0 because its negatives are human renders posed by the Bandai Namco data "
                       "(as for the human head)",
            "training": {"steps": st["step"], "val": st["eval"], "args": targs, "features": feats},
            "input_size": model.c.input_size, "stride": model.c.stride, "head": model.c.to_dict(),
            "graph": {"file": path.name, "bytes": path.stat().st_size,
                      "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}}
    HeadCard.from_dict(card).write(path.with_suffix(".json"))
    print(json.dumps(card, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
