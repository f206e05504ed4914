"""Path A of the Versatile Feature Extractor: user-clicked keypoints tracked through the video.

Works for any character (a dog, a bird, a toy): nothing here knows what a body looks like; the
user says where the 10 cue joints are on one or more keyframes (:mod:`anyact_runtime.keypoints`)
and every point is followed by pyramidal Lucas-Kanade optical flow (``cv2.calcOpticalFlowPyrLK``).

Algorithm (:func:`track_keypoints`)
-----------------------------------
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
  re-anchors it.
* **Several keyframes**: every keyframe starts a forward track (to the joint's next keyframe or
  the end) and a backward track (to the joint's previous keyframe or the start). Between two
  keyframes ``a < b`` of a joint, where both tracks are valid they are blended with weights by
  temporal distance, ``(b - t) / (b - a)`` for the forward and ``(t - a) / (b - a)`` for the
  backward track; if they disagree by more than ``disagreement`` px the track from the nearer
  keyframe is used alone. Only one valid: that one. Neither: masked. On a keyframe the user's
  point is output as given.

Memory: the forward pass streams the video (two grey frames held). The backward pass needs the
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

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import cv2
import numpy as np

from .cue import Cue
from .errors import AnyActError
from .keypoints import Keyframe, keyframes_to_dict, load_keypoints
from .skeleton import CUE_JOINT_NAMES
from .video import MAX_SECONDS, VideoInfo, check_stride, iter_frames, probe

__all__ = ["TrackerParams", "TrackStats", "TrackingError", "track_keypoints"]

_NJ = len(CUE_JOINT_NAMES)
_ANGLES = tuple(range(0, 360, 15))


class TrackingError(AnyActError):
    """Tracking could not produce a cue (e.g. every point was lost before any output frame)."""


@dataclass(frozen=True)
class TrackerParams:
    """Settings of :func:`track_keypoints`; distances in pixels at tracking resolution."""

    win_size: int = 21            # LK window of the plain hypothesis
    max_level: int = 3            # its pyramid levels: 0..max_level
    pred_win: int = 15            # LK window of the predicted (constant velocity) hypothesis
    pred_level: int = 0           # its pyramid levels: 0..pred_level
    fb_threshold: float = 1.0     # forward-backward error above which a point is lost
    min_eig_threshold: float = 1e-3   # LK's texture test (status 0 below)
    max_iterations: int = 30
    epsilon: float = 0.01
    border: float = 2.0           # a point closer than this to the image edge is lost
    max_short_side: int | None = 480  # downscale frames whose shorter side is larger (None: never)
    ncc_patch: int = 15           # side of the appearance patch (odd)
    ncc_search: int = 2           # the appearance test searches shifts of up to this many px
    ncc_threshold: float | None = 0.5   # lost below this best NCC with the keyframe (None: no test)
    ncc_drop: float | None = 0.2  # lost if NCC falls this far below its running average in one step
    disagreement: float = 8.0     # forward/backward tracks farther apart: the nearer keyframe wins
    buffer_mb: float = 256.0      # RAM for the backward pass' frames; beyond it a temp file

    def __post_init__(self) -> None:
        for name in ("win_size", "pred_win", "ncc_patch"):
            v = getattr(self, name)
            if v < 5 or v % 2 == 0:
                raise ValueError(f"{name} must be an odd int >= 5, got {v}")
        if not (0 <= self.pred_level <= self.max_level <= 8):
            raise ValueError(f"need 0 <= pred_level <= max_level <= 8, got {self.pred_level}, {self.max_level}")
        if self.max_short_side is not None and self.max_short_side < 32:
            raise ValueError(f"max_short_side must be >= 32 or None, got {self.max_short_side}")
        if not (self.fb_threshold > 0 and self.border >= 0 and self.disagreement > 0
                and self.buffer_mb >= 0 and self.ncc_search >= 0):
            raise ValueError("fb_threshold and disagreement must be > 0; border, buffer_mb, ncc_search >= 0")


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

    @property
    def mean_valid_share(self) -> float:
        """Mean of ``valid_share`` over the given joints."""
        return float(np.mean([self.valid_share[n] for n in self.given])) if self.given else 0.0


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------

class _FrameBuffer:
    """Grey frames for the backward pass: RAM up to ``limit_bytes``, else a temp memmap."""

    def __init__(self, count: int, shape: tuple[int, int], limit_bytes: float):
        self.kind, self.data, self._tmp = "none", None, None
        if count <= 0:
            return
        if count * shape[0] * shape[1] <= limit_bytes:
            self.data, self.kind = np.empty((count,) + shape, np.uint8), "memory"
        else:
            self._tmp = tempfile.TemporaryDirectory(prefix="anyact_track_")
            self.data = np.memmap(Path(self._tmp.name) / "frames.u8", dtype=np.uint8, mode="w+",
                                  shape=(count,) + shape)
            self.kind = "disk"

    def close(self) -> None:
        if isinstance(self.data, np.memmap):
            self.data._mmap.close()  # release the file before deleting it
        self.data = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def _unit_rows(x: np.ndarray) -> np.ndarray:
    """Rows of ``x`` made zero-mean and unit-norm; flat rows become 0 (they correlate with
    nothing)."""
    x = x.astype(np.float32)
    x = x - x.mean(axis=1, keepdims=True)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return np.where(n > 1e-3 * np.sqrt(x.shape[1]), x / np.maximum(n, 1e-12), 0.0)


class _State:
    """The tracks of one pass: positions (tracking px, OpenCV convention), velocities (px per
    frame), alive flags, keyframe appearance templates and the running appearance score."""

    def __init__(self):
        self.pts = np.zeros((_NJ, 2))
        self.vel = np.zeros((_NJ, 2))
        self.alive = np.zeros(_NJ, bool)
        self.templates: list = [None] * _NJ
        self.score = np.ones(_NJ)


class _LK:
    """One tracking step: two LK hypotheses, then the forward-backward, border and appearance
    tests (see the module docstring)."""

    def __init__(self, p: TrackerParams, shape: tuple[int, int]):
        self.p = p
        self.h, self.w = shape
        self.criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, p.max_iterations, p.epsilon)

    # ---- patches and appearance ---------------------------------------------------------------
    def patch(self, gray: np.ndarray, pt: np.ndarray, size: int | None = None) -> np.ndarray:
        s = self.p.ncc_patch if size is None else size
        return cv2.getRectSubPix(gray, (s, s), (float(pt[0]), float(pt[1]))).astype(np.float32)

    def template(self, gray: np.ndarray, pt: np.ndarray) -> np.ndarray | None:
        """The keyframe appearance of a point: its patch rotated in 15 degree steps, rows
        zero-mean and unit-norm, ``(24, ncc_patch**2)``; None if the patch is flat (then the
        appearance test is skipped for this point)."""
        s = self.p.ncc_patch
        big = self.patch(gray, pt, 2 * s + 1)
        lo = s - (s - 1) // 2
        rows = []
        for angle in _ANGLES:
            m = cv2.getRotationMatrix2D((float(s), float(s)), float(angle), 1.0)
            rot = cv2.warpAffine(big, m, big.shape[::-1], flags=cv2.INTER_LINEAR)
            rows.append(rot[lo:lo + s, lo:lo + s].reshape(-1))
        t = _unit_rows(np.stack(rows))
        return t if np.abs(t).sum() > 0 else None

    def appearance(self, gray: np.ndarray, pt: np.ndarray, template: np.ndarray | None) -> float:
        """Best normalised cross-correlation of the patch at ``pt`` with the keyframe patch over
        its rotations and shifts of up to ``ncc_search`` px (1 if the keyframe patch was flat)."""
        if template is None:
            return 1.0
        s, m = self.p.ncc_patch, self.p.ncc_search
        region = self.patch(gray, pt, s + 2 * m)
        win = np.lib.stride_tricks.sliding_window_view(region, (s, s)).reshape(-1, s * s)
        return float((template @ _unit_rows(win).T).max())

    def anchor(self, state: _State, j: int, gray: np.ndarray, pt: np.ndarray) -> None:
        if not state.alive[j]:
            state.vel[j] = 0.0  # a re-anchored live track keeps its velocity estimate
        state.pts[j] = pt
        state.alive[j] = True
        state.templates[j] = self.template(gray, pt) if self.p.ncc_threshold is not None else None
        state.score[j] = 1.0

    # ---- LK --------------------------------------------------------------------------------
    def _lk(self, img0, img1, p0: np.ndarray, guess: np.ndarray | None, level: int, win: int):
        flags = cv2.OPTFLOW_USE_INITIAL_FLOW if guess is not None else 0
        nxt = guess.astype(np.float32).reshape(-1, 1, 2).copy() if guess is not None else None
        p1, st, _ = cv2.calcOpticalFlowPyrLK(
            img0, img1, p0.astype(np.float32).reshape(-1, 1, 2), nxt, winSize=(win, win),
            maxLevel=level, criteria=self.criteria, flags=flags,
            minEigThreshold=self.p.min_eig_threshold)
        return p1.reshape(-1, 2).astype(np.float64), st.ravel() == 1

    def _residual(self, img0, img1, p0: np.ndarray, p1: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """Mean absolute grey difference of the patches at ``p0`` and ``p1`` (inf where not ok)."""
        out = np.full(len(p0), np.inf)
        for k in np.flatnonzero(ok):
            out[k] = float(np.abs(self.patch(img0, p0[k]) - self.patch(img1, p1[k])).mean())
        return out

    def inside(self, pts: np.ndarray) -> np.ndarray:
        b = self.p.border
        x, y = pts[:, 0], pts[:, 1]
        # OpenCV pixel centres are integers: the image spans [-0.5, w - 0.5] x [-0.5, h - 0.5]
        return (np.isfinite(pts).all(1) & (x >= b - 0.5) & (y >= b - 0.5)
                & (x <= self.w - 0.5 - b) & (y <= self.h - 0.5 - b))

    def step(self, img0: np.ndarray, img1: np.ndarray, state: _State, gap: float) -> np.ndarray:
        """Move the live points of ``state`` from image 0 to image 1 (``gap`` frames later);
        returns the mask of the points lost in this step."""
        p = self.p
        lost = np.zeros(_NJ, bool)
        idx = np.flatnonzero(state.alive)
        if idx.size == 0:
            return lost
        p0 = state.pts[idx]
        shift = state.vel[idx] * gap
        # (a) plain pyramidal LK
        p1, ok = self._lk(img0, img1, p0, None, p.max_level, p.win_size)
        res = self._residual(img0, img1, p0, p1, ok)
        # (b) from the constant-velocity prediction, fine levels only
        moving = np.flatnonzero(np.linalg.norm(shift, axis=1) > 0.25)
        if moving.size:
            pb, okb = self._lk(img0, img1, p0[moving], p0[moving] + shift[moving], p.pred_level, p.pred_win)
            resb = self._residual(img0, img1, p0[moving], pb, okb)
            better = resb < res[moving]
            p1[moving[better]] = pb[better]
            ok[moving[better]] = True
        # forward-backward: back from the new position, both ways (plain; fine levels from
        # new - shift); the point must come back to within fb_threshold of where it was
        back, okr = self._lk(img1, img0, p1, None, p.max_level, p.win_size)
        fb = np.where(okr, np.linalg.norm(back - p0, axis=1), np.inf)
        if moving.size:
            back, okr = self._lk(img1, img0, p1[moving], p1[moving] - shift[moving], p.pred_level, p.pred_win)
            fb[moving] = np.minimum(fb[moving], np.where(okr, np.linalg.norm(back - p0[moving], axis=1), np.inf))
        ok &= np.isfinite(fb) & (fb <= p.fb_threshold) & self.inside(p1)
        # appearance against the keyframe
        if p.ncc_threshold is not None:
            for k in np.flatnonzero(ok):
                j = idx[k]
                a = self.appearance(img1, p1[k], state.templates[j])
                if a < p.ncc_threshold or (p.ncc_drop is not None and a < state.score[j] - p.ncc_drop):
                    ok[k] = False
                else:
                    state.score[j] = 0.7 * state.score[j] + 0.3 * a
        good, bad = idx[ok], idx[~ok]
        state.vel[good] = (p1[ok] - p0[ok]) / gap
        state.pts[good] = p1[ok]
        state.alive[bad] = False
        state.vel[bad] = 0.0
        lost[bad] = True
        return lost


def _prepare(frame: np.ndarray, tsize: tuple[int, int]) -> np.ndarray:
    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    if (gray.shape[1], gray.shape[0]) != tsize:
        gray = cv2.resize(gray, tsize, interpolation=cv2.INTER_AREA)
    return gray


def _as_keyframes(keyframes, info: VideoInfo) -> list[Keyframe]:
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
                    return_stats: bool = False, progress=None) -> Cue | tuple[Cue, TrackStats]:
    """Track user keypoints through a video; returns the sparse 2D :class:`Cue`.

    ``keyframes``: a keypoint JSON path, a keypoint dict, or ``list[Keyframe]`` (validated
    against the video either way, see :func:`~anyact_runtime.keypoints.load_keypoints`).
    ``stride``: output every ``stride``-th frame: cue frame ``i`` is video frame ``i * stride``
    and the cue's ``fps`` is the video's fps / ``stride``. ``params``: :class:`TrackerParams`.
    ``max_seconds``: the video duration limit (:func:`~anyact_runtime.video.probe`).
    The cue is in original pixels, ``size`` = the video's ``(width, height)``, masked where a
    point is not tracked. With ``return_stats``, returns ``(cue, TrackStats)``. ``progress``: a
    :class:`~anyact_runtime.progress.Progress` (one bar over both passes).

    Raises :class:`~anyact_runtime.video.VideoError` (bad video or stride),
    :class:`~anyact_runtime.keypoints.KeypointError` (bad keypoints) or :class:`TrackingError`.
    """
    t_start = time.perf_counter()
    check_stride(stride)
    info = probe(video_path, max_seconds=max_seconds)
    stride = check_stride(stride, info.frame_count)
    kfs = _as_keyframes(keyframes, info)
    p = params
    w, h = info.width, info.height
    scale = 1.0
    if p.max_short_side is not None and min(w, h) > p.max_short_side:
        scale = p.max_short_side / min(w, h)
    tsize = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
    sx, sy = tsize[0] / w, tsize[1] / h
    lk = _LK(p, (tsize[1], tsize[0]))

    kf_frames = [k.frame for k in kfs]
    frames = sorted(set(range(0, info.frame_count, stride)) | set(kf_frames))
    pos_of = {f: i for i, f in enumerate(frames)}
    kf_at = {k.frame: k for k in kfs}
    last_bwd = max((f for f in kf_frames if f > frames[0]), default=None)
    n_buf = pos_of[last_bwd] + 1 if last_bwd is not None else 0

    def anchor(state: _State, pos: int, gray: np.ndarray) -> None:
        kf = kf_at.get(frames[pos])
        if kf is not None:
            for name, (x, y) in kf.points.items():
                lk.anchor(state, CUE_JOINT_NAMES.index(name), gray, np.array([x * sx - 0.5, y * sy - 0.5]))

    m = len(frames)
    tracks = {d: (np.full((m, _NJ, 2), np.nan), np.zeros((m, _NJ), bool)) for d in ("fwd", "bwd")}
    lost_count = np.zeros(_NJ, np.int64)
    steps = 0
    buf = _FrameBuffer(n_buf, (tsize[1], tsize[0]), p.buffer_mb * 2 ** 20)
    from .progress import QUIET
    bar = (progress or QUIET).stage("tracking", m + n_buf)
    tick = bar.__enter__()
    try:
        # ---- forward pass: stream the video once ---------------------------------------------
        state, prev, read = _State(), None, 0
        xy, valid = tracks["fwd"]
        for pos, (_, frame) in enumerate(iter_frames(video_path, frames=frames, info=info)):
            gray = _prepare(frame, tsize)
            if prev is not None:
                lost_count += lk.step(prev, gray, state, frames[pos] - frames[pos - 1])
                steps += 1
            anchor(state, pos, gray)
            xy[pos], valid[pos] = state.pts, state.alive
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
            tracks = {d: (a[:m], b[:m]) for d, (a, b) in tracks.items()}

        # ---- backward pass: from the last keyframe down to the first frame, from the buffer ---
        state, prev = _State(), None
        xy, valid = tracks["bwd"]
        for pos in range(n_buf - 1, -1, -1):
            gray = np.asarray(buf.data[pos])
            if prev is not None:
                lost_count += lk.step(prev, gray, state, frames[pos + 1] - frames[pos])
                steps += 1
            anchor(state, pos, gray)
            xy[pos], valid[pos] = state.pts, state.alive
            prev = gray
            tick()
        buffer_kind = buf.kind
    finally:
        bar.__exit__(None, None, None)
        buf.close()

    joints, mask = _combine(frames, kfs, tracks, p.disagreement, sx, sy)
    grid = np.array([f % stride == 0 for f in frames])
    joints, mask = joints[grid], mask[grid]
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
        buffer=buffer_kind, keyframes=len(kfs))
    return cue, stats


def _combine(frames: list[int], kfs: list[Keyframe], tracks: dict, disagreement: float,
             sx: float, sy: float) -> tuple[np.ndarray, np.ndarray]:
    """Blend the forward and backward tracks (module docstring); returns original-pixel joints
    ``(M, 10, 2)`` and the mask ``(M, 10)`` over ``frames``."""
    fwd, fwd_ok = tracks["fwd"]
    bwd, bwd_ok = tracks["bwd"]
    t = np.asarray(frames, dtype=np.float64)[:, None]
    m = len(frames)
    prev_a = np.full((m, _NJ), -np.inf)   # frame of the joint's keyframe at or before t
    next_b = np.full((m, _NJ), np.inf)    # ... at or after t
    exact = np.zeros((m, _NJ), bool)
    exact_xy = np.zeros((m, _NJ, 2))
    pos_of = {f: i for i, f in enumerate(frames)}
    for kf in kfs:
        for name, xy in kf.points.items():
            j = CUE_JOINT_NAMES.index(name)
            after, before = t[:, 0] >= kf.frame, t[:, 0] <= kf.frame
            prev_a[after, j] = np.maximum(prev_a[after, j], kf.frame)
            next_b[before, j] = np.minimum(next_b[before, j], kf.frame)
            exact[pos_of[kf.frame], j] = True
            exact_xy[pos_of[kf.frame], j] = xy
    f, b = np.nan_to_num(fwd), np.nan_to_num(bwd)
    both = fwd_ok & bwd_ok
    span = np.where(both, next_b - prev_a, 1.0)
    w_fwd = np.where(both, (next_b - t) / np.where(span > 0, span, 1.0), 1.0)[..., None]
    value = np.where(both[..., None], w_fwd * f + (1.0 - w_fwd) * b, np.where(fwd_ok[..., None], f, b))
    apart = both & (np.linalg.norm(f - b, axis=-1) > disagreement)
    nearer_fwd = (t - prev_a) <= (next_b - t)
    value = np.where((apart & nearer_fwd)[..., None], f, value)
    value = np.where((apart & ~nearer_fwd)[..., None], b, value)
    out = np.stack([(value[..., 0] + 0.5) / sx, (value[..., 1] + 0.5) / sy], axis=-1)
    out = np.where(exact[..., None], exact_xy, out)
    return out, fwd_ok | bwd_ok | exact
