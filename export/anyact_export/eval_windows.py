"""Clips longer than the model's 10 s window (issue 11 §6): length and seams.

For a 14 s synthetic cue (the procedural figure doing jumping jacks, projected; 280 frames at
20 fps) and the real 14 s clip ``../shared/data/videos/cockatoo.mp4`` (tracked from
``examples/keypoints/cockatoo.json``), over seeds 0..N-1: the generated motion's length, and
:func:`~anyact_runtime.generation.windows.seam_jerk` (mean jerk within 8 frames of each seam / elsewhere).

    python -m anyact_export.eval_windows [--seeds 5] [--out results/windows.md]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from anyact_runtime.cue.cue import Cue
from anyact_runtime.generation.generator import generate
from anyact_runtime.generation.windows import OVERLAP_TOKENS, seam_jerk
from anyact_runtime.geometry.camera import look_at_camera, project
from anyact_runtime.motion.skeleton import CUE_JOINT_INDICES
from anyact_runtime.testing.synthetic import procedural_figure
from anyact_runtime.vfe.router import extract_cue


def synthetic_cue(seconds: float = 14.0, fps: float = 20.0) -> Cue:
    j = procedural_figure(int(round(seconds * fps)), fps, rate_hz=0.4)
    cam = look_at_camera(np.array([0.0, 1.0, 4.0]), np.array([0.0, 0.9, 0.0]), 0.0, 600.0, (640, 480))
    uv, _ = project(j[:, list(CUE_JOINT_INDICES)], cam)
    return Cue(uv.astype(np.float32), np.ones(uv.shape[:2], bool), fps, (640, 480))


def run(cue: Cue, text: str, seeds: int) -> dict:
    rows = []
    for seed in range(seeds):
        info: dict = {}
        t = time.perf_counter()
        m = generate(text=text, cue=cue, seed=seed, info=info)
        sec = time.perf_counter() - t
        r = seam_jerk(m.joints(), 20.0, info["windows"]["seam_frames"])
        rows.append({"seed": seed, "seconds": round(m.seconds, 3), "windows": info["windows"]["tokens"],
                     "seam_jerk": round(r["seam"], 1), "rest_jerk": round(r["rest"], 1), "ratio": round(r["ratio"], 3),
                     "wall_s": round(sec, 2)})
    ratios = [r["ratio"] for r in rows]
    return {"cue_seconds": round(cue.duration + 1 / cue.fps, 3), "rows": rows, "mean_ratio": round(float(np.mean(ratios)), 3),
            "max_ratio": round(float(np.max(ratios)), 3)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--shared", type=Path, default=Path("../shared"))
    ap.add_argument("--out", type=Path, default=Path("results/windows.md"))
    args = ap.parse_args(argv)
    res = {"synthetic 14 s jumping jacks": run(synthetic_cue(), "a person does jumping jacks", args.seeds)}
    clip = args.shared / "data" / "videos" / "cockatoo.mp4"
    if clip.exists():
        cue, _ = extract_cue(clip, "examples/keypoints/cockatoo.json", allow_sparse=True)
        res["cockatoo.mp4 (14 s, tracked)"] = run(cue, "a person moves its head", args.seeds)
    L = ["# Clips longer than 10 s: windows and seams\n",
         f"Command: `python -m anyact_export.eval_windows --seeds {args.seeds}`. Windows of 50 tokens (10 s) overlapping "
         f"by {OVERLAP_TOKENS} tokens or more, the overlap fixed to the previous window's tokens (masked-token "
         "inpainting), one decoder run over the whole sequence. Seam ratio = mean jerk within 8 frames (0.4 s) of "
         "a seam / mean jerk elsewhere (`anyact_runtime.generation.windows.seam_jerk`); target <= 1.5.\n",
         "| input | seed | motion s | windows (tokens) | jerk at seam | jerk elsewhere | ratio | s |",
         "|---|---|---|---|---|---|---|---|"]
    for name, r in res.items():
        for row in r["rows"]:
            L.append(f"| {name} | {row['seed']} | {row['seconds']} | {row['windows']} | {row['seam_jerk']} | "
                     f"{row['rest_jerk']} | {row['ratio']} | {row['wall_s']} |")
    L.append("")
    for name, r in res.items():
        L.append(f"* {name}: cue {r['cue_seconds']} s; seam ratio mean **{r['mean_ratio']}**, max {r['max_ratio']}")
    args.out.write_text("\n".join(L) + "\n")
    args.out.with_suffix(".json").write_text(json.dumps(res, indent=1) + "\n")
    print("\n".join(L[-len(res):]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
