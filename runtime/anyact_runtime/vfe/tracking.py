"""Path A of the Versatile Feature Extractor: user-clicked keypoints tracked through the video.

Works for any character (a dog, a bird, a toy): nothing here knows what a body looks like; the
user says where the 10 cue joints are on one or more keyframes (:mod:`anyact_runtime.keypoints`)
and every point is followed by pyramidal Lucas-Kanade optical flow (``cv2.calcOpticalFlowPyrLK``).

The patch tracker (``TrackerParams.method = "patch"``, the default since issue 11)
--------------------------------------------------------------------------------
Per clicked point, every step:

* **Median flow**: a ``patch_grid`` x ``patch_grid`` grid of features around the point (half
  side ``radius``: a share of the character's size from the keyframe, bigger on root and head
  than on limbs), re-seeded on the point every step, is tracked by pyramidal LK forward and
  backward, both from the old positions and from the constant-velocity prediction; features
  whose forward-backward error exceeds ``feature_fb`` are dropped, the better half (by that
  error) gives a centre-weighted median displacement; the point's own track is a second
  candidate; the candidate whose 15 px patch matches the old one best wins.
* **Dense fallback**: with fewer than ``min_good`` good features (no texture) the point moves
  with the median DIS dense flow (OpenCV, ``PRESET_FAST``) around it, if that flow is
  forward-backward consistent (``dense_fb``); such steps get a lower confidence. Where a step
  needed the dense flows, the next step starts them in a worker thread before its LK calls
  (same flows, computed while LK runs: on the walkway dog, DIS was half the tracking time).
* **Motion model**: a step faster than ``max_speed`` of the short side per frame or more than
  ``gate_factor * radius`` off the constant-velocity prediction is rejected; a point at (or
  heading out of) the image edge is lost.
* **Appearance**: the best NCC with the keyframe patch (all rotations, +-2 px) or a recent patch
  (refreshed every ``refresh`` confident steps while the keyframe patch still matches
  ``refresh_min``): below ``patch_ncc`` or a sudden drop of ``patch_drop`` the joint is masked
  in that frame ("weak") and lost after ``patience`` weak frames in a row.
* **Lost and recovered**: a lost point coasts with the other joints by its offsets to them, if
  seen at most ``offset_age`` frames ago (a body changes shape: older offsets put the walkway dog's
  head onto its hip), else with the median motion of the tracked points (or the dense flow; a
  weak point is moved by the same fresh offsets), and is searched for every frame (keyframe
  patch, every rotation, ``cv2.matchTemplate`` around the coasting position); where it matches ``reacquire`` it is
  re-acquired (confirmed by the next ``patience`` steps before it counts again). A point that
  left the frame is searched for once its coasting position is back inside.
* **Confidence** per joint and frame (``TrackStats.confidence``): feature share x appearance,
  blended like the positions; joints below ``min_confidence`` are masked.
* **Gaps between close keyframes** (``gap_fill_seconds``, 1 s; session 11): a joint still masked
  between two of its keyframes at most that far apart is placed on the straight line, in time,
  between where it was last and next seen (a tracked frame or the click), with confidence
  ``min_confidence`` (``TrackStats.interpolated`` marks them). Both ends are known, so this
  interpolates and never extrapolates; with 1-s keyframes on the reference clips it lifts the squats
  from 0.862 to 0.992 PCK (masked elbows and wrists) and the cockatoo from 0.833 to 0.917.
* **Root fallback** (``root_fallback``): where the root is masked but other joints are tracked,
  it is estimated from them (each joint's offset to the root at the nearest frame where both
  were tracked; ``TrackStats.root_estimated``), so the cue's normalisation, which blanks every
  frame without a root, keeps frames whose head and limbs are tracked.

Measured before/after in ``results/tracking.md`` (``python -m anyact_export.eval_tracking``).
Speed: one step's work is four batched LK calls over every live point's grid (plain and predicted
hypothesis, forward and backward; the backward one only for features that went forward), the
medians, candidate residuals and appearance scores as array operations over all points; the
LK calls are most of the time. OpenCV's Python binding takes images, not prebuilt pyramids, so
each call builds its own. The tracker is sensitive to tiny numerical changes on real footage
(changing LK's epsilon from 0.01 to 0.0099 moves the carpet dog's frame-0 PCK from 0.46 to
0.36), so speed work here keeps the outputs bit-identical.
Honestly: on real low-contrast footage (a tan dog on a grey carpet) the patch tracker keeps
most joints *valid*, but points can slide onto the carpet or the other leg (errors of tens of
pixels against by-eye keyframes); more keyframes shorten how far that goes.

The single-pixel tracker (``method = "point"``, issue 5)
-------------------------------------------------------
* **Frames**: the output grid ``0, stride, 2 * stride, ...`` plus every keyframe's frame (a
  keyframe off the grid is tracked to its neighbours; it is not an output frame). Each frame is
  converted to grey and, if its shorter side exceeds ``max_short_side`` (480), downscaled with
  ``INTER_AREA``: tracking runs at <= 480p and coordinates are mapped back exactly (continuous
  pixel convention of :class:`~anyact_runtime.cue.Cue`).
* **One step** ``t -> t'`` per point, two hypotheses: (a) plain pyramidal LK (window 21, pyramid
  levels 0..3) from the old position, which copes with sudden motion; (b) LK from the
  constant-velocity prediction on the finest level only (window 15): a thin limb moving fast in
  front of a textured background is dragged to the background's zero motion by the coarse
  levels, where the limb is blurred away, even when started at the right answer. The hypothesis
  whose patch matches the old one best (mean absolute difference) wins.
* **Lost** (checked every step): LK failure (status 0, including too little texture:
  ``min_eig_threshold``); **forward-backward** error above ``fb_threshold`` px (the point is
  tracked back to ``t``, both ways, and must return to within ``fb_threshold``, 1 px); within
  ``border`` px of the image edge (**points that leave the frame**); **appearance**: the best
  normalised cross-correlation of the 15 px patch with the keyframe's patch (searched over
  rotations in 15 degree steps and shifts of +-2 px, so limbs may turn) below
  ``ncc_threshold``, or a sudden drop of more than ``ncc_drop`` below its running average
  (catches a point being covered, which LK would happily follow onto the occluder).
  A lost point is **never fabricated**: it stays masked until a keyframe that gives this joint
  re-anchors it (or, between two keyframes at most ``gap_fill_seconds`` apart, it is interpolated
  as above).
* **Several keyframes**: every keyframe starts a forward track (to the joint's next keyframe or
  the end) and a backward track (to the joint's previous keyframe or the start). Between two
  keyframes ``a < b`` of a joint, where both tracks are valid they are blended with weights by
  temporal distance, ``(b - t) / (b - a)`` for the forward and ``(t - a) / (b - a)`` for the
  backward track; if they disagree by more than ``disagreement`` px one of them is used alone:
  with ``agreement_switch`` (issue 11) the forward track is used before the frame where
  the two agree best and the backward one after it (a track that went wrong stays wrong, so where
  both still agree is the last frame the forward track is known good and the first the backward
  one is; that frame can be a keyframe: where the other pass arrived there before it was
  re-anchored), provided they meet (within ``disagreement``) somewhere; tracks that never meet
  use the track from the nearer keyframe, except with ``drift_correction``: where, once each one's
  linear drift is taken out (so it ends on both clicks), they agree within the joint's feature patch,
  their continuous blend (``track_blend``; on the cockatoo both tracks slide ~100 px over 1 s,
  apart by the same ~120 px throughout, and halfway switching jumped by all of it). The patch
  tracker: where the chosen one is below ``min_confidence`` and the other is not, the other. Only
  one valid: that one. Neither: masked. On a keyframe the user's point is output as given.
  Confidence: the blend of the two, at least ``0.6 * (1 - distance / disagreement)`` where they
  agree (two tracks from two keyframes that meet are evidence of their own: on the reference clips
  every such joint was within PCK@0.1).

Memory: the forward pass streams the video (two grey frames held, plus at most 8 decoded ahead:
decoding and grey conversion run in a background thread, overlapping the tracking). The backward pass needs the
frames up to the last keyframe in reverse order: they are kept as grey images at tracking
resolution (0.41 MB a frame at 854x480), in RAM up to ``buffer_mb`` (256 MB: ~650 frames, 21 s
at 30 fps of 480p), beyond that in a temporary memory-mapped file that is deleted afterwards.
With a single keyframe on frame 0 nothing is buffered.

Limits, honestly: LK follows texture, not identity. A point whose surroundings are taken over
gradually by a similar-looking surface (a dog's far leg passing behind its near leg) can be
carried onto the wrong surface before the appearance test notices; more keyframes shorten how
far any error can travel (tracks are blended towards each keyframe).
"""
from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cue.cue import Cue
from ..cue.keypoints import Keyframe, keyframes_to_dict, load_keypoints
from ..errors import AnyActError
from ..motion.skeleton import CUE_JOINT_NAMES
from .coherence import coherence_gate, keyframe_extents
from .patch_tracker import PatchState, PatchTracker, patch_radius
from .point_tracker import PointState, PointTracker
from .root_fallback import root_fallback
from .track_blend import combine_tracks, fill_gaps
from .track_frames import FrameBuffer, prefetch, prepare_gray
from .tracker_params import TrackerParams
from .video import MAX_SECONDS, VideoInfo, check_stride, iter_frames, probe

