"""Re-anchoring clicked-keypoint tracks on a confident pose detector (issue 11 §1).

The patch tracker drifts on real footage (a squatting person: frame-0 PCK 0.57), while BlazePose
finds a person's joints in every frame (PCK 0.996 on the same clip). This module lets the
detector re-anchor the tracks, but only where it is finding *the clicked character*:

1. **At the keyframes** the user's clicks are the truth. BlazePose runs on each keyframe (up to
   :data:`MAX_CHECK_KEYFRAMES`), its first crop placed on the clicked points, and each clicked
   joint it reports is compared with the click: it agrees within :data:`AGREE_PCK` of the clicked
   points' box diagonal. The detector is used only if at least :data:`MIN_AGREE` of at least
   :data:`MIN_CHECKS` comparisons agree, and only if the clicks span at least :data:`MIN_DIAG_PX`
   (a dog, a bird, or a person beside the clicked dog fail
   here, and the clip is left to the tracker at the cost of those few detections). If it agrees
   better with left and right swapped, its sides are swapped for the whole clip (the user's labels
   win).
2. **Over the clip** it runs on every cue frame. A frame's detection is refused when its joints
   lie, in median, more than :data:`FRAME_GATE` diagonals from the joints the tracker holds in that
   frame (the detector jumped to someone else). Elsewhere a joint the detector reports confidently
   replaces the track where the track has drifted more than :data:`REPLACE_BEYOND` diagonals from
   it, or was lost; a track that stays close is kept (on good texture the tracker is sub-pixel,
   and the detector's joint centres sit a few pixels from ours). Joints the detector does not
   report keep the track. Clicked points on the keyframes are never changed.

**The animal head** (session 7) is the second detector, tried when BlazePose is refused. It is
less accurate than the tracker where the tracker holds (PCK@0.1 about 0.57 on the carpet dog
against the track's 0.86 with a keyframe every second), so it only fills in where the track is
weak, never over a confident track:

1. **At the keyframes** it runs on the square crop around the clicked points and must agree
   with them more loosely than BlazePose: within :data:`ANIMAL_AGREE_PCK` of the clicked diagonal
   for at least :data:`ANIMAL_MIN_AGREE` of at least :data:`MIN_CHECKS` comparisons (the two
   dogs of the reference set pass with 40-71%; the swan and the cockatoo fail with 25% or with
   fewer than 3 joints reported: ``make eval-vfe-real``'s notes; these levels were chosen on
   those clips, the only real footage here).
2. **Over the clip** its crop is placed by the track (:func:`track_box`: the tracked joints' box,
   at least :data:`TRACK_CROP_MIN` of the clicked diagonal, enlarged by the head's card ``crop_margin``), so
   it looks where the clicked character is. On frames where the tracker's coherence gate fired
   (:mod:`.coherence`: some tracks had left the character) or too little is tracked to place a
   crop, the head also searches the whole frame (``KeypointHead.detect``) and the more confident
   answer is used (with the gate, the walkway dog from frame-0 keypoints goes 0.228 -> 0.337,
   ``make eval-vfe-real``).
   A detection replaces a tracked joint only where the
   track's own confidence is under :data:`TRACK_TRUST` (on the dogs, from frame-0 keypoints, such joints are right 3 times
   in 53, ``python -m anyact_export.eval_track_confidence``) or the joint was lost
   (:func:`fill_low_confidence`); the tracker's confident joints and the clicks are kept.

:func:`reanchor` and :func:`fill_low_confidence` are the numpy cores (known-answer tests);
:func:`reanchor_clip` runs them on a clip for :func:`~anyact_runtime.vfe.router.extract_cue`
(``reanchor=True``: BlazePose if it agrees with the clicks, else the animal head if it does, else
the track unchanged; off by default because the pass over every frame costs time: on a person it
roughly triples extraction).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..motion.skeleton import CUE_JOINT_NAMES

__all__ = ["AGREE_PCK", "MIN_AGREE", "MIN_CHECKS", "FRAME_GATE", "REPLACE_BEYOND", "MAX_CHECK_KEYFRAMES", "MIN_DIAG_PX",
           "SIDE_SWAP", "ANIMAL_AGREE_PCK", "ANIMAL_MIN_AGREE", "TRACK_TRUST", "TRACK_CROP_MIN",
           "Agreement", "SeededHead", "box_diagonal", "agreement", "reanchor", "fill_low_confidence", "track_box",
           "reanchor_with_blazepose", "reanchor_with_animal_head", "reanchor_clip"]

AGREE_PCK = 0.1          # a detection agrees with a click within 0.1 of the clicked box diagonal
MIN_AGREE = 0.6          # share of the keyframe comparisons that must agree
MIN_CHECKS = 3           # comparisons needed before the detector is trusted at all
FRAME_GATE = 0.3         # a frame's detection this far (median, in diagonals) from the track is someone else
REPLACE_BEYOND = 0.05    # a tracked joint this far (in diagonals) from a confident detection has drifted
MAX_CHECK_KEYFRAMES = 5  # keyframes the detector is checked on
# Characters whose clicked points span less than this (pixels) are left to the tracker: on a
# 428x240 test render (diagonal 129 px) BlazePose passes the keyframe check yet its joints are a
# median 5.1 px off over the clip, against 0.35 px for the tracker (tests/test_cue_cli.py's clip).
MIN_DIAG_PX = 200.0
ANIMAL_AGREE_PCK = 0.2   # the animal head agrees with a click within 0.2 of the clicked diagonal ...
ANIMAL_MIN_AGREE = 0.35  # ... for this share of the keyframe comparisons
TRACK_TRUST = 0.7        # tracked joints at or above this confidence are never replaced by the animal head
TRACK_CROP_MIN = 0.7     # the animal head's crop spans at least this share of the clicked diagonal (before the margin)
# cue joint index -> the index of the same joint on the other side
SIDE_SWAP = np.array([CUE_JOINT_NAMES.index(n.replace("l_", "R_").replace("r_", "l_").replace("R_", "r_"))
                      for n in CUE_JOINT_NAMES])


@dataclass
class Agreement:
    accepted: bool
    swapped: bool
    agree: float       # share of comparisons that agree (with the chosen sides)
    checks: int        # clicked joints the detector reported at the checked keyframes
    reason: str

    def to_dict(self) -> dict:
        return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def box_diagonal(points) -> float:
    """The diagonal of the clicked points' bounding box, in pixels (points: (N, 2))."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2:
        return 0.0
    return float(np.hypot(*(p.max(0) - p.min(0))))


