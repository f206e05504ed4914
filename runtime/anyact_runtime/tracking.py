"""Path A of the Versatile Feature Extractor: user-clicked keypoints tracked through the video.

Works for any character (a dog, a bird, a toy): nothing here knows what a body looks like; the
user says where the 10 cue joints are on one or more keyframes (:mod:`anyact_runtime.keypoints`)
and every point is followed by pyramidal Lucas-Kanade optical flow.

Algorithm (:func:`track_keypoints`)
-----------------------------------
* Frames: the output grid ``0, stride, 2 * stride, ...`` plus every keyframe's frame (a keyframe
  off the grid is tracked to its neighbours and is not an output frame). Each frame is converted
  to grey and, if its shorter side exceeds ``max_short_side`` (480), downscaled with
  ``INTER_AREA`` (tracking at <= 480p; coordinates are scaled back exactly, in the continuous
  pixel convention of :class:`~anyact_runtime.cue.Cue`). One image pyramid per frame
  (``cv2.buildOpticalFlowPyramid``) serves all LK calls on that frame.
* Per step ``t -> t'`` (``cv2.calcOpticalFlowPyrLK``, window 21, pyramid levels 0..3): the points
  are tracked to ``t'`` and back to ``t``; a point is **lost** if LK fails (status 0, which
  includes too little texture, ``min_eig_threshold``), if the forward-backward error exceeds
  ``fb_threshold`` px (tracking resolution), if it gets within ``border`` px of the image edge
  (points that leave the frame), or if its appearance no longer matches the keyframe's
  (normalised cross-correlation of a ``ncc_patch`` patch with the patch clicked on the keyframe
  below ``ncc_threshold``: catches a point slowly covered by an occluder, which LK happily
  follows onto the occluder). A lost point is **never** fabricated: it stays masked until a
  keyframe that gives this joint re-anchors it.
* Every keyframe starts a forward track (to the joint's next keyframe or the end) and a backward
  track (to the joint's previous keyframe or the start). Between two keyframes ``a < b`` of a
  joint, where both tracks are valid, they are blended with weights by temporal distance,
  ``(b - t) / (b - a)`` for the forward and ``(t - a) / (b - a)`` for the backward track; if the
  two disagree by more than ``disagreement`` px, the track from the nearer keyframe is used
  alone. Where only one is valid, that one is used; neither: masked.

Memory: the forward pass streams the video (one frame and two pyramids held). The backward pass
needs the frames up to the last keyframe in reverse order: they are kept as grey images at
tracking resolution (~0.4 MB a frame at 854x480), in RAM up to ``buffer_mb`` (256 MB, about 650
frames = 21 s at 30 fps of 480p), beyond that in a temporary memory-mapped file on disk that is
deleted afterwards. With a single keyframe on frame 0 nothing is buffered.
"""
from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass, field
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


class TrackingError(AnyActError):
    """Tracking could not produce a cue (e.g. every point was lost on every output frame)."""


@dataclass(frozen=True)
class TrackerParams:
    """Settings of :func:`track_keypoints`; distances in pixels at tracking resolution."""

    win_size: int = 21
    max_level: int = 3            # pyramid levels 0..max_level
    fb_threshold: float = 1.0     # forward-backward error above which a point is lost
    max_short_side: int | None = 480   # downscale frames whose shorter side is larger (None: never)
    border: float = 2.0           # a point closer than this to the image edge is lost
    min_eig_threshold: float = 1e-3
    max_iterations: int = 30
    epsilon: float = 0.01
    ncc_patch: int = 15           # side of the appearance-check patch (odd)
    ncc_search: int = 2           # the appearance check searches shifts of up to this many px
    ncc_threshold: float | None = 0.5  # lost if the best rotated NCC with the keyframe disk drops below
    pred_level: int = 0           # pyramid levels 0..pred_level for the predicted hypothesis
    pred_win: int = 15            # window of the predicted hypothesis
    disagreement: float = 8.0     # forward/backward tracks farther apart: the nearer keyframe wins
    buffer_mb: float = 256.0      # RAM for the backward pass' frames; beyond it a temp file

    def __post_init__(self) -> None:
        if self.win_size < 5 or self.win_size % 2 == 0:
            raise ValueError(f"win_size must be an odd int >= 5, got {self.win_size}")
        if not 0 <= self.max_level <= 8:
            raise ValueError(f"max_level must be in [0, 8], got {self.max_level}")
        if self.ncc_patch < 5 or self.ncc_patch % 2 == 0:
            raise ValueError(f"ncc_patch must be an odd int >= 5, got {self.ncc_patch}")
        if self.max_short_side is not None and self.max_short_side < 32:
            raise ValueError(f"max_short_side must be >= 32 or None, got {self.max_short_side}")
        if not (self.fb_threshold > 0 and self.border >= 0 and self.disagreement > 0 and self.buffer_mb >= 0):
            raise ValueError("fb_threshold and disagreement must be > 0, border and buffer_mb >= 0")


