"""Does the tracker's confidence say when a tracked joint is right? (the re-anchoring trust level)

On each clip of the real-footage reference set, the clicked points are tracked from the first
annotated frame alone and with keyframes every second (as `make eval-vfe-real` does), and every
tracked joint on an annotated frame that is not a keyframe is put in a bin by the tracker's
confidence (``TrackStats.confidence``). The table gives, per bin, how many such joints there are
and the share within 0.1 of the character's box diagonal of the by-eye point (on swap-tolerant
clips a joint also counts when it is within reach of the other side's point). The animal
re-anchoring fills in joints under :data:`anyact_runtime.vfe.anchor.TRACK_TRUST`.

    python -m anyact_export.eval_track_confidence [--shared ../shared] [--out results/track_confidence.md]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .eval_vfe import PCK_ALPHA, REFERENCE, load_reference, provenance, reference_clips, reference_keyframes, whole_second_frames

__all__ = ["BINS", "calibration", "main"]

BINS = ((0.0, 0.5), (0.5, 0.7), (0.7, 0.9), (0.9, 1.01))


def calibration(shared: Path, clips=None) -> dict:
    from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
    from anyact_runtime.vfe.anchor import SIDE_SWAP
    from anyact_runtime.vfe.tracking import track_keypoints

    ref = load_reference(REFERENCE)
    out = {}
    for clip, c, video in reference_clips(shared, ref, clips):
        ann = [a for a in c["annotated"] if a["points"]]
        out[clip] = {}
        for label, frames in (("frame-0 keypoints", [ann[0]["frame"]]), ("keyframes every 1 s", whole_second_frames(c))):
            cue, stats = track_keypoints(video, reference_keyframes(c, frames), max_seconds=None, return_stats=True)
            conf, hits = [], []
            for a in ann:
                f = a["frame"]
                if f in frames or f >= len(cue.joints):
                    continue
                x0, y0, x1, y1 = a["box"]
                thr = PCK_ALPHA * float(np.hypot(x1 - x0, y1 - y0))
                for name, p in a["points"].items():
                    j = CUE_JOINT_NAMES.index(name)
                    if not cue.mask[f, j]:
                        continue
                    cands = {j, int(SIDE_SWAP[j])} if c["swap_tolerant"] else {j}
                    ok = any(np.hypot(*(cue.joints[f, k] - np.asarray(p, float))) <= thr for k in cands
                             if cue.mask[f, k])
                    conf.append(float(stats.confidence[f, j]))
                    hits.append(ok)
            conf, hits = np.asarray(conf), np.asarray(hits, bool)
            rows = []
            for lo, hi in BINS:
                m = (conf >= lo) & (conf < hi)
                rows.append({"bin": [lo, min(hi, 1.0)], "joints": int(m.sum()),
                             "within": round(float(hits[m].mean()), 3) if m.any() else None})
            out[clip][label] = rows
    return out


def markdown(res: dict) -> str:
    head = " | ".join(f"confidence {lo:.1f}-{min(hi, 1.0):.1f}" for lo, hi in BINS)
    lines = ["# The tracker's confidence against the by-eye reference", "",
             "Command: `python -m anyact_export.eval_track_confidence` (`export/anyact_export/eval_track_confidence.py`). "
             "Per clip and keyframe setting, tracked joints on annotated non-keyframe frames, binned by the tracker's "
             "confidence: share within 0.1 of the box diagonal (joints in the bin).", "",
             f"Measured with {provenance()}.", "",
             f"| clip | keypoints | {head} |", "|---|---|" + "---|" * len(BINS)]
    for clip, settings in res.items():
        for label, rows in settings.items():
            cells = [("-" if r["within"] is None else f"{r['within']:.2f}") + f" ({r['joints']})" for r in rows]
            lines.append(f"| {clip} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default="../shared")
    ap.add_argument("--clip", action="append", default=None)
    ap.add_argument("--out", default="results/track_confidence.md")
    args = ap.parse_args(argv)
    res = calibration(Path(args.shared), args.clip)
    if not res:
        raise SystemExit(f"no reference clip under {Path(args.shared) / 'data' / 'videos'}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(markdown(res))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
