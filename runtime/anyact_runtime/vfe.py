"""The video feature extractor: video -> sparse 2D cue, choosing its path (the router).

* **keypoints given** (path A): the user's clicked joints are tracked through the video
  (:func:`~anyact_runtime.tracking.track_keypoints`); this works for any character and always
  overrides the automatic paths.
* **no keypoints** (path B): both learned heads (:mod:`~anyact_runtime.heads`) look at
  ``ROUTER_FRAMES`` frames spread over the clip; the head whose mapped cue joints are more
  confident (mean of the per-frame median confidence) wins if that score reaches
  ``ROUTER_MIN_SCORE``, and then runs on every frame. Otherwise a :class:`RouterError` says
  which keypoints to click and how.

``extract_cue(video, keypoints=None, path="auto", stride=1)`` -> ``(Cue, info)``; ``info``
records the path taken, the router's scores and per-joint valid shares.
"""
from __future__ import annotations

import numpy as np

from .cue import Cue
from .errors import AnyActError
from .skeleton import CUE_JOINT_NAMES
from .video import MAX_SECONDS, check_stride, iter_frames, probe

PATHS = ("auto", "track", "human", "animal")
ROUTER_FRAMES = 8
ROUTER_MIN_SCORE = 0.35

KEYPOINT_HELP = (
    "supply keypoints: a JSON file {\"frame\": 0, \"points\": {\"root\": [x, y], \"head\": [x, y], ...}} "
    "with any of the 10 joints " + ", ".join(CUE_JOINT_NAMES) + " clicked on one frame (pixels, x right, "
    "y down; several keyframes as a list re-anchor the tracker; schema in docs/keypoints.md), passed as "
    "--keypoints KP.json or keypoints=...")


class RouterError(AnyActError):
    """No automatic path is confident enough for this video (``scores``: per head, if measured)."""

    def __init__(self, message: str, scores: dict | None = None):
        super().__init__(message)
        self.scores = scores


def _heads(model_dir=None, kinds=None):
    from .blazepose import make_head  # "human": BlazePose where it ships (runtime/anyact_runtime/blazepose.py)
    from .heads import HEAD_KINDS, HeadError
    try:
        return {k: make_head(k, model_dir) for k in (kinds or HEAD_KINDS)}
    except HeadError as e:
        raise RouterError(f"{e}; without the learned heads, {KEYPOINT_HELP}") from None


def route(video, info=None, model_dir=None, heads=None) -> tuple[str, dict]:
    """Pick a learned head for a video: returns (kind, {kind: score})."""
    from .heads import THRESHOLD
    from .keypoint_sets import to_cue

    info = info or probe(video)
    heads = heads or _heads(model_dir)
    picks = np.unique(np.linspace(0, info.frame_count - 1, min(ROUTER_FRAMES, info.frame_count)).round().astype(int))
    scores = {k: [] for k in heads}
    for _, frame in iter_frames(video, frames=picks.tolist(), info=info):
        for kind, head in heads.items():
            p, c, _ = head.detect(frame, THRESHOLD)
            _, jc = to_cue(p[None], c[None], kind, THRESHOLD)
            scores[kind].append(float(np.median(jc[0])))
    score = {k: float(np.mean(v)) if v else 0.0 for k, v in scores.items()}
    best = max(score, key=score.get)
    if score[best] < ROUTER_MIN_SCORE:
        raise RouterError(f"{video}: neither keypoint head is confident on this clip (scores "
                          + ", ".join(f"{k} {v:.2f}" for k, v in score.items())
                          + f"; {ROUTER_MIN_SCORE} needed): {KEYPOINT_HELP}", scores=score)
    return best, score


def extract_cue(video, keypoints=None, path: str = "auto", stride: int = 1, model_dir=None,
                max_seconds: float | None = MAX_SECONDS, progress=None) -> tuple[Cue, dict]:
    """Video (+ optional user keypoints) -> (Cue in the video's pixels, info dict).

    ``path``: "auto" (keypoints -> tracking, else the router), "track" (needs keypoints),
    "human" or "animal" (force one head). ``progress``: a :class:`~anyact_runtime.progress.Progress`."""
    from .progress import QUIET
    progress = progress or QUIET
    if path not in PATHS:
        raise AnyActError(f"unknown extraction path {path!r}; expected one of {PATHS}")
    check_stride(stride)
    info = probe(video, max_seconds=max_seconds)
    stride = check_stride(stride, info.frame_count)
    if keypoints is not None and path in ("human", "animal"):
        raise AnyActError(f"keypoints were given but path={path!r} forces a learned head: use path='auto' or 'track'")
    if keypoints is not None or path == "track":
        if keypoints is None:
            raise AnyActError(f"path 'track' needs keypoints: {KEYPOINT_HELP}")
        from .tracking import track_keypoints
        cue, stats = track_keypoints(video, keypoints, stride=stride, max_seconds=max_seconds, return_stats=True,
                                     progress=progress)
        res = {"path": "track", "tracking_fps": round(float(stats.fps), 1)}
    else:
        from .heads import detect_clip
        heads = _heads(model_dir, None if path == "auto" else (path,))  # a forced head loads alone
        scores = None
        kind = path
        if path == "auto":
            kind, scores = route(video, info, heads=heads)
        fps = info.fps / stride
        with progress.stage(f"{kind} keypoints", len(range(0, info.frame_count, stride))) as tick:
            joints, mask, _ = detect_clip(heads[kind], (f for _, f in iter_frames(video, stride, info=info)), fps,
                                          progress=tick)
        if not mask[:, 0].any():
            raise AnyActError(f"{video}: the root (hips) was never found by the {kind} head, so no cue can be "
                              f"made: {KEYPOINT_HELP}")
        cue = Cue(joints=joints, mask=mask, fps=fps, size=(info.width, info.height))
        res = {"path": kind, "router_scores": scores}
    res["valid_share"] = {n: round(float(v), 3) for n, v in zip(CUE_JOINT_NAMES, cue.mask.mean(0))}
    if not cue.mask[:, 0].any():
        raise AnyActError(f"{video}: the root was never tracked, so no cue can be made: click the root "
                          f"(hips) on a keyframe")
    return cue, res