__all__ = ["TrackStats", "TrackingError", "track_keypoints"]

_NJ = len(CUE_JOINT_NAMES)


class TrackingError(AnyActError):
    """Tracking could not produce a cue (e.g. every point was lost before any output frame)."""



@dataclass
class TrackStats:
    """What happened in :func:`track_keypoints`.

    ``valid_share``: per joint name, the share of output frames where it is valid (0 for joints
    no keyframe gives); ``given``: the joints some keyframe gives; ``lost``: per joint, how many
    times a track of it was lost (both passes); ``num_frames``: output frames; ``steps``: LK
    steps run (both passes); ``seconds``: wall time of the whole call (probe, decoding, both
    passes); ``fps``: output frames per second of wall time; ``scale``: tracking resolution /
    original; ``buffer``: where the backward pass' frames lived (``"none"``, ``"memory"``,
    ``"disk"``); ``keyframes``: how many.
    """

    valid_share: dict[str, float]
    given: tuple[str, ...]
    lost: dict[str, int]
    num_frames: int
    steps: int
    seconds: float
    fps: float
    scale: float
    buffer: str
    keyframes: int
    confidence: np.ndarray | None = None       # (N, 10) per output frame and joint, 0 where masked
    root_estimated: np.ndarray | None = None   # (N,) frames whose root comes from the other joints
    recovered: dict | None = None              # per joint, how often a lost track was re-acquired
    interpolated: np.ndarray | None = None     # (N, 10) entries placed between two keyframes (gap_fill_seconds)
    gated: np.ndarray | None = None            # (N, 10) entries masked by the coherence gate (off the character)
    method: str = "patch"

    @property
    def mean_valid_share(self) -> float:
        """Mean of ``valid_share`` over the given joints."""
        return float(np.mean([self.valid_share[n] for n in self.given])) if self.given else 0.0