@dataclass
class TrackStats:
    """What happened during :func:`track_keypoints`.

    ``valid_share``: per joint name, the share of output frames where the joint is valid (0 for
    joints no keyframe gives); ``given``: joints some keyframe gives; ``lost``: per joint, how
    many times a track of it was lost (both directions); ``num_frames``: output frames;
    ``tracked_frames``: LK steps run (both passes); ``seconds``: wall time of the whole call;
    ``fps``: output frames per second of wall time; ``scale``: tracking resolution / original;
    ``buffer``: where the backward pass' frames lived (``"none"``, ``"memory"``, ``"disk"``).
    """

    valid_share: dict[str, float]
    given: tuple[str, ...]
    lost: dict[str, int]
    num_frames: int
    tracked_frames: int
    seconds: float
    fps: float
    scale: float
    buffer: str = "none"
    keyframes: int = 0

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
        self.kind = "none"
        self._tmp = None
        self.data = None
        if count <= 0:
            return
        need = count * shape[0] * shape[1]
        if need <= limit_bytes:
            self.data, self.kind = np.empty((count,) + shape, np.uint8), "memory"
        else:
            self._tmp = tempfile.TemporaryDirectory(prefix="anyact_track_")
            self.data = np.memmap(Path(self._tmp.name) / "frames.u8", dtype=np.uint8, mode="w+",
                                  shape=(count,) + shape)
            self.kind = "disk"

    def close(self) -> None:
        if self.data is not None:
            if isinstance(self.data, np.memmap):
                self.data._mmap.close()  # release the file before deleting it
            self.data = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


