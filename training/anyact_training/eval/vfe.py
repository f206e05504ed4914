"""`make eval-vfe`: the video feature extractor on held-out synthetic renders and real clips.

    python -m anyact_training.eval.vfe --out results/vfe.md

1. Each shipped head (models/vfe, through onnxruntime exactly as the runtime runs it) on the
   held-out synthetic renders data/vfe/{kind}_val.npz: PCK@0.1 over visible keypoints (the
   threshold is 0.1 x the longer side of the visible keypoints' box), detection rate of visible
   keypoints and false-positive rate on hidden ones at the runtime threshold.
2. Real clips in ../shared/data/videos/ with the by-eye keyframes of examples/keypoints/ as the
   reference: on every annotated frame, each head's 10 cue joints (mapped by
   anyact_runtime.cue.keypoint_sets) against the annotated ones: PCK@0.1 of the cue joints (0.1 x
   the longer side of the annotated joints' box) and how many annotated joints the head reports
   valid. Also the router's choice and scores per clip, and the tracking path's valid share.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from anyact_runtime.cue.keypoint_sets import to_cue
from anyact_runtime.cue.keypoints import load_keypoints
from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
from anyact_runtime.vfe.heads import THRESHOLD, KeypointHead
from anyact_runtime.vfe.router import RouterError, extract_cue, route
from anyact_runtime.vfe.video import iter_frames, probe

from ..stages.train_keypoints import load_split, pck

CLIPS = ("dlclive_dog_clip.avi", "sam2_dog_walkway.mp4", "cockatoo.mp4", "davis_blackswan.mp4")


def synthetic(head: KeypointHead, data: Path) -> dict:
    import cv2

    from anyact_runtime.vfe.heads import decode_heatmaps
    val = load_split(data, head.kind, "val")
    scale = head.size / val["images"].shape[1]  # renders of another size are resized to the head's input
    pts, conf = [], []
    for im in val["images"]:  # one crop at a time, as the runtime runs them (some heads take batch 1)
        if scale != 1:
            im = cv2.resize(im, (head.size, head.size), interpolation=cv2.INTER_LINEAR)
        p, c = decode_heatmaps(head.crop_heatmaps(im), head.stride)  # as the runtime decodes a crop
        pts.append(p / scale)
        conf.append(c)
    return pck(np.stack(pts), np.stack(conf), val["keypoints"], val["visible"], threshold=THRESHOLD, in_frame=val["in_frame"])


def real_clip(heads: dict, video: Path, keypoints: Path) -> dict:
    info = probe(video)
    kfs = load_keypoints(keypoints, info)
    frames = {k.frame: k for k in kfs}
    res = {k: {"hits": 0, "annotated": 0, "reported": 0} for k in heads}
    for idx, frame in iter_frames(video, frames=sorted(frames), info=info):
        kf = frames[idx]
        names = [n for n in CUE_JOINT_NAMES if n in kf.points]
        ref = np.array([kf.points[n] for n in names])
        side = float((ref.max(0) - ref.min(0)).max()) if len(ref) > 1 else float(max(info.width, info.height))
        for kind, head in heads.items():
            p, c, _ = head.detect(frame, THRESHOLD)
            j, jc = to_cue(p[None], c[None], kind, THRESHOLD)
            for n, r in zip(names, ref):
                k = CUE_JOINT_NAMES.index(n)
                res[kind]["annotated"] += 1
                if jc[0, k] >= THRESHOLD:
                    res[kind]["reported"] += 1
                    res[kind]["hits"] += int(np.linalg.norm(j[0, k] - r) <= 0.1 * side)
    for r in res.values():
        r["pck@0.1"] = r["hits"] / max(r["annotated"], 1)
    try:
        kind, scores = route(video, info, heads=heads)
    except RouterError as e:
        kind, scores = "refused", e.scores
    cue, tinfo = extract_cue(video, keypoints)
    given = sorted({n for k in kfs for n in k.points})
    return {"frames_annotated": len(frames), "heads": res, "router": kind, "router_scores": scores,
            "tracking_valid_share": {n: tinfo["valid_share"][n] for n in given}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/vfe"))
    ap.add_argument("--shared", type=Path, default=Path("../shared"))
    ap.add_argument("--keypoints", type=Path, default=Path("examples/keypoints"))
    ap.add_argument("--out", type=Path, default=Path("results/vfe.md"))
    args = ap.parse_args(argv)
    heads = {k: KeypointHead(k) for k in ("human", "animal")}
    syn = {k: synthetic(h, args.data) for k, h in heads.items()}
    real = {}
    for clip in CLIPS:
        video = args.shared / "data" / "videos" / clip
        kp = args.keypoints / (Path(clip).stem + ".json")
        if video.exists() and kp.exists():
            real[clip] = real_clip(heads, video, kp)
    lines = ["# Video feature extractor — evaluation\n",
             "Command: `python -m anyact_training.eval.vfe` (`make eval-vfe`); heads run through onnxruntime "
             "as shipped (`models/vfe`).\n",
             "## Held-out synthetic renders (data/vfe/*_val.npz)\n",
             "| head | PCK@0.1 (visible keypoints) | visible keypoints | in-frame keypoints reported (conf >= 0.3) | "
             "out-of-frame keypoints reported |",
             "|---|---|---|---|---|"]
    for k, r in syn.items():
        lines.append(f"| {k} | {r['pck@0.1']:.3f} | {r['keypoints']} | {r['detected']:.3f} | {r['false_positive']:.3f} |")
    lines += ["\n## Real clips (../shared/data/videos), reference = by-eye keyframes in examples/keypoints\n",
              "| clip | annotated frames | human head: PCK@0.1 (reported / annotated) | "
              "animal head: PCK@0.1 (reported / annotated) | router | tracking valid share (given joints) |",
              "|---|---|---|---|---|---|"]
    for clip, r in real.items():
        h, a = r["heads"]["human"], r["heads"]["animal"]
        sc = r["router_scores"]
        sc = ", ".join(f"{k} {v:.2f}" for k, v in sc.items())
        vs = ", ".join(f"{k} {v:.2f}" for k, v in r["tracking_valid_share"].items())
        lines.append(f"| {clip} | {r['frames_annotated']} | {h['pck@0.1']:.2f} ({h['reported']}/{h['annotated']}) | "
                     f"{a['pck@0.1']:.2f} ({a['reported']}/{a['annotated']}) | {r['router']} ({sc}) | {vs} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    args.out.with_suffix(".json").write_text(json.dumps({"synthetic": syn, "real": real}, indent=1))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