def agreement(det_joints: np.ndarray, det_mask: np.ndarray, clicked_joints: np.ndarray,
              clicked_mask: np.ndarray, diag: float, within: float = AGREE_PCK,
              need: float = MIN_AGREE) -> Agreement:
    """Compare detections with the clicks at K keyframes: all arrays (K, 10[, 2]) in cue order. A
    detection agrees within ``within`` of ``diag``; ``need``: the share that must agree."""
    det_joints, clicked_joints = np.asarray(det_joints, float), np.asarray(clicked_joints, float)
    det_mask, clicked_mask = np.asarray(det_mask, bool), np.asarray(clicked_mask, bool)
    if not diag > 0:
        return Agreement(False, False, 0.0, 0, "the clicked points span no box")
    best = None
    for swapped in (False, True):
        dj = det_joints[:, SIDE_SWAP] if swapped else det_joints
        dm = det_mask[:, SIDE_SWAP] if swapped else det_mask
        both = dm & clicked_mask
        n = int(both.sum())
        hits = int((np.hypot(*(dj - clicked_joints).transpose(2, 0, 1)) <= within * diag)[both].sum())
        share = hits / n if n else 0.0
        if best is None or share > best[0]:
            best = (share, swapped, n)
    share, swapped, n = best
    if n < MIN_CHECKS:
        return Agreement(False, swapped, share, n, f"the detector reported {n} of the clicked joints "
                                                   f"(at least {MIN_CHECKS} needed)")
    if share < need:
        return Agreement(False, swapped, share, n, f"the detector agreed with {share:.0%} of the clicks "
                                                   f"({need:.0%} needed): it is not finding this character")
    return Agreement(True, swapped, share, n, "agrees with the clicks")


