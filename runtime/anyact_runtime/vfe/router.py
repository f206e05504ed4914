"""The video feature extractor: video -> sparse 2D cue, choosing its path (the router).

* **keypoints given** (path A): the user's clicked joints are tracked through the video
  (:func:`~anyact_runtime.vfe.tracking.track_keypoints`); this works for any character and always
  overrides the automatic paths.
* **no keypoints** (path B): both learned heads (:mod:`~anyact_runtime.vfe.heads`) look at
  ``ROUTER_FRAMES`` frames spread over the clip; the head whose mapped cue joints are more
  confident (mean of the per-frame median confidence) wins if that score reaches
  ``ROUTER_MIN_SCORE``, and then runs on every frame. Otherwise a :class:`RouterError` says
  which keypoints to click and how.

``extract_cue(video, keypoints=None, path="auto", stride=1, start=None, end=None,
allow_sparse=False)`` -> ``(Cue, info)``; ``info`` records the path taken, the router's scores
and the honesty report (:func:`cue_report`): per joint the valid share and the spans where it was
lost, the share of the cue that is valid once frames without a root are blanked, and the frames
where a keyframe would help. Below :data:`MIN_VALID_SHARE` (60 %) valid, :class:`SparseCueError`
stops the call (naming those frames) unless ``allow_sparse=True``.

``start`` / ``end`` (seconds, see :func:`frame_range`) pick a stretch of the clip: the cue's
frame 0 is the video frame ``round(start * fps)``; keyframes outside the stretch are not used.
"""
from __future__ import annotations

import numpy as np

from ..cue.cue import Cue
from ..errors import AnyActError
from ..motion.skeleton import CUE_JOINT_NAMES
from .video import MAX_SECONDS, check_stride, iter_frames, probe

PATHS = ("auto", "track", "human", "animal")
MIN_VALID_SHARE = 0.6   # below this share of valid joint-frames, extraction stops (allow_sparse overrides)
MAX_SUGGESTIONS = 5
ROUTER_FRAMES = 8
ROUTER_MIN_SCORE = 0.35

KEYPOINT_HELP = (
    "supply keypoints: a JSON file {\"frame\": 0, \"points\": {\"root\": [x, y], \"head\": [x, y], ...}} "
    "with any of the 10 joints " + ", ".join(CUE_JOINT_NAMES) + " clicked on one frame (pixels, x right, "
    "y down; several keyframes as a list re-anchor the tracker; schema in docs/keypoints.md), passed as "
    "--keypoints KP.json or keypoints=...")


class SparseCueError(AnyActError):
    """Too little of the extracted cue is valid; ``report`` is :func:`cue_report`'s dict, ``cue``
    and ``info`` what extraction produced (``allow_sparse=True`` returns them instead)."""

    def __init__(self, message: str, report: dict, cue=None, info: dict | None = None):
        super().__init__(message)
        self.report, self.cue, self.info = report, cue, info


def frame_range(info, start: float | None = None, end: float | None = None) -> tuple[int, int]:
    """``start`` / ``end`` in seconds (None: the clip's start / end) -> video frames
    ``[first, stop)``: ``first = round(start * fps)``, ``stop = round(end * fps)`` (at most the
    frame count). Raises :class:`AnyActError` unless ``0 <= start < end <= duration`` and the
    stretch holds at least 2 frames."""
    import math
    import numbers
    dur = info.frame_count / info.fps
    vals = {}
    for name, v in (("start", start), ("end", end)):
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            raise AnyActError(f"{name} must be a number of seconds, got {v!r}")
        if v < 0:
            raise AnyActError(f"{name} must be >= 0 seconds, got {v:g}")
        if v > dur + 0.5 / info.fps:
            raise AnyActError(f"{name} = {v:g} s is past the end of the clip ({dur:.2f} s long)")
        vals[name] = float(v)
    s0 = vals.get("start", 0.0)
    e0 = vals.get("end", dur)
    if e0 <= s0:
        raise AnyActError(f"end ({e0:g} s) must be after start ({s0:g} s)")
    first = int(round(s0 * info.fps))
    stop = min(info.frame_count, int(round(e0 * info.fps))) if "end" in vals else info.frame_count
    if stop - first < 2:
        raise AnyActError(f"the stretch {s0:g}-{e0:g} s holds {max(stop - first, 0)} frame(s) at {info.fps:g} fps; "
                          f"at least 2 are needed")
    return first, stop


def _spans(bad: np.ndarray) -> list[tuple[int, int]]:
    """Runs of True in ``bad``: [(first, last)] (inclusive)."""
    d = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    return [(int(a), int(b) - 1) for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]


