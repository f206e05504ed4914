"""The animal head on crops around the ANNOTATED box (localisation alone, no finding the animal).

    python -m anyact_export.eval_head_boxcrop --models models [other model folders ...]
    python -m anyact_export.eval_head_boxcrop --whole-clip --models models [...]

With ``--whole-clip`` the head instead runs over each whole clip as the product runs it (finding
the animal included: the search, repeated every 0.5 s), scored like ``make eval-vfe-real``'s
"animal head" row; it compares model folders (e.g. the bystander A/B, ``make vfe-bp-bystander-ab``)
without the other rows. ``--flip-test off|on|both`` runs the heads without, with (the runtime's
default, ``heads.FLIP_TEST``) or both ways, side by side. ``--synthetic DIR`` adds the head's
PCK on a render set's animal validation images (e.g. ``data/vfe_animal256``, ``make vfe-bp-data``),
as training scores it but decoded as the runtime decodes a crop.

Per animal clip of the reference set: on every annotated frame the head runs once on a square
crop ``BOX_MARGIN`` x the longer side of the annotated box, centred on it; its cue joints are
scored like ``make eval-vfe-real`` (PCK@0.1 of the box diagonal, swap-tolerant). A one-off check
(README, issue 11 §5), not part of the results file.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from anyact_runtime.cue.keypoint_sets import to_cue
from anyact_runtime.vfe.heads import FLIP_TEST, THRESHOLD, KeypointHead
from anyact_runtime.vfe.video import iter_frames, probe

from .eval_vfe import frame_score, load_reference, run_head, score

# The crop side over the annotated box's longer side: 1.35, the runtime's keypoint margin before
# session 12 (the README's numbers). The annotated box is the figure's outline, not its keypoints'
# extent; the training renders have the figure span 35-95% of the image (--margin 1.54 = 1 / 0.65).
BOX_MARGIN = 1.35
CLIPS = ("dlclive_dog_clip.avi", "sam2_dog_walkway.mp4", "cockatoo.mp4", "davis_blackswan.mp4")


def boxcrop_pck(head: KeypointHead, video: Path, clip_ref: dict, margin: float = BOX_MARGIN) -> float:
    by = {a["frame"]: a for a in clip_ref["annotated"] if a["points"]}
    hits = total = 0
    for f, frame in iter_frames(video, frames=sorted(by), info=probe(video, max_seconds=None)):
        a = by[f]
        x0, y0, x1, y1 = a["box"]
        box = ((x0 + x1) / 2, (y0 + y1) / 2, max(x1 - x0, y1 - y0) * margin)
        p, c = head._pass(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB), box)
        j, jc = to_cue(p[None], c[None], "animal", THRESHOLD)
        s = frame_score(a, j[0], jc[0] >= THRESHOLD, clip_ref["swap_tolerant"])
        hits, total = hits + s["hits"], total + s["annotated"]
    return hits / max(total, 1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=Path("../shared"))
    ap.add_argument("--models", nargs="+", default=["models"], help="model folders (each with vfe/animal.*)")
    ap.add_argument("--margin", type=float, default=BOX_MARGIN, help=f"crop side / the box's longer side (default {BOX_MARGIN})")
    ap.add_argument("--whole-clip", action="store_true", help="the head over each whole clip instead (eval-vfe-real row)")
    ap.add_argument("--flip-test", choices=("off", "on", "both"), default="on" if FLIP_TEST["animal"] else "off",
                    help="average each crop's heatmaps with its mirror image's (the runtime's default: on)")
    ap.add_argument("--synthetic", type=Path, default=None, help="also score a render set's animal_val.npz (train extra)")
    args = ap.parse_args(argv)
    ref = load_reference()
    flips = {"off": (False,), "on": (True,), "both": (False, True)}[args.flip_test]
    for d, flip in ((d, f) for d in args.models for f in flips):
        head = KeypointHead("animal", Path(d) / "vfe", flip_test=flip)
        pcks = []
        for c in CLIPS:
            video = args.shared / "data" / "videos" / c
            if args.whole_clip:
                j, m, _ = run_head(video, head)
                pcks.append(score(ref["clips"][c], j, m)["pck"])
            else:
                pcks.append(boxcrop_pck(head, video, ref["clips"][c], args.margin))
        rows = "; ".join(f"{c} {p:.3f}" for c, p in zip(CLIPS, pcks))
        if args.synthetic is not None:
            from anyact_training.eval.vfe import synthetic
            rows = f"synthetic val {synthetic(head, args.synthetic)['pck@0.1']:.3f}; " + rows
        print(d, f"(flip test {'on' if flip else 'off'}):", rows, f"; mean {sum(pcks) / len(pcks):.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