class _LK:
    """One LK step with the forward-backward check, the border check and the appearance check."""

    def __init__(self, p: TrackerParams, shape: tuple[int, int]):
        self.p = p
        self.h, self.w = shape
        self.win = (p.win_size, p.win_size)
        self.criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, p.max_iterations, p.epsilon)

    def patch(self, gray: np.ndarray, pt: np.ndarray, size: int | None = None) -> np.ndarray:
        s = self.p.ncc_patch if size is None else size
        return cv2.getRectSubPix(gray, (s, s), (float(pt[0]), float(pt[1]))).astype(np.float32)

    def template(self, gray: np.ndarray, pt: np.ndarray) -> np.ndarray | None:
        """The keyframe appearance of a point: its ``ncc_patch`` patch rotated in 15 degree
        steps, each zero-mean and unit-norm, ``(24, D)``; None if the patch is flat."""
        s = self.p.ncc_patch
        big = self.patch(gray, pt, 2 * s + 1)
        lo = s - (s - 1) // 2
        rows = []
        for angle in range(0, 360, 15):
            m = cv2.getRotationMatrix2D((float(s), float(s)), float(angle), 1.0)
            rot = cv2.warpAffine(big, m, big.shape[::-1], flags=cv2.INTER_LINEAR)
            rows.append(rot[lo:lo + s, lo:lo + s].reshape(-1))
        t = _unit_rows(np.stack(rows))
        return None if t is None else t

    def appearance(self, gray: np.ndarray, pt: np.ndarray, template: np.ndarray | None) -> float:
        """Best normalised cross-correlation of the patch at ``pt`` with the keyframe patch, over
        the template's rotations and shifts of up to ``ncc_search`` px (1 if the keyframe
        patch was flat, 0 if this one is)."""
        if template is None:
            return 1.0
        s, m = self.p.ncc_patch, self.p.ncc_search
        region = self.patch(gray, pt, s + 2 * m)
        win = np.lib.stride_tricks.sliding_window_view(region, (s, s)).reshape(-1, s * s)
        w = _unit_rows(win, drop_flat=True)
        return 0.0 if w is None else float((template @ w.T).max())

    def inside(self, pts: np.ndarray) -> np.ndarray:
        b = self.p.border
        x, y = pts[:, 0], pts[:, 1]
        # OpenCV pixel centres are integers: the image spans [-0.5, w - 0.5] x [-0.5, h - 0.5].
        return (np.isfinite(pts).all(1) & (x >= b - 0.5) & (y >= b - 0.5)
                & (x <= self.w - 0.5 - b) & (y <= self.h - 0.5 - b))

    def _lk(self, img0, img1, p0: np.ndarray, guess: np.ndarray | None, level: int, win: int):
        flags = cv2.OPTFLOW_USE_INITIAL_FLOW if guess is not None else 0
        nxt = guess.astype(np.float32).reshape(-1, 1, 2).copy() if guess is not None else None
        p1, st, _ = cv2.calcOpticalFlowPyrLK(
            img0, img1, p0.astype(np.float32).reshape(-1, 1, 2), nxt, winSize=(win, win), maxLevel=level,
            criteria=self.criteria, flags=flags, minEigThreshold=self.p.min_eig_threshold)
        return p1.reshape(-1, 2).astype(np.float64), st.ravel() == 1

    def _residual(self, img0, img1, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """Mean absolute grey difference of the ``ncc_patch`` patches at ``p0`` (image 0) and
        ``p1`` (image 1), one per point: the common yardstick of the hypotheses."""
        out = np.empty(len(p0))
        for k, (a, b) in enumerate(zip(p0, p1)):
            out[k] = float(np.abs(self.patch(img0, a) - self.patch(img1, b)).mean())
        return out

    def step(self, img0, img1, pts: np.ndarray, vel: np.ndarray, alive: np.ndarray, gap: float,
             templates: list) -> np.ndarray:
        """Track ``pts[alive]`` from image 0 to image 1 (``gap`` frames later) in place, updating
        ``vel`` (pixels per frame); returns the mask of the points lost in this step.

        Two hypotheses per point: (a) plain pyramidal LK from the old position (window
        ``win_size``, levels 0..``max_level``; copes with sudden motion) and (b) LK from the
        constant-velocity prediction on the fine levels only (window ``pred_win``, levels
        0..``pred_level``): a thin limb moving fast in front of a textured background is pulled
        to the background's zero motion by the coarse levels, where the limb is blurred away,
        even when started at the right answer. The hypothesis whose patch matches best (mean
        absolute difference of the ``ncc_patch`` patches) wins; the winner must then pass the
        forward-backward check run with its own settings (backward from the new position, the
        plain one from there, the predicted one from ``new - velocity``), the border check and
        the appearance check."""
        p = self.p
        lost = np.zeros_like(alive)
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            return lost
        p0 = pts[idx]
        shift = vel[idx] * gap
        pa, sa = self._lk(img0, img1, p0, None, p.max_level, p.win_size)
        score_a = np.where(sa, self._residual(img0, img1, p0, np.where(sa[:, None], pa, p0)), np.inf)
        pick_b = np.zeros(idx.size, bool)
        has_pred = np.linalg.norm(shift, axis=1) > 0.25
        if has_pred.any():
            k = np.flatnonzero(has_pred)
            pb, sb = self._lk(img0, img1, p0[k], p0[k] + shift[k], p.pred_level, p.pred_win)
            score_b = np.where(sb, self._residual(img0, img1, p0[k], np.where(sb[:, None], pb, p0[k])), np.inf)
            better = sb & (score_b < score_a[k])
            pick_b[k[better]] = True
            pa = pa.copy()
            pa[k[better]] = pb[better]
            sa = sa | pick_b
        p1, st = pa, sa
        # forward-backward check: back from the new position, both ways (plain, and fine levels
        # from ``new - shift``); the point must come back to within fb_threshold of where it was
        back_a, ok_a = self._lk(img1, img0, p1, None, p.max_level, p.win_size)
        fb = np.where(ok_a, np.linalg.norm(back_a - p0, axis=1), np.inf)
        if has_pred.any():
            k = np.flatnonzero(has_pred)
            back_b, ok_b = self._lk(img1, img0, p1[k], p1[k] - shift[k], p.pred_level, p.pred_win)
            fb[k] = np.minimum(fb[k], np.where(ok_b, np.linalg.norm(back_b - p0[k], axis=1), np.inf))
        ok = st & np.isfinite(fb) & (fb <= p.fb_threshold) & self.inside(p1)
        if p.ncc_threshold is not None:
            for k in np.flatnonzero(ok):
                if self.appearance(img1, p1[k], templates[idx[k]]) < p.ncc_threshold:
                    ok[k] = False
        good, bad = idx[ok], idx[~ok]
        vel[good] = (p1[ok] - p0[ok]) / gap
        pts[good] = p1[ok]
        lost[bad] = True
        alive[bad] = False
        vel[bad] = 0.0
        return lost


def _unit_rows(x: np.ndarray, drop_flat: bool = False) -> np.ndarray | None:
    """Rows of ``x`` made zero-mean and unit-norm; None if all (or, without ``drop_flat``,
    any) are flat."""
    x = x.astype(np.float32)
    x = x - x.mean(axis=1, keepdims=True)
    n = np.linalg.norm(x, axis=1)
    flat = n < 1e-3 * np.sqrt(x.shape[1])
    if flat.all() or (flat.any() and not drop_flat):
        return None
    return x[~flat] / n[~flat, None]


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
                    return_stats: bool = False) -> Cue | tuple[Cue, TrackStats]:
    """Track user keypoints through a video; returns the sparse 2D :class:`Cue`.

    ``keyframes``: a keypoint JSON path, a keypoint dict, or ``list[Keyframe]`` (all validated
    against the video, :func:`~anyact_runtime.keypoints.load_keypoints`). ``stride``: output
    every ``stride``-th frame (the cue's ``fps`` is the video's fps / ``stride``; frame ``i`` of
    the cue is video frame ``i * stride``). ``params``: :class:`TrackerParams`. The cue's
    ``size`` is the original ``(width, height)``; joints are in original pixels; masked where
    not tracked. With ``return_stats``, returns ``(cue, TrackStats)``.

    Raises :class:`~anyact_runtime.video.VideoError` (bad video / stride),
    :class:`~anyact_runtime.keypoints.KeypointError` (bad keypoints) or :class:`TrackingError`.
    See the module docstring for the algorithm.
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
    to_track = lambda xy: np.array([xy[0] * sx - 0.5, xy[1] * sy - 0.5])  # noqa: E731
    lk = _LK(p, (tsize[1], tsize[0]))

    n = info.frame_count
    kf_frames = [k.frame for k in kfs]
    frames = sorted(set(range(0, n, stride)) | set(kf_frames))
    pos_of = {f: i for i, f in enumerate(frames)}
    kf_at = {k.frame: k for k in kfs}
    last_bwd = max((f for f in kf_frames if f > frames[0]), default=None)
    n_buf = pos_of[last_bwd] + 1 if last_bwd is not None else 0
    buf = _FrameBuffer(n_buf, (tsize[1], tsize[0]), p.buffer_mb * 2 ** 20)

    m = len(frames)
    fwd = np.full((m, _NJ, 2), np.nan)
    fwd_ok = np.zeros((m, _NJ), bool)
    bwd = np.full((m, _NJ, 2), np.nan)
    bwd_ok = np.zeros((m, _NJ), bool)
    lost_count = np.zeros(_NJ, np.int64)
    steps = 0

    def anchor(pos: int, gray: np.ndarray, pts, vel, alive, templates) -> None:
        kf = kf_at.get(frames[pos])
        if kf is None:
            return
        for name, xy in kf.points.items():
            j = CUE_JOINT_NAMES.index(name)
            pts[j] = to_track(xy)
            if not alive[j]:
                vel[j] = 0.0  # a re-anchored live track keeps its velocity estimate
            alive[j] = True
            templates[j] = lk.template(gray, pts[j]) if p.ncc_threshold is not None else None

    try:
        # ---- forward pass: stream the video once --------------------------------------------
        pts, vel = np.zeros((_NJ, 2)), np.zeros((_NJ, 2))
        alive = np.zeros(_NJ, bool)
        templates: list = [None] * _NJ
        prev = None
        read = 0
        for pos, (index, frame) in enumerate(iter_frames(video_path, frames=frames, info=info)):
            gray = _prepare(frame, tsize)
            if prev is not None:
                lost_count += lk.step(prev, gray, pts, vel, alive, frames[pos] - frames[pos - 1], templates)
                steps += 1
            anchor(pos, gray, pts, vel, alive, templates)
            fwd[pos], fwd_ok[pos] = pts, alive
            if pos < n_buf:
                buf.data[pos] = gray
            prev = gray
            read = pos + 1
        if read < m:  # the container over-reported its frame count
            missing = [f for f in kf_frames if f >= frames[read]] if read < m else []
            if missing:
                raise TrackingError(f"{video_path}: keyframe frame {missing[0]} could not be read "
                                    f"(the video ends after frame {frames[read - 1]})")
            frames = frames[:read]
            m = read
            fwd, fwd_ok, bwd, bwd_ok = fwd[:m], fwd_ok[:m], bwd[:m], bwd_ok[:m]

        # ---- backward pass: from the last keyframe down to frame 0, from the buffer ---------
        pts, vel = np.zeros((_NJ, 2)), np.zeros((_NJ, 2))
        alive = np.zeros(_NJ, bool)
        templates = [None] * _NJ
        prev = None
        for pos in range(n_buf - 1, -1, -1):
            gray = np.asarray(buf.data[pos])
            if prev is not None:
                lost_count += lk.step(prev, gray, pts, vel, alive, frames[pos + 1] - frames[pos], templates)
                steps += 1
            anchor(pos, gray, pts, vel, alive, templates)
            bwd[pos], bwd_ok[pos] = pts, alive
            prev = gray
        buffer_kind = buf.kind
    finally:
        buf.close()

    # ---- combine -----------------------------------------------------------------------------
    t_src = np.asarray(frames, dtype=np.float64)
    prev_a = np.full((m, _NJ), -np.inf)   # frame of the joint's keyframe at or before t
    next_b = np.full((m, _NJ), np.inf)    # ... at or after t
    exact = np.zeros((m, _NJ), bool)
    exact_xy = np.zeros((m, _NJ, 2))
    for kf in kfs:
        for name, xy in kf.points.items():
            j = CUE_JOINT_NAMES.index(name)
            prev_a[t_src >= kf.frame, j] = np.maximum(prev_a[t_src >= kf.frame, j], kf.frame)
            next_b[t_src <= kf.frame, j] = np.minimum(next_b[t_src <= kf.frame, j], kf.frame)
            exact[pos_of[kf.frame], j] = True
            exact_xy[pos_of[kf.frame], j] = xy
    both = fwd_ok & bwd_ok
    span = np.where(both, next_b - prev_a, 1.0)
    w_fwd = np.where(both, (next_b - t_src[:, None]) / np.where(span > 0, span, 1.0), 1.0)
    blended = w_fwd[..., None] * np.nan_to_num(fwd) + (1.0 - w_fwd[..., None]) * np.nan_to_num(bwd)
    apart = both & (np.linalg.norm(np.nan_to_num(fwd) - np.nan_to_num(bwd), axis=-1) > p.disagreement)
    nearer_fwd = (t_src[:, None] - prev_a) <= (next_b - t_src[:, None])
    value = np.where(both[..., None], blended, np.where(fwd_ok[..., None], fwd, bwd))
    value = np.where((apart & nearer_fwd)[..., None], fwd, value)
    value = np.where((apart & ~nearer_fwd)[..., None], bwd, value)
    valid = fwd_ok | bwd_ok
    # back to original pixels (continuous coordinates)
    out = np.empty_like(value)
    out[..., 0] = (value[..., 0] + 0.5) / sx
    out[..., 1] = (value[..., 1] + 0.5) / sy
    out = np.where(exact[..., None], exact_xy, out)
    valid |= exact

    grid = np.array([f % stride == 0 for f in frames])
    joints, mask = out[grid], valid[grid]
    if not mask.any():
        raise TrackingError(f"{video_path}: every keypoint was lost before reaching an output frame "
                            f"(stride {stride}); put a keyframe on a frame that is a multiple of "
                            f"the stride, or use stride=1")
    cue = Cue(joints=np.where(mask[..., None], joints, 0.0).astype(np.float32), mask=mask,
              fps=info.fps / stride, size=(w, h))
    if not return_stats:
        return cue
    seconds = time.perf_counter() - t_start
    given = tuple(nm for nm in CUE_JOINT_NAMES if any(nm in k.points for k in kfs))
    stats = TrackStats(
        valid_share={nm: float(cue.mask[:, j].mean()) for j, nm in enumerate(CUE_JOINT_NAMES)},
        given=given, lost={nm: int(lost_count[j]) for j, nm in enumerate(CUE_JOINT_NAMES)},
        num_frames=cue.num_frames, tracked_frames=steps, seconds=seconds,
        fps=cue.num_frames / seconds if seconds > 0 else float("inf"), scale=float(sx),
        buffer=buffer_kind, keyframes=len(kfs))
    return cue, stats