def cue_report(cue: Cue, given=None, first_frame: int = 0, stride: int = 1, video_fps: float | None = None) -> dict:
    """The honesty report of an extracted cue.

    ``given``: the joints the extraction was asked for (the clicked ones; default: every joint
    valid somewhere). A joint-frame counts as valid when the joint and that frame's root are
    valid (the normalisation blanks frames without a root). Returns ``valid_share`` (per given
    joint, of the raw mask), ``cue_valid_share`` (mean over given joints and frames, root rule
    applied), ``lost_spans`` (per given joint, ``[first, last]`` video frames where it is not
    valid), ``weak_spans`` (video frames where less than :data:`MIN_VALID_SHARE` of the given
    joints are valid) and ``suggest_keyframes`` (the middle frames of the longest weak spans, at
    most :data:`MAX_SUGGESTIONS`)."""
    mask = np.asarray(cue.mask, bool)
    if given is None:
        given = [n for j, n in enumerate(CUE_JOINT_NAMES) if mask[:, j].any()]
    gi = [CUE_JOINT_NAMES.index(n) for n in given]
    eff = mask & mask[:, :1]
    vf = video_fps if video_fps is not None else cue.fps * stride

    def vframe(i: int) -> int:
        return int(first_frame + i * stride)

    lost = {}
    for n, j in zip(given, gi):
        lost[n] = [[vframe(a), vframe(b)] for a, b in _spans(~eff[:, j])]
    per_frame = eff[:, gi].mean(1) if gi else np.zeros(len(mask))
    weak = _spans(per_frame < MIN_VALID_SHARE)
    longest = sorted(weak, key=lambda ab: (-(ab[1] - ab[0]), ab[0]))[:MAX_SUGGESTIONS]
    suggest = sorted(vframe((a + b) // 2) for a, b in longest)
    return {"given": list(given),
            "valid_share": {n: round(float(mask[:, j].mean()), 3) for n, j in zip(given, gi)},
            "cue_valid_share": round(float(eff[:, gi].mean()) if gi else 0.0, 3),
            "lost_spans": lost,
            "weak_spans": [[vframe(a), vframe(b)] for a, b in weak],
            "suggest_keyframes": suggest,
            "suggest_seconds": [round(f / vf, 2) for f in suggest],
            "first_frame": int(first_frame), "stride": int(stride)}


def check_sparse(report: dict, video, allow_sparse: bool, cue=None, info: dict | None = None) -> None:
    """Raise :class:`SparseCueError` if less than :data:`MIN_VALID_SHARE` of the cue is valid
    (unless ``allow_sparse``); the message names the joints lost longest and the frames where a
    keyframe would help."""
    share = report["cue_valid_share"]
    if allow_sparse or share >= MIN_VALID_SHARE:
        return
    worst = sorted(report["lost_spans"].items(), key=lambda kv: -sum(b - a + 1 for a, b in kv[1]))[:3]
    lost = "; ".join(f"{n} in frames " + ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in spans[:3])
                     + (" ..." if len(spans) > 3 else "") for n, spans in worst if spans)
    where = ", ".join(f"{f} ({t:g} s)" for f, t in zip(report["suggest_keyframes"], report["suggest_seconds"]))
    raise SparseCueError(
        f"{video}: only {100 * share:.0f}% of the cue is valid ({100 * MIN_VALID_SHARE:.0f}% needed; lost: {lost}). "
        f"A keyframe would help at frame(s) {where}: click the joints on those frames (add them to the "
        f"keypoint file's \"keyframes\", docs/keypoints.md) and re-run, or pass --allow-sparse "
        f"(allow_sparse=True) to go on with this cue", report, cue, info)


class RouterError(AnyActError):
    """No automatic path is confident enough for this video (``scores``: per head, if measured)."""

    def __init__(self, message: str, scores: dict | None = None):
        super().__init__(message)
        self.scores = scores


def _heads(model_dir=None, kinds=None):
    from .blazepose import make_head  # "human": BlazePose where it ships (runtime/anyact_runtime/vfe/blazepose.py)
    from .heads import HEAD_KINDS, HeadError
    try:
        return {k: make_head(k, model_dir) for k in (kinds or HEAD_KINDS)}
    except HeadError as e:
        raise RouterError(f"{e}; without the learned heads, {KEYPOINT_HELP}") from None


def route(video, info=None, model_dir=None, heads=None) -> tuple[str, dict]:
    """Pick a learned head for a video: returns (kind, {kind: score})."""
    from ..cue.keypoint_sets import to_cue
    from .heads import THRESHOLD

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
                max_seconds: float | None = MAX_SECONDS, progress=None, start: float | None = None,
                end: float | None = None, allow_sparse: bool = False, reanchor: bool = False) -> tuple[Cue, dict]:
    """Video (+ optional user keypoints) -> (Cue in the video's pixels, info dict).

    ``path``: "auto" (keypoints -> tracking, else the router), "track" (needs keypoints),
    "human" or "animal" (force one head). ``progress``: a :class:`~anyact_runtime.progress.Progress`.
    ``start`` / ``end``: the stretch in seconds (:func:`frame_range`). ``info["report"]`` is
    :func:`cue_report`; under :data:`MIN_VALID_SHARE` valid, :class:`SparseCueError` unless
    ``allow_sparse``. ``reanchor=True``: with keypoints, let BlazePose re-anchor the tracks where it
    agrees with the clicks, else let the animal head fill the weak parts of the tracks where it
    agrees with them (:mod:`.anchor`; ``info["reanchor"]`` says which was used and why).
    Off by default: on a person it runs BlazePose on every frame, which roughly triples extraction
    time (``make bench``: 10 s clip, 2.35 -> 7.1 s)."""
    from ..progress import QUIET
    progress = progress or QUIET
    if path not in PATHS:
        raise AnyActError(f"unknown extraction path {path!r}; expected one of {PATHS}")
    check_stride(stride)
    info = probe(video, max_seconds=max_seconds)
    first, stop = frame_range(info, start, end)
    stride = check_stride(stride, stop - first)
    if reanchor and keypoints is None:
        raise AnyActError("reanchor=True re-anchors the tracks of clicked keypoints: give keypoints "
                          f"(without them a learned head runs and there is nothing to re-anchor); {KEYPOINT_HELP}")
    if keypoints is not None and path in ("human", "animal"):
        raise AnyActError(f"keypoints were given but path={path!r} forces a learned head: use path='auto' or 'track'")
    if keypoints is not None or path == "track":
        if keypoints is None:
            raise AnyActError(f"path 'track' needs keypoints: {KEYPOINT_HELP}")
        from .tracking import as_keyframes, track_keypoints
        kfs = as_keyframes(keypoints, info)
        cue, stats = track_keypoints(video, kfs, stride=stride, max_seconds=max_seconds, return_stats=True,
                                     progress=progress, start_frame=first, end_frame=stop)
        res = {"path": "track", "tracking_fps": round(float(stats.fps), 1)}
        given = list(stats.given)
        gi = [CUE_JOINT_NAMES.index(n) for n in given]
        if stats.root_estimated is not None:
            res["root_estimated_share"] = round(float(stats.root_estimated.mean()), 3)
        if stats.interpolated is not None:  # entries placed between two close keyframes, not tracked
            res["interpolated_share"] = round(float(stats.interpolated[:, gi].mean()), 3) if gi else 0.0
            res["interpolated_spans"] = {n: [[int(first + a * stride), int(first + b * stride)]
                                             for a, b in _spans(stats.interpolated[:, j])]
                                         for n, j in zip(given, gi) if stats.interpolated[:, j].any()}
        if stats.gated is not None:  # tracked entries masked because they had left the character
            res["gated_share"] = round(float(stats.gated[:, gi].mean()), 3) if gi else 0.0
        if reanchor:
            from .anchor import reanchor_clip
            doubt = stats.gated.any(1) if stats.gated is not None else None
            cue, res["reanchor"] = reanchor_clip(video, cue, stats.confidence, kfs, info, first, stop, stride,
                                                 model_dir=model_dir, progress=progress, doubt=doubt)
    else:
        from .heads import RESEARCH_SECONDS, KeypointHead, detect_clip
        heads = _heads(model_dir, None if path == "auto" else (path,))  # a forced head loads alone
        scores = None
        kind = path
        if path == "auto":
            kind, scores = route(video, info, heads=heads)
        fps = info.fps / stride
        with progress.stage(f"{kind} keypoints", len(range(first, stop, stride))) as tick:
            joints, mask, _ = detect_clip(heads[kind], (f for _, f in iter_frames(video, stride, info=info, start=first,
                                                                                    stop=stop)), fps,
                                          progress=tick,  # BlazePose follows its own landmarks: no search
                                          research_seconds=RESEARCH_SECONDS if isinstance(heads[kind], KeypointHead) else None)
        if not mask[:, 0].any():
            raise AnyActError(f"{video}: the root (hips) was never found by the {kind} head, so no cue can be "
                              f"made: {KEYPOINT_HELP}")
        cue = Cue(joints=joints, mask=mask, fps=fps, size=(info.width, info.height))
        res = {"path": kind, "router_scores": scores}
        given = list(CUE_JOINT_NAMES)
    res["valid_share"] = {n: round(float(v), 3) for n, v in zip(CUE_JOINT_NAMES, cue.mask.mean(0))}
    if first or stop < info.frame_count:
        res["video_frames"] = [int(first), int(stop)]
        res["stretch_seconds"] = [round(first / info.fps, 3), round(stop / info.fps, 3)]
    if not cue.mask[:, 0].any():
        raise AnyActError(f"{video}: the root was never tracked, so no cue can be made: click the root "
                          f"(hips) on a keyframe")
    res["report"] = cue_report(cue, given, first, stride, info.fps)
    check_sparse(res["report"], video, allow_sparse, cue, res)
    return cue, res
