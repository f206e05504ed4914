"""Make the shipped demo input: a procedurally animated kangaroo-like rig hopping, rendered by
the project's own code (pyrender), and the keypoint file a user would click for it.

    python -m anyact_training.synth.demo_clip --out examples      # = make demo-clip

Writes ``examples/demo_kangaroo.mp4`` and ``examples/demo_kangaroo_keypoints.json``: keyframes
every ``--every`` seconds whose points are the rig's true AP-10K keypoints mapped to the 10 cue
joints (the same table as the animal head, `anyact_runtime.cue.keypoint_sets`), visible ones only
(the root, the hips' midpoint, whenever both hips are in the frame).
Nothing here comes from ../shared, so the clip may be committed and `make demo` runs anywhere.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from anyact_runtime.cue.keypoint_sets import AP10K, to_cue
from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES


def make(out: Path, seconds: float = 5.0, fps: float = 20.0, every: float = 0.5, seed: int = 3) -> dict:
    from .keypoints import render_animal_clip

    out.mkdir(parents=True, exist_ok=True)
    clip = render_animal_clip(out / "demo_kangaroo.mp4", species="kangaroo", seconds=seconds, fps=fps,
                              size=(480, 360), seed=seed)
    kp, vis = np.asarray(clip["keypoints"]), np.asarray(clip["visible"]).astype(np.float64)
    # the root is the hips' midpoint: a user clicks it even when the far hip is hidden
    for name in ("l_hip", "r_hip"):
        vis[:, AP10K.index(name)] = np.asarray(clip["in_frame"])[:, AP10K.index(name)]
    joints, conf = to_cue(kp, vis, "animal", threshold=0.5)
    frames = list(range(0, len(kp), max(1, int(round(every * fps)))))
    keyframes = []
    for f in frames:
        pts = {n: [round(float(x), 1), round(float(y), 1)]
               for n, (x, y), c in zip(CUE_JOINT_NAMES, joints[f], conf[f]) if c >= 0.5}
        if pts:
            keyframes.append({"frame": f, "points": pts})
    doc = {"comment": "the true keypoints of the rendered rig on every keyframe (python -m anyact_training.synth.demo_clip)",
           "keyframes": keyframes}
    (out / "demo_kangaroo_keypoints.json").write_text(json.dumps(doc, indent=1) + "\n")
    return {"clip": str(clip.get("path", out / "demo_kangaroo.mp4")), "frames": len(kp), "keyframes": len(keyframes)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("examples"))
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--every", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args(argv)
    print(json.dumps(make(args.out, args.seconds, every=args.every, seed=args.seed), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
