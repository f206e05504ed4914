"""Tracking (path A) before/after: the single-pixel tracker of issue 5 (``method="point"``) and
the patch tracker of issue 11 (``method="patch"``, the default), on the shared real clips from
their frame-0 keypoints only and on the hard synthetic cases (:mod:`anyact_runtime.testing.tracking_cases`).

Real clips (``../shared/data/videos``, keypoints ``examples/keypoints/<clip>.json``, the first
keyframe only): per clicked joint the valid share, the mean over them, the root's share, the
share of the cue left valid after the normalisation (which blanks every joint of a frame whose
root is masked), how much of the root comes from the fallback, and, where the keypoint file has
later keyframes (the dog clip: frames 60..240 by eye), the error there of the joints tracked
from frame 0 (median px; share within 0.1 of the points' box diagonal).

Synthetic (known tracks): valid share of the visible joints, median error, share within 5 px,
joint-frames valid while hidden or out of frame.

    python -m anyact_export.eval_tracking [--shared ../shared] [--out results/tracking.md]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from anyact_runtime.cue.keypoints import Keyframe, load_keypoints
from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
from anyact_runtime.testing.tracking_cases import CASES, hard_case
from anyact_runtime.vfe.tracker_params import TrackerParams
from anyact_runtime.vfe.tracking import track_keypoints
from anyact_runtime.vfe.video import probe

CLIPS = ("dlclive_dog_clip.avi", "sam2_dog_walkway.mp4", "cockatoo.mp4", "davis_blackswan.mp4")
METHODS = ("point", "patch")


def real_clip(video: Path, kp: Path, method: str) -> dict:
    info = probe(video)
    kfs = load_keypoints(kp, info)
    first = kfs[0]
    t = time.perf_counter()
    cue, st = track_keypoints(video, [first], params=TrackerParams(method=method), return_stats=True)
    sec = time.perf_counter() - t
    given = [n for n in CUE_JOINT_NAMES if n in first.points]
    gi = [CUE_JOINT_NAMES.index(n) for n in given]
    after_norm = cue.mask & cue.mask[:, :1]
    out = {"frames": cue.num_frames, "given": given, "seconds": round(sec, 2),
           "valid_share": {n: round(st.valid_share[n], 3) for n in given},
           "mean_valid": round(float(cue.mask[:, gi].mean()), 3),
           "cue_valid_after_norm": round(float(after_norm[:, gi].mean()), 3),
           "root_estimated": round(float(st.root_estimated.mean()) if st.root_estimated is not None else 0.0, 3)}
    errs, hits = [], []
    for kf in kfs[1:]:
        if kf.frame >= cue.num_frames:
            continue
        ref = np.array(list(kf.points.values()))
        diag = float(np.linalg.norm(ref.max(0) - ref.min(0))) if len(ref) > 1 else float(max(cue.size))
        for n, xy in kf.points.items():
            j = CUE_JOINT_NAMES.index(n)
            if n in first.points and cue.mask[kf.frame, j]:
                e = float(np.linalg.norm(cue.joints[kf.frame, j] - np.array(xy)))
                errs.append(e)
                hits.append(e <= 0.1 * diag)
    if len(kfs) > 1:
        n_ref = sum(1 for kf in kfs[1:] for n in kf.points if n in first.points)
        out["later_keyframes"] = {"annotated": n_ref, "tracked": len(errs),
                                  "median_px": round(float(np.median(errs)), 1) if errs else None,
                                  "within_0.1_diag_of_annotated": round(sum(hits) / max(n_ref, 1), 3)}
    return out


def synthetic(name: str, tmp: Path, method: str) -> dict:
    clip = hard_case(name, tmp / f"{name}.mp4")
    kf = Keyframe(0, {n: clip.point(0, n) for i, n in enumerate(CUE_JOINT_NAMES) if clip.visible[0, i]})
    t = time.perf_counter()
    cue, st = track_keypoints(clip.path, [kf], params=TrackerParams(method=method), return_stats=True)
    sec = time.perf_counter() - t
    err = np.linalg.norm(cue.joints - np.nan_to_num(clip.joints), axis=-1)
    vis = clip.visible
    return {"frames": clip.num_frames, "seconds": round(sec, 2),
            "valid_of_visible": round(float(cue.mask[vis].mean()), 3),
            "median_px": round(float(np.median(err[cue.mask])), 2),
            "within_5px": round(float((err[cue.mask] < 5).mean()), 3),
            "valid_while_hidden": int((cue.mask & ~vis).sum()),
            "valid_out_of_frame": int((cue.mask & ~clip.in_frame).sum()),
            "per_joint_valid": {n: round(float(cue.mask[:, j].mean()), 2) for j, n in enumerate(CUE_JOINT_NAMES)}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=Path("../shared"))
    ap.add_argument("--keypoints", type=Path, default=Path("examples/keypoints"))
    ap.add_argument("--out", type=Path, default=Path("results/tracking.md"))
    ap.add_argument("--json", type=Path, default=Path("results/tracking.json"))
    args = ap.parse_args(argv)
    res: dict = {"real": {}, "synthetic": {}}
    for clip in CLIPS:
        video = args.shared / "data" / "videos" / clip
        kp = args.keypoints / (Path(clip).stem + ".json")
        if video.exists() and kp.exists():
            res["real"][clip] = {m: real_clip(video, kp, m) for m in METHODS}
            print(clip, json.dumps({m: res["real"][clip][m]["cue_valid_after_norm"] for m in METHODS}), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in CASES:
            res["synthetic"][name] = {m: synthetic(name, Path(tmp), m) for m in METHODS}
            print(name, json.dumps({m: res["synthetic"][name][m]["valid_of_visible"] for m in METHODS}), flush=True)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(res, indent=1) + "\n")
    L = ["# Tracking (path A): before (`point`) and after (`patch`)\n",
         "Command: `python -m anyact_export.eval_tracking` (raw numbers in `results/tracking.json`). "
         "`point` = the single-pixel LK tracker of issue 5 (`TrackerParams(method=\"point\")`), `patch` = "
         "the patch tracker of issue 11 (the default). Every run from the clip's **frame-0 keypoints only** "
         "(`examples/keypoints/<clip>.json`, first keyframe).\n",
         "## Real clips (`../shared/data/videos`)\n",
         "| clip | joints clicked | method | mean valid share | root valid | root from fallback | "
         "cue valid after normalisation | "
         "later keyframes: tracked / annotated, median px, within 0.1 diag | s |",
         "|---|---|---|---|---|---|---|---|---|"]
    for clip, r in res["real"].items():
        for m in METHODS:
            x = r[m]
            lk = x.get("later_keyframes")
            lks = (f"{lk['tracked']} / {lk['annotated']}, {lk['median_px']}, {lk['within_0.1_diag_of_annotated']}"
                   if lk else "-")
            L.append(f"| {clip} | {len(x['given'])} | {m} | {x['mean_valid']:.3f} | {x['valid_share'].get('root', 0):.3f} | "
                     f"{x['root_estimated']:.3f} | **{x['cue_valid_after_norm']:.3f}** | {lks} | {x['seconds']} |")
    L += ["", "Per joint valid share:", ""]
    for clip, r in res["real"].items():
        for m in METHODS:
            L.append(f"* {clip}, {m}: " + ", ".join(f"{n} {v:.2f}" for n, v in r[m]["valid_share"].items()))
    L += ["", "## Hard synthetic cases (known tracks; `anyact_runtime.testing.tracking_cases`, 60 frames at 30 fps, 640x360)\n",
          "| case | method | valid share of visible joints | median error px | valid within 5 px | valid while hidden | "
          "valid out of frame | s |", "|---|---|---|---|---|---|---|---|"]
    for name, r in res["synthetic"].items():
        for m in METHODS:
            x = r[m]
            L.append(f"| {name} | {m} | **{x['valid_of_visible']:.3f}** | {x['median_px']} | {x['within_5px']:.3f} | "
                     f"{x['valid_while_hidden']} | {x['valid_out_of_frame']} | {x['seconds']} |")
    L += ["", "Per joint valid share:", ""]
    for name, r in res["synthetic"].items():
        for m in METHODS:
            L.append(f"* {name}, {m}: " + ", ".join(f"{n} {v:.2f}" for n, v in r[m]["per_joint_valid"].items()))
    args.out.write_text("\n".join(L) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