def as_keyframes(keyframes, info: VideoInfo) -> list[Keyframe]:
    """Keypoints (a file path, a dict, or Keyframes) as validated keyframes of this video."""
    if isinstance(keyframes, (str, Path, Mapping)):
        return load_keypoints(keyframes, info)
    if isinstance(keyframes, Keyframe):
        keyframes = [keyframes]
    if not isinstance(keyframes, Sequence) or not all(isinstance(k, Keyframe) for k in keyframes):
        raise TypeError("keyframes must be a keypoint file path, a keypoint dict, or a list of Keyframe")
    return load_keypoints(keyframes_to_dict(list(keyframes)), info)  # re-validated against the video


# ----------------------------------------------------------------------------------------------
# the tracker
# ----------------------------------------------------------------------------------------------

def track_keypoints(video_path: str | Path, keyframes, stride: int = 1, *,
                    params: TrackerParams = TrackerParams(), max_seconds: float | None = MAX_SECONDS,
                    return_stats: bool = False, progress=None, start_frame: int = 0,
                    end_frame: int | None = None) -> Cue | tuple[Cue, TrackStats]:
    """Track user keypoints through a video; returns the sparse 2D :class:`Cue`.

    ``keyframes``: a keypoint JSON path, a keypoint dict, or ``list[Keyframe]`` (validated
    against the video either way, see :func:`~anyact_runtime.keypoints.load_keypoints`).
    ``stride``: output every ``stride``-th frame: cue frame ``i`` is video frame ``i * stride``
    and the cue's ``fps`` is the video's fps / ``stride``. ``params``: :class:`TrackerParams`.
    ``max_seconds``: the video duration limit (:func:`~anyact_runtime.video.probe`).
    The cue is in original pixels, ``size`` = the video's ``(width, height)``, masked where a
    point is not tracked. With ``return_stats``, returns ``(cue, TrackStats)``. ``progress``: a
    :class:`~anyact_runtime.progress.Progress` (one bar over both passes).
    ``start_frame`` / ``end_frame``: track only the video frames ``[start_frame, end_frame)``
    (cue frame ``i`` is then video frame ``start_frame + i * stride``); keyframes outside are
    not used (a :class:`TrackingError` if none is left).

    Raises :class:`~anyact_runtime.video.VideoError` (bad video or stride),
    :class:`~anyact_runtime.keypoints.KeypointError` (bad keypoints) or :class:`TrackingError`.
    """
    t_start = time.perf_counter()
    check_stride(stride)
    info = probe(video_path, max_seconds=max_seconds)
    stride = check_stride(stride, info.frame_count)
    kfs = as_keyframes(keyframes, info)
    stop_frame = info.frame_count if end_frame is None else int(end_frame)
    if not 0 <= int(start_frame) < stop_frame <= info.frame_count:
        raise TrackingError(f"{video_path}: frames [{start_frame}, {stop_frame}) are not a stretch of the video's "
                            f"{info.frame_count} frames")
    start_frame = int(start_frame)
    if start_frame or stop_frame < info.frame_count:
        inside = [k for k in kfs if start_frame <= k.frame < stop_frame]
        if not inside:
            raise TrackingError(f"{video_path}: no keyframe lies in the chosen stretch (video frames {start_frame}-"
                                f"{stop_frame - 1}; keyframes at " + ", ".join(str(k.frame) for k in kfs)
                                + "): click the joints on a frame inside it")
        kfs = inside
    p = params
    w, h = info.width, info.height
    scale = 1.0
    if p.max_short_side is not None and min(w, h) > p.max_short_side:
        scale = p.max_short_side / min(w, h)
    tsize = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
    sx, sy = tsize[0] / w, tsize[1] / h
    patch = p.method == "patch"
    lk = (PatchTracker if patch else PointTracker)(p, (tsize[1], tsize[0]))
    radius = patch_radius(kfs, sx, sy, tsize, p)

    def new_state():
        return PatchState(radius) if patch else PointState()

    kf_frames = [k.frame for k in kfs]
    frames = sorted(set(range(start_frame, stop_frame, stride)) | set(kf_frames))
    pos_of = {f: i for i, f in enumerate(frames)}
    kf_at = {k.frame: k for k in kfs}
    last_bwd = max((f for f in kf_frames if f > frames[0]), default=None)
    n_buf = pos_of[last_bwd] + 1 if last_bwd is not None else 0

    def anchor(state: PointState, pos: int, gray: np.ndarray) -> None:
        kf = kf_at.get(frames[pos])
        if kf is not None:
            for name, (x, y) in kf.points.items():
                lk.anchor(state, CUE_JOINT_NAMES.index(name), gray, np.array([x * sx - 0.5, y * sy - 0.5]))

    m = len(frames)
    tracks = {d: (np.full((m, _NJ, 2), np.nan), np.zeros((m, _NJ), bool), np.zeros((m, _NJ)))
              for d in ("fwd", "bwd")}
    # where each pass arrived on a keyframe before it was re-anchored there (the other keyframe's check)
    arrive = {d: (np.full((m, _NJ, 2), np.nan), np.zeros((m, _NJ), bool)) for d in ("fwd", "bwd")}

    def arrival(d: str, state, pos: int) -> None:
        if frames[pos] in kf_at:
            ok = state.alive & (state.conf >= p.min_confidence) if patch else state.alive
            arrive[d][0][pos], arrive[d][1][pos] = state.pts, ok
    lost_count = np.zeros(_NJ, np.int64)
    steps = 0
    buf = FrameBuffer(n_buf, (tsize[1], tsize[0]), p.buffer_mb * 2 ** 20)
    from ..progress import QUIET
    bar = (progress or QUIET).stage("tracking", m + n_buf)
    tick = bar.__enter__()
    try:
        # ---- forward pass: stream the video once ---------------------------------------------
        state, prev, read = new_state(), None, 0
        xy, valid, cf = tracks["fwd"]
        from contextlib import closing  # the decoding thread stops when the pass ends, even on an error
        with closing(prefetch(iter_frames(video_path, frames=frames, info=info),
                               lambda item: prepare_gray(item[1], tsize))) as decoded:
            for pos, gray in enumerate(decoded):
                if prev is not None:
                    lost_count += lk.step(prev, gray, state, frames[pos] - frames[pos - 1])
                    steps += 1
                    arrival("fwd", state, pos)
                anchor(state, pos, gray)
                xy[pos], valid[pos] = state.pts, state.alive
                cf[pos] = state.conf if patch else state.alive
                if pos < n_buf:
                    buf.data[pos] = gray
                prev, read = gray, pos + 1
                tick()
        if read < m:  # the container over-reported its frame count: the video ended early
            missing = [f for f in kf_frames if f >= frames[read]]
            if missing:
                raise TrackingError(f"{video_path}: keyframe frame {missing[0]} could not be read "
                                    f"(the video ends after frame {frames[read - 1]})")
            frames, m = frames[:read], read
            tracks = {d: (a[:m], b[:m], c[:m]) for d, (a, b, c) in tracks.items()}
            arrive = {d: (a[:m], b[:m]) for d, (a, b) in arrive.items()}

        # ---- backward pass: from the last keyframe down to the first frame, from the buffer ---
        recovered = state.recovered.copy() if patch else np.zeros(_NJ, np.int64)
        state, prev = new_state(), None
        xy, valid, cf = tracks["bwd"]
        for pos in range(n_buf - 1, -1, -1):
            gray = np.asarray(buf.data[pos])
            if prev is not None:
                lost_count += lk.step(prev, gray, state, frames[pos + 1] - frames[pos])
                steps += 1
                arrival("bwd", state, pos)
            anchor(state, pos, gray)
            xy[pos], valid[pos] = state.pts, state.alive
            cf[pos] = state.conf if patch else state.alive
            prev = gray
            tick()
        buffer_kind = buf.kind
        if patch:
            recovered += state.recovered
    finally:
        bar.__exit__(None, None, None)
        buf.close()
        getattr(lk, "close", lambda: None)()

    joints, mask, conf = combine_tracks(frames, kfs, tracks, p.disagreement, sx, sy, return_conf=True,
                                  arrive=arrive if p.agreement_switch or p.drift_correction else None,
                                  min_conf=p.min_confidence if patch else None, switch=p.agreement_switch,
                                  drift=p.drift_correction, radius=radius if patch else None)
    if patch:
        mask &= conf >= p.min_confidence
    gated = np.zeros(mask.shape, bool)
    if p.coherence_gate is not None:
        clicked = np.zeros(mask.shape, bool)
        for k in kfs:
            clicked[pos_of[k.frame]] = k.arrays()[1]
        mask, gated = coherence_gate(joints, mask, conf, keyframe_extents(frames, kfs), p.coherence_gate, clicked)
    filled = np.zeros(mask.shape, bool)
    if p.gap_fill_seconds is not None:
        joints, mask, conf, filled = fill_gaps(frames, kfs, joints, mask, conf, round(p.gap_fill_seconds * info.fps),
                                               p.min_confidence)
    grid = np.array([(f - start_frame) % stride == 0 for f in frames])
    joints, mask, conf, filled, gated = joints[grid], mask[grid], conf[grid], filled[grid], gated[grid]
    est = np.zeros(len(joints), bool)
    if patch and p.root_fallback:
        joints, mask, conf, est = root_fallback(joints, mask, conf, info.fps / stride)
    conf = np.where(mask, conf, 0.0)
    if not mask.any():
        raise TrackingError(f"{video_path}: every keypoint was lost before reaching an output frame "
                            f"(stride {stride}); put a keyframe on a frame that is a multiple of "
                            f"the stride, or use stride=1")
    cue = Cue(joints=np.where(mask[..., None], joints, 0.0).astype(np.float32), mask=mask,
              fps=info.fps / stride, size=(w, h))
    if not return_stats:
        return cue
    seconds = time.perf_counter() - t_start
    stats = TrackStats(
        valid_share={nm: float(cue.mask[:, j].mean()) for j, nm in enumerate(CUE_JOINT_NAMES)},
        given=tuple(nm for nm in CUE_JOINT_NAMES if any(nm in k.points for k in kfs)),
        lost={nm: int(lost_count[j]) for j, nm in enumerate(CUE_JOINT_NAMES)},
        num_frames=cue.num_frames, steps=steps, seconds=seconds,
        fps=cue.num_frames / seconds if seconds > 0 else float("inf"), scale=float(sx),
        buffer=buffer_kind, keyframes=len(kfs), confidence=conf.astype(np.float32), root_estimated=est,
        recovered={nm: int(recovered[j]) for j, nm in enumerate(CUE_JOINT_NAMES)}, method=p.method,
        interpolated=filled, gated=gated & ~mask)
    return cue, stats