def reanchor(track_joints: np.ndarray, track_mask: np.ndarray, det_joints: np.ndarray, det_mask: np.ndarray,
             diag: float, keep: np.ndarray | None = None, swapped: bool = False) -> tuple[np.ndarray, np.ndarray, dict]:
    """Fuse a track (F, 10, 2) / (F, 10) with detections of the same frames (see the module
    docstring). ``keep``: (F, 10) bool of entries never changed (the clicks). Returns joints,
    mask and counts."""
    tj, tm = np.asarray(track_joints, np.float32), np.asarray(track_mask, bool)
    dj, dm = np.asarray(det_joints, np.float32), np.asarray(det_mask, bool)
    if tj.shape != dj.shape or tm.shape != dm.shape or tj.shape[:2] != tm.shape:
        raise ValueError(f"track {tj.shape}/{tm.shape} and detections {dj.shape}/{dm.shape} must match")
    if swapped:
        dj, dm = dj[:, SIDE_SWAP], dm[:, SIDE_SWAP]
    keep = np.zeros_like(tm) if keep is None else np.asarray(keep, bool)
    dist = np.hypot(*(dj - tj).transpose(2, 0, 1))  # (F, 10)
    refused = np.zeros(len(tj), bool)
    for i in range(len(tj)):
        both = tm[i] & dm[i]
        if both.sum() >= 2 and np.median(dist[i][both]) > FRAME_GATE * diag:
            refused[i] = True
    use = dm & ~refused[:, None] & ~keep & (~tm | (dist > REPLACE_BEYOND * diag))
    joints = np.where(use[..., None], dj, tj)
    mask = tm | use
    joints = np.where(mask[..., None], joints, 0.0).astype(np.float32)
    stats = {"frames_refused": int(refused.sum()), "entries_replaced": int((use & tm).sum()),
             "entries_recovered": int((use & ~tm).sum()), "frames": len(tj)}
    return joints, mask, stats


def _clicked_arrays(kf) -> tuple[np.ndarray, np.ndarray]:
    joints = np.zeros((len(CUE_JOINT_NAMES), 2), np.float64)
    mask = np.zeros(len(CUE_JOINT_NAMES), bool)
    for j, n in enumerate(CUE_JOINT_NAMES):
        if n in kf.points:
            joints[j], mask[j] = kf.points[n], True
    return joints, mask


def _click_mask(keyframes, shape, first: int, stop: int, stride: int) -> np.ndarray:
    """(F, 10) bool: the clicked entries of the cue frames (cue frame i = video frame first + i * stride)."""
    keep = np.zeros(shape, bool)
    for k in keyframes:
        if first <= k.frame < stop and (k.frame - first) % stride == 0:
            i = (k.frame - first) // stride
            if i < len(keep):
                keep[i] = _clicked_arrays(k)[1]
    return keep


def fill_low_confidence(track_joints: np.ndarray, track_mask: np.ndarray, track_conf: np.ndarray,
                        det_joints: np.ndarray, det_mask: np.ndarray, keep: np.ndarray | None = None,
                        swapped: bool = False) -> tuple[np.ndarray, np.ndarray, dict]:
    """Fill a track (F, 10, 2) / (F, 10) with detections of the same frames where the track's
    confidence (F, 10) is under :data:`TRACK_TRUST` or the joint is lost; ``keep`` (F, 10) bool
    entries (the clicks) never change. Returns joints, mask and counts."""
    tj, tm = np.asarray(track_joints, np.float32), np.asarray(track_mask, bool)
    tc = np.asarray(track_conf, np.float32)
    dj, dm = np.asarray(det_joints, np.float32), np.asarray(det_mask, bool)
    if tj.shape != dj.shape or tm.shape != dm.shape or tc.shape != tm.shape or tj.shape[:2] != tm.shape:
        raise ValueError(f"track {tj.shape}/{tm.shape}/{tc.shape} and detections {dj.shape}/{dm.shape} must match")
    if swapped:
        dj, dm = dj[:, SIDE_SWAP], dm[:, SIDE_SWAP]
    keep = np.zeros_like(tm) if keep is None else np.asarray(keep, bool)
    use = dm & ~keep & (~tm | (tc < TRACK_TRUST))
    joints = np.where(use[..., None], dj, tj)
    mask = tm | use
    joints = np.where(mask[..., None], joints, 0.0).astype(np.float32)
    return joints, mask, {"entries_replaced": int((use & tm).sum()), "entries_recovered": int((use & ~tm).sum()),
                          "frames": len(tj)}


def track_box(joints: np.ndarray, mask: np.ndarray, diag: float, margin: float) -> tuple[float, float, float] | None:
    """The square crop ``(cx, cy, side)`` around one frame's tracked joints (10, 2) / (10,): their
    box, its side at least :data:`TRACK_CROP_MIN` ``* diag``, enlarged by ``margin`` (the head's
    ``crop_margin``). None with fewer than 2 tracked joints (nothing says where the character is)."""
    p = np.asarray(joints, np.float64)[np.asarray(mask, bool)]
    if len(p) < 2:
        return None
    lo, hi = p.min(0), p.max(0)
    side = max(float((hi - lo).max()), TRACK_CROP_MIN * diag, 16.0) * margin
    c = (lo + hi) / 2
    return float(c[0]), float(c[1]), side


