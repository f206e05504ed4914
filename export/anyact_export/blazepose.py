"""Convert MediaPipe BlazePose's landmark model (npm ``@mediapipe/pose``, Apache-2.0) to ONNX.

    make blazepose        # = PYTHONPATH=runtime:export $(TFENV)/bin/python -m anyact_export.blazepose --out models/vfe

Steps: ``npm pack @mediapipe/pose`` into a temporary folder (or ``--package DIR`` with the
unpacked package), ``tf2onnx`` 1.17 ``--tflite pose_landmark_<variant>.tflite --opset 17``
(``numpy.product`` is aliased to ``numpy.prod`` first: tf2onnx still calls it, numpy 2 removed
it), weights stored as fp16 + int8 residual (:func:`anyact_export.fp16_storage.store_fp16`, compute
stays fp32), a parity check against the TFLite original (PyPI ``ai-edge-litert``: landmarks of
random crops and of a synthetic render, in pixels of the 256-px crop), and the card
``blazepose.json`` beside the graph.

Needs ``tensorflow-cpu`` and ``tf2onnx`` (and ``ai-edge-litert`` for the parity check): the
``[blazepose]`` extra. They resolve with the project's pins (``pip install --dry-run`` into the
full environment only adds packages), but ``make blazepose`` installs them into their own
environment (``$(TFENV)``, default ``build/tfenv``) and runs this module from the checkout
(``PYTHONPATH=runtime:export``), so the project's environment never holds tensorflow; the
runtime never needs them. Variant: ``lite`` is shipped (2.6 MB in the wheel); ``full`` (6.0 MB) would
push the wheel past its 100 MB limit (``tests/test_wheel.py``).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

from anyact_runtime.cards import BlazePoseCard

NPM_PACKAGE = "@mediapipe/pose"
OPSET = 17


def npm_pack(dest: Path) -> Path:
    """``npm pack @mediapipe/pose`` into ``dest`` and unpack it; returns the package folder."""
    out = subprocess.run(["npm", "pack", NPM_PACKAGE], cwd=dest, check=True, capture_output=True, text=True)
    tgz = dest / out.stdout.strip().splitlines()[-1]
    with tarfile.open(tgz) as t:
        t.extractall(dest, filter="data")
    return dest / "package"


def convert(tflite: Path, onnx_path: Path) -> None:
    if not hasattr(np, "product"):
        np.product = np.prod  # tf2onnx 1.17 calls numpy.product (removed in numpy 2)
    from tf2onnx import convert as tfconvert
    argv = sys.argv
    sys.argv = ["tf2onnx.convert", "--tflite", str(tflite), "--output", str(onnx_path), "--opset", str(OPSET)]
    try:
        tfconvert.main()
    finally:
        sys.argv = argv


def _render_crop() -> np.ndarray:
    """A 256 x 256 RGB crop of one of our own synthetic renders of a person (for parity)."""
    from anyact_runtime.testing.synthetic import procedural_figure, render_clip
    with tempfile.TemporaryDirectory() as d:
        clip = render_clip(procedural_figure(8), Path(d) / "p.mp4")
        import cv2
        cap = cv2.VideoCapture(str(clip.path))
        ok, frame = cap.read()
        cap.release()
    rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    return cv2.resize(rgb, (256, 256))


def parity(tflite: Path, onnx_path: Path, n_random: int = 4) -> dict:
    """Max |landmark difference| (crop pixels), presence difference: ONNX vs the TFLite file."""
    import onnxruntime as ort
    from ai_edge_litert.interpreter import Interpreter
    it = Interpreter(model_path=str(tflite))
    it.allocate_tensors()
    inp = it.get_input_details()[0]
    outs = {tuple(o["shape"]): o["index"] for o in it.get_output_details()}
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    xs = [rng.random((1, 256, 256, 3), dtype=np.float32) for _ in range(n_random)]
    try:
        xs.append((_render_crop().astype(np.float32) / 255.0)[None])
    except Exception as e:  # the synthetic render needs only opencv; report rather than fail
        print(f"parity: no synthetic crop ({e})")
    worst_px, worst_presence = 0.0, 0.0
    for x in xs:
        it.set_tensor(inp["index"], x)
        it.invoke()
        ref_lm = it.get_tensor(outs[(1, 195)]).reshape(39, 5)
        ref_pr = float(it.get_tensor(outs[(1, 1)]).ravel()[0])
        lm, pr = sess.run(["Identity", "Identity_1"], {"input_1": x})
        lm = lm.reshape(39, 5)
        worst_px = max(worst_px, float(np.abs(lm[:, :2] - ref_lm[:, :2]).max()))
        worst_presence = max(worst_presence, abs(float(pr.ravel()[0]) - ref_pr))
    return {"inputs": len(xs), "max_landmark_diff_px": round(worst_px, 4), "max_presence_diff": round(worst_presence, 5)}


def _sha256(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="models/vfe")
    ap.add_argument("--package", default=None, help="an unpacked @mediapipe/pose folder (default: npm pack it)")
    ap.add_argument("--variant", default="lite", choices=("lite", "full", "heavy"))
    ap.add_argument("--storage", default="fp16+int8", choices=("fp32", "fp16", "fp16+int8"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        pkg = Path(args.package) if args.package else npm_pack(tmp)
        meta = json.loads((pkg / "package.json").read_text())
        tflite = pkg / f"pose_landmark_{args.variant}.tflite"
        t0 = time.perf_counter()
        fp32 = tmp / "blazepose_fp32.onnx"
        convert(tflite, fp32)
        seconds = time.perf_counter() - t0
        graph = out / "blazepose.onnx"
        if args.storage == "fp32":
            graph.write_bytes(fp32.read_bytes())
        else:
            from anyact_export.fp16_storage import store_fp16
            store_fp16(fp32, graph, residual=args.storage == "fp16+int8")
        par32 = parity(tflite, fp32)
        par = parity(tflite, graph)
        tflite_sha = _sha256(tflite)
    card = {
        "name": "BlazePose landmark model (MediaPipe Pose), ONNX",
        "source": {"npm_package": NPM_PACKAGE, "version": meta["version"], "file": tflite.name,
                   "tflite_sha256": tflite_sha,
                   "homepage": meta.get("homepage")},
        "licence": "Apache-2.0 (the npm package's licence; MediaPipe, Google)",
        "conversion": {"command": ("make blazepose  (= PYTHONPATH=runtime:export $(TFENV)/bin/python -m anyact_export.blazepose "
                                   f"--out models/vfe --variant {args.variant} --storage {args.storage})"),
                       "converter": (f"tf2onnx {_version('tf2onnx')} --tflite --opset {OPSET} "
                                     f"(numpy.product aliased to numpy.prod), tensorflow-cpu {_version('tensorflow-cpu')}"),
                       "seconds": round(seconds, 1), "weights_storage": args.storage},
        "parity_vs_tflite": {"fp32_graph": par32, "shipped_graph": par,
                             "reference": f"ai-edge-litert {_version('ai-edge-litert')} running the .tflite file"},
        "input": {"name": "input_1", "shape": [1, 256, 256, 3], "layout": "NHWC, RGB, float32 in [0, 1]"},
        "outputs": {
            "Identity": "(1, 195): 39 landmarks x (x, y, z, visibility logit, presence logit), x/y in crop pixels "
                        "(33 body landmarks, then auxiliary points; 33 = body centre, 34 = point on the body circle)",
            "Identity_1": "(1, 1): pose presence score in [0, 1]",
            "Identity_2": "(1, 256, 256, 1): segmentation logits (unused)",
            "Identity_3": "(1, 64, 64, 39): heatmaps (unused)",
            "Identity_4": "(1, 117): world landmarks, 39 x 3 (unused)",
        },
        "landmarks_to_coco17": [0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28],
        "coco17_names": ["nose", "l_eye", "r_eye", "l_ear", "r_ear", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
                         "l_wrist", "r_wrist", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle"],
        "runtime": "anyact_runtime.vfe.blazepose.BlazePoseHead (crop from the previous frame's landmarks)",
        "sha256": _sha256(graph),
        "bytes": graph.stat().st_size,
    }
    BlazePoseCard.from_dict(card).write(out / "blazepose.json")
    print(json.dumps({"graph": str(graph), "bytes": card["bytes"], "parity": par}, indent=1))
    return 0


def _version(dist: str) -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version(dist)
    except PackageNotFoundError:
        return "?"


if __name__ == "__main__":
    sys.exit(main())
