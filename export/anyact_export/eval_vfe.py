"""The video feature extractor on real footage: PCK against the by-eye reference set.

    make eval-vfe-real    # = python -m anyact_export.eval_vfe --shared ../shared --out results/vfe_real.md

Reference: ``examples/reference/reference.json`` (format and joint definitions in the README
beside it): annotated frames of the five clips in ``../shared/data/videos``, each with the
character's box and every visible cue joint. Runtime code only (numpy + onnxruntime + opencv):
it runs under the runtime-only install too.

Metric: **PCK@0.1**: an annotated joint is a hit when the method reports it (unmasked) within
0.1 x the diagonal of that frame's annotated box; PCK = hits / annotated joints (a joint the
method does not report is a miss). Left/right **swap-tolerant** on clips whose card says so
(every animal clip): per frame, the front pair (elbow + wrist) and the hind pair (knee + ankle)
each count in the L/R assignment that gives more hits. "reported" is the share of annotated
joints the method reports at all.

Rows per clip:

* ``track, frame-0 keypoints``: :func:`~anyact_runtime.vfe.tracking.track_keypoints` from the
  reference points of frame 0 alone, scored on every other annotated frame;
* ``track, keyframes every 1 s``: keyframes = the annotated frames on whole seconds
  (``round(k * fps)``), scored on the annotated frames between them (never on a keyframe);
  ``valid share``: the cue's mask over all frames and the joints the keyframes give;
* ``track + re-anchoring, frame-0 keypoints`` / ``..., keyframes every 1 s``:
  ``extract_cue(video, keypoints, reanchor=True)``: the same tracks, re-anchored on BlazePose where it agrees
  with the clicks, else filled in by the animal head where it does (:mod:`anyact_runtime.vfe.anchor`; the
  note says which was used, and why the others were refused); the 1-s row's valid share as above;
* ``human head`` / ``animal head``: the synthetic-trained heads (``models/vfe/{human,animal}.onnx``)
  on every frame (:func:`~anyact_runtime.vfe.heads.detect_clip`);
* ``blazepose (first box from frame-0 keypoints)``: :class:`~anyact_runtime.vfe.blazepose.BlazePoseHead`,
  its first crop from the frame-0 reference points (as from clicked keypoints);
* ``blazepose (first box from the human head)``: the same with no keypoints;
* ``router``: ``extract_cue(video)`` with no keypoints (the product's automatic path), scored as it
  comes out; "refused" when the router finds no head confident enough.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
from anyact_runtime.resources import examples_dir

REFERENCE = examples_dir() / "reference" / "reference.json"
PCK_ALPHA = 0.1
_PAIRS = {"front": (("l_elbow", "l_wrist"), ("r_elbow", "r_wrist")), "hind": (("l_knee", "l_ankle"), ("r_knee", "r_ankle"))}
_IDX = {n: i for i, n in enumerate(CUE_JOINT_NAMES)}


def load_reference(path: str | Path = REFERENCE) -> dict:
    ref = json.loads(Path(path).read_text())
    if ref.get("format") != "anyact-reference/1":
        raise ValueError(f"{path}: not an anyact-reference/1 file")
    for clip, c in ref["clips"].items():
        for a in c["annotated"]:
            unknown = set(a["points"]) - set(CUE_JOINT_NAMES)
            if unknown:
                raise ValueError(f"{path}: {clip} frame {a['frame']}: unknown joints {sorted(unknown)}")
    return ref


def _hits(points: dict, pred: np.ndarray, mask: np.ndarray, thr: float, names) -> tuple[int, int]:
    """(hits, reported) over ``names`` (those annotated) for one frame."""
    hits = rep = 0
    for n in names:
        if n not in points:
            continue
        j = _IDX[n]
        if mask[j]:
            rep += 1
            hits += int(np.hypot(*(pred[j] - np.asarray(points[n], float))) <= thr)
    return hits, rep


def frame_score(ann: dict, pred: np.ndarray, mask: np.ndarray, swap_tolerant: bool) -> dict:
    """One annotated frame against predicted (10, 2) joints + (10,) mask -> hits, reported, annotated."""
    x0, y0, x1, y1 = ann["box"]
    thr = PCK_ALPHA * float(np.hypot(x1 - x0, y1 - y0))
    pts = ann["points"]
    h, r = _hits(pts, pred, mask, thr, ("root", "head"))
    for (left, right) in _PAIRS.values():
        same = [_hits(pts, pred, mask, thr, left), _hits(pts, pred, mask, thr, right)]
        hs, rs = same[0][0] + same[1][0], same[0][1] + same[1][1]
        if swap_tolerant:  # the same limbs read the other way round
            sw = {**{a: pts[b] for a, b in zip(left, right) if b in pts}, **{b: pts[a] for a, b in zip(left, right) if a in pts}}
            hw = _hits(sw, pred, mask, thr, left)[0] + _hits(sw, pred, mask, thr, right)[0]
            hs = max(hs, hw)
        h, r = h + hs, r + rs
    return {"hits": h, "reported": r, "annotated": len(pts)}


def score(clip_ref: dict, joints: np.ndarray, mask: np.ndarray, frames=None) -> dict:
    """PCK of a per-video-frame cue (F, 10, 2) + (F, 10) on the annotated frames in ``frames``
    (default: all annotated frames that have points)."""
    tot = {"hits": 0, "reported": 0, "annotated": 0, "frames": 0}
    for a in clip_ref["annotated"]:
        if not a["points"] or (frames is not None and a["frame"] not in frames) or a["frame"] >= len(joints):
            continue
        s = frame_score(a, joints[a["frame"]], mask[a["frame"]], clip_ref["swap_tolerant"])
        for k in ("hits", "reported", "annotated"):
            tot[k] += s[k]
        tot["frames"] += 1
    n = max(tot["annotated"], 1)
    tot["pck"] = round(tot["hits"] / n, 3)
    tot["reported_share"] = round(tot["reported"] / n, 3)
    return tot


def whole_second_frames(clip_ref: dict) -> list[int]:
    fps = clip_ref["fps"]
    annotated = {a["frame"] for a in clip_ref["annotated"] if a["points"]}
    n = clip_ref["frames_in_clip"]
    marks = {int(round(k * fps)) for k in range(int(n / fps) + 1)}
    return sorted(marks & annotated)


def reference_keyframes(clip_ref: dict, frames) -> dict:
    """A keypoint dict (the runtime's keyframes format) of the reference's points on ``frames``:
    what a user who clicked exactly those points would give."""
    by = {a["frame"]: a for a in clip_ref["annotated"]}
    return {"keyframes": [{"frame": f, "points": by[f]["points"]} for f in frames if by[f]["points"]]}


def run_tracking(video: Path, clip_ref: dict, frames) -> tuple[np.ndarray, np.ndarray, float]:
    from anyact_runtime.vfe.tracking import track_keypoints
    t0 = time.perf_counter()
    cue = track_keypoints(video, reference_keyframes(clip_ref, frames), max_seconds=None)
    return cue.joints, cue.mask, time.perf_counter() - t0


def run_product(video: Path, clip_ref: dict, frames) -> tuple[np.ndarray, np.ndarray, float, str]:
    """``extract_cue(video, keypoints)``: tracking + re-anchoring, as the product runs it."""
    from anyact_runtime.vfe.router import extract_cue
    t0 = time.perf_counter()
    cue, info = extract_cue(video, reference_keyframes(clip_ref, frames), max_seconds=None, allow_sparse=True, reanchor=True)
    r = info.get("reanchor") or {}
    names = {"blazepose": "BlazePose", "animal": "the animal head"}
    tried = "; ".join(f"{names.get(x['detector'], x['detector'])}: {x['reason']}" for x in r.get("refused", []))
    if r.get("used"):
        how = (f"re-anchored on {names.get(r['detector'], r['detector'])}, which agreed with {r['agree']:.0%} of "
               f"{r['checks']} clicked joints" + (f" (refused before it: {tried})" if tried else ""))
    else:
        last = f"{names.get(r.get('detector'), '?')}: {r.get('reason', 'no report')}"
        how = f"not re-anchored ({tried + '; ' if tried else ''}{last})"
    return cue.joints, cue.mask, time.perf_counter() - t0, how


def run_head(video: Path, head) -> tuple[np.ndarray, np.ndarray, float]:
    from anyact_runtime.vfe.heads import RESEARCH_SECONDS, detect_clip
    from anyact_runtime.vfe.video import iter_frames, probe
    info = probe(video, max_seconds=None)
    t0 = time.perf_counter()
    joints, mask, _ = detect_clip(head, (f for _, f in iter_frames(video, max_seconds=None, info=info)), info.fps,
                                  research_seconds=RESEARCH_SECONDS)
    return joints, mask, time.perf_counter() - t0


def run_blazepose(video: Path, points: dict | None) -> tuple[np.ndarray, np.ndarray, float]:
    """BlazePose over the clip; the first crop from ``points`` (clicked keypoints) or, with None,
    from the synthetic human head."""
    from anyact_runtime.vfe.anchor import SeededHead
    from anyact_runtime.vfe.blazepose import BlazePoseHead, box_from_points
    from anyact_runtime.vfe.heads import KeypointHead, detect_clip
    from anyact_runtime.vfe.video import iter_frames, probe
    info = probe(video, max_seconds=None)
    head = BlazePoseHead(first_box=KeypointHead("human"))
    t0 = time.perf_counter()
    first = box_from_points(points) if points else None  # the first crop from the clicked points
    frames = (f for _, f in iter_frames(video, max_seconds=None, info=info))
    joints, mask, _ = detect_clip(SeededHead(head, first), frames, info.fps)
    return joints, mask, time.perf_counter() - t0


def run_router(video: Path) -> tuple[np.ndarray | None, np.ndarray | None, str]:
    from anyact_runtime.vfe import router as vfe
    try:
        cue, info = vfe.extract_cue(video, max_seconds=None, **_router_kwargs())
    except vfe.RouterError as e:
        sc = ", ".join(f"{k} {v:.2f}" for k, v in (e.scores or {}).items())
        return None, None, f"refused ({sc})"
    except Exception as e:  # noqa: BLE001 - any refusal is a result here
        return None, None, f"refused: {type(e).__name__}: {str(e)[:80]}"
    sc = info.get("router_scores") or {}
    return cue.joints, cue.mask, f"{info['path']} ({', '.join(f'{k} {v:.2f}' for k, v in sc.items())})"


def _router_kwargs() -> dict:
    import inspect

    from anyact_runtime.vfe import router as vfe
    params = inspect.signature(vfe.extract_cue).parameters
    return {"allow_sparse": True} if "allow_sparse" in params else {}


def reference_clips(shared: Path, ref: dict, clips=None, log=None):
    """The reference set's clips found under ``shared/data/videos`` (only those in ``clips`` if
    given) as ``(name, clip_ref, video path)``; a missing clip is skipped (and said, with ``log``)."""
    videos = Path(shared) / "data" / "videos"
    for clip, c in ref["clips"].items():
        if clips and clip not in clips:
            continue
        video = videos / clip
        if not video.is_file():
            if log is not None:
                log(f"{clip}: not found under {videos}, skipped")
            continue
        yield clip, c, video


def evaluate(shared: Path, ref: dict, clips=None, log=print) -> dict:
    from anyact_runtime.vfe.heads import KeypointHead
    out = {}
    for clip, c, video in reference_clips(shared, ref, clips, log):
        ann_frames = [a["frame"] for a in c["annotated"] if a["points"]]
        first = ann_frames[0]
        keys = whole_second_frames(c)
        rows = {}
        j, m, s = run_tracking(video, c, [first])
        rows["track, frame-0 keypoints"] = {**score(c, j, m, set(ann_frames) - {first}), "seconds": round(s, 1)}
        j, m, s = run_tracking(video, c, keys)
        given = sorted({n for a in c["annotated"] if a["frame"] in keys for n in a["points"]})
        valid = float(m[:, [_IDX[n] for n in given]].mean())
        rows["track, keyframes every 1 s"] = {**score(c, j, m, set(ann_frames) - set(keys)), "seconds": round(s, 1),
                                              "keyframes": keys, "valid_share": round(valid, 3)}
        for label, frames in (("frame-0 keypoints", [first]), ("keyframes every 1 s", keys)):
            j, m, s, how = run_product(video, c, frames)
            row = {**score(c, j, m, set(ann_frames) - set(frames)), "seconds": round(s, 1), "picked": how}
            if frames == keys:
                row.update(keyframes=keys, valid_share=round(float(m[:, [_IDX[n] for n in given]].mean()), 3))
            rows[f"track + re-anchoring, {label}"] = row
        for kind in ("human", "animal"):
            j, m, s = run_head(video, KeypointHead(kind))
            rows[f"{kind} head"] = {**score(c, j, m), "seconds": round(s, 1)}
        pts0 = next(a["points"] for a in c["annotated"] if a["frame"] == first)
        j, m, s = run_blazepose(video, pts0)
        rows["blazepose (first box from frame-0 keypoints)"] = {**score(c, j, m), "seconds": round(s, 1)}
        j, m, s = run_blazepose(video, None)
        rows["blazepose (first box from the human head)"] = {**score(c, j, m), "seconds": round(s, 1)}
        j, m, how = run_router(video)
        rows["router"] = {**(score(c, j, m) if j is not None else {"pck": None}), "picked": how}
        out[clip] = {"character": c["character"], "annotated_frames": len(ann_frames),
                     "annotated_joints": sum(len(a["points"]) for a in c["annotated"]), "rows": rows}
        log(f"{clip}: " + ", ".join(f"{k} {v.get('pck')}" for k, v in rows.items()))
    return out


def provenance() -> str:
    """Which code was measured: the commit, and whether the tracker / heads differ from it."""
    import subprocess
    try:  # the checkout that holds the reference set (git finds it from inside)
        root = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=REFERENCE.parent, capture_output=True,
                              text=True, timeout=10).stdout.strip() or str(REFERENCE.parent)
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "runtime/anyact_runtime", "models/vfe",
                                "examples/reference"], cwd=root, capture_output=True, text=True, timeout=10).stdout.split("\n")
    except (OSError, subprocess.SubprocessError):
        return "code: not a git checkout"
    changed = sorted({line[3:] for line in dirty if line.strip()})
    return f"code: commit {head or '?'}" + (f", with uncommitted changes in {', '.join(changed)}" if changed else "")


def markdown(res: dict) -> str:
    lines = ["# Video feature extractor on real footage (reference set)", "",
             "Command: `make eval-vfe-real` (`python -m anyact_export.eval_vfe --shared ../shared --out results/vfe_real.md`, "
             "also run by `make eval-vfe`). Reference: `examples/reference/reference.json` (by eye; format, joint "
             "definitions and the swap-tolerant rule in `examples/reference/README.md`). PCK@0.1 of the box diagonal: "
             "hits / annotated joints (an unreported joint is a miss); `reported` = share of annotated joints reported.",
             "", "Tracking rows are scored on annotated frames that are not keyframes (frame-0 row: every annotated "
             "frame after frame 0; 1-s row: the frames between the whole-second keyframes). Head rows are scored on "
             "every annotated frame.", "", f"Measured with {provenance()}.", ""]
    for clip, r in res.items():
        lines += [f"## {clip} ({r['character']}; {r['annotated_frames']} annotated frames, {r['annotated_joints']} joints)", "",
                  "| method | PCK@0.1 | hits / annotated | reported | notes |", "|---|---|---|---|---|"]
        for name, row in r["rows"].items():
            if row.get("pck") is None:
                lines.append(f"| {name} | - | - | - | {row.get('picked', '')} |")
                continue
            notes = []
            if "valid_share" in row:
                notes.append(f"valid share {row['valid_share']:.2f}; keyframes {row['keyframes']}")
            if "picked" in row:
                notes.append(row["picked"] if row["picked"].startswith(("re-anchored", "not re-anchored"))
                             else f"picked {row['picked']}")
            if "seconds" in row:
                notes.append(f"{row['seconds']} s")
            lines.append(f"| {name} | **{row['pck']:.3f}** | {row['hits']} / {row['annotated']} | {row['reported_share']:.2f} | "
                         f"{'; '.join(notes)} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default="../shared")
    ap.add_argument("--reference", default=str(REFERENCE))
    ap.add_argument("--out", default="results/vfe_real.md")
    ap.add_argument("--json", default=None, help="also write the numbers as JSON")
    ap.add_argument("--clip", action="append", default=None, help="only these clips (file names)")
    args = ap.parse_args(argv)
    ref = load_reference(args.reference)
    res = evaluate(Path(args.shared), ref, args.clip)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(markdown(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