class SeededHead:
    """A head whose first crop is ``box`` (e.g. :func:`~.blazepose.box_from_points` of clicked
    keypoints); after that it follows its own landmarks."""

    def __init__(self, head, box):
        self.head, self.kind, self.box = head, head.kind, box

    def detect(self, frame, threshold, box):
        if box is None and self.box is not None:
            box, self.box = self.box, None
        return self.head.detect(frame, threshold, box)


def reanchor_with_blazepose(video, cue, keyframes, info, first: int, stop: int, stride: int,
                            model_dir=None, progress=None):
    """Re-anchor a tracked cue (cue frame ``i`` = video frame ``first + i * stride``) on BlazePose,
    if BlazePose agrees with the clicks. Returns ``(cue, report)``; the cue is unchanged when the
    detector is not used (``report["used"]`` False and ``report["reason"]`` says why)."""
    from ..cue.cue import Cue
    from ..cue.keypoint_sets import to_cue
    from ..progress import QUIET
    from .blazepose import BlazePoseHead, box_from_points
    from .heads import THRESHOLD, detect_clip
    from .video import iter_frames

    if not BlazePoseHead.available(model_dir):
        return cue, {"detector": "blazepose", "used": False, "reason": "the BlazePose graph is not installed"}
    kfs = [k for k in keyframes if first <= k.frame < stop][:MAX_CHECK_KEYFRAMES]
    if not kfs:
        return cue, {"detector": "blazepose", "used": False, "reason": "no keyframe in the stretch"}
    diag = float(np.median([box_diagonal(list(k.points.values())) for k in kfs]))
    if diag < MIN_DIAG_PX:
        return cue, {"detector": "blazepose", "used": False, "diag_px": round(diag, 1),
                     "reason": f"the clicked points span {diag:.0f} px (at least {MIN_DIAG_PX:.0f} px needed for the detector)"}
    head = BlazePoseHead(model_dir)
    by_frame = {k.frame: k for k in kfs}
    det_j, det_m, cl_j, cl_m = [], [], [], []
    for f, frame in iter_frames(video, frames=sorted(by_frame), info=info, max_seconds=None):
        p, c, _ = head.detect(frame, THRESHOLD, box_from_points(by_frame[f].points))
        jp, jc = to_cue(p[None], c[None], "human", THRESHOLD)
        det_j.append(jp[0]); det_m.append(jc[0] >= THRESHOLD)
        cj, cm = _clicked_arrays(by_frame[f])
        cl_j.append(cj); cl_m.append(cm)
    ag = agreement(np.stack(det_j), np.stack(det_m), np.stack(cl_j), np.stack(cl_m), diag)
    report = {"detector": "blazepose", "used": ag.accepted, **ag.to_dict(), "diag_px": round(diag, 1)}
    if not ag.accepted:
        return cue, report
    frames = range(first, stop, stride)
    seeded = SeededHead(head, box_from_points(kfs[0].points))
    with (progress or QUIET).stage("re-anchoring on BlazePose", len(frames)) as tick:
        dj, dm, _ = detect_clip(seeded, (fr for _, fr in iter_frames(video, stride, info=info, start=first, stop=stop,
                                                                      max_seconds=None)), cue.fps, progress=tick)
    n = min(len(dj), len(cue.joints))
    keep = _click_mask(keyframes, cue.mask.shape, first, stop, stride)
    joints, mask = cue.joints.copy(), cue.mask.copy()
    joints[:n], mask[:n], stats = reanchor(cue.joints[:n], cue.mask[:n], dj[:n], dm[:n], diag, keep[:n], ag.swapped)
    report.update(stats)
    return Cue(joints=joints, mask=mask, fps=cue.fps, size=cue.size), report


def reanchor_with_animal_head(video, cue, conf, keyframes, info, first: int, stop: int, stride: int,
                              model_dir=None, progress=None, doubt=None):
    """Fill the weak parts of a tracked cue (``conf``: the tracker's (F, 10) confidence) with the
    animal head, if it agrees with the clicks (module docstring). ``doubt``: (F,) bool frames where
    the track may have left the character (the tracker's coherence gate fired there); the head also
    searches the whole frame there. Returns ``(cue, report)``."""
    from ..cue.cue import Cue
    from ..cue.keypoint_sets import to_cue
    from ..progress import QUIET
    from .heads import THRESHOLD, HeadError, KeypointHead
    from .video import iter_frames

    try:
        head = KeypointHead("animal", model_dir)  # with the flip test (heads.FLIP_TEST), as everywhere
    except HeadError as e:
        return cue, {"detector": "animal", "used": False, "reason": str(e)}
    kfs = [k for k in keyframes if first <= k.frame < stop][:MAX_CHECK_KEYFRAMES]
    if not kfs:
        return cue, {"detector": "animal", "used": False, "reason": "no keyframe in the stretch"}
    diag = float(np.median([box_diagonal(list(k.points.values())) for k in kfs]))
    by_frame = {k.frame: k for k in kfs}
    det_j, det_m, cl_j, cl_m = [], [], [], []
    for f, frame in iter_frames(video, frames=sorted(by_frame), info=info, max_seconds=None):
        cj, cm = _clicked_arrays(by_frame[f])
        box = track_box(cj, cm, diag, head.crop_margin)
        if box is None:
            continue
        p, c = head.detect_in(frame, box)
        jp, jc = to_cue(p[None], c[None], "animal", THRESHOLD)
        det_j.append(jp[0]); det_m.append(jc[0] >= THRESHOLD)
        cl_j.append(cj); cl_m.append(cm)
    if not det_j:
        return cue, {"detector": "animal", "used": False, "reason": "no keyframe has 2 clicked joints to place a crop"}
    ag = agreement(np.stack(det_j), np.stack(det_m), np.stack(cl_j), np.stack(cl_m), diag,
                   within=ANIMAL_AGREE_PCK, need=ANIMAL_MIN_AGREE)
    report = {"detector": "animal", "used": ag.accepted, **ag.to_dict(), "diag_px": round(diag, 1)}
    if not ag.accepted:
        return cue, report
    n = len(cue.joints)
    dj = np.zeros((n, len(CUE_JOINT_NAMES), 2), np.float32)
    dm = np.zeros((n, len(CUE_JOINT_NAMES)), bool)
    keep = _click_mask(keyframes, cue.mask.shape, first, stop, stride)
    if conf is None:  # a tracker without confidences: only lost joints are filled
        conf = cue.mask.astype(np.float32)
    # the head runs only on frames with a joint it may fill (the result is the same as running it everywhere)
    weak = ((~cue.mask | (np.asarray(conf) < TRACK_TRUST)) & ~keep).any(1)
    want = [first + i * stride for i in np.flatnonzero(weak)]
    doubt = np.zeros(n, bool) if doubt is None else np.asarray(doubt, bool)
    searched = 0
    with (progress or QUIET).stage("re-anchoring on the animal head", len(want)) as tick:
        for f, frame in iter_frames(video, frames=want, info=info, max_seconds=None):
            i = (f - first) // stride
            box = track_box(cue.joints[i], cue.mask[i], diag, head.crop_margin)
            p = c = None
            if box is not None:
                p, c = head.detect_in(frame, box)
            if box is None or doubt[i]:  # the track may be off the character: look for it in the whole frame too
                ps, cs, _ = head.detect(frame, THRESHOLD, None)
                searched += 1
                if p is None or cs.mean() > c.mean():
                    p, c = ps, cs
            if p is not None:
                jp, jc = to_cue(p[None], c[None], "animal", THRESHOLD)
                dj[i], dm[i] = jp[0], jc[0] >= THRESHOLD
            tick(1)
    joints, mask, stats = fill_low_confidence(cue.joints, cue.mask, conf, dj, dm, keep, ag.swapped)
    report.update(stats, frames_detected=len(want), frames_searched=searched)
    return Cue(joints=joints, mask=mask, fps=cue.fps, size=cue.size), report


def reanchor_clip(video, cue, conf, keyframes, info, first: int, stop: int, stride: int, model_dir=None, progress=None,
                  doubt=None):
    """``extract_cue(..., reanchor=True)``: BlazePose where it agrees with the clicks, else the
    animal head where it does, else the track unchanged. Returns ``(cue, report)``; ``report`` is
    the detector used (or the last one tried), with the refusals of the ones before it under
    ``"refused"``."""
    refused = []
    out, report = reanchor_with_blazepose(video, cue, keyframes, info, first, stop, stride,
                                          model_dir=model_dir, progress=progress)
    if not report["used"]:
        refused.append({k: report[k] for k in ("detector", "reason")})
        out, report = reanchor_with_animal_head(video, cue, conf, keyframes, info, first, stop, stride,
                                                model_dir=model_dir, progress=progress, doubt=doubt)
    if refused:
        report["refused"] = refused
    return out, report
