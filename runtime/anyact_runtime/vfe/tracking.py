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
* **Lost and recovered**: a lost point coasts with the median motion of the tracked points (or
  the dense flow) and is searched for every frame (keyframe patch, every rotation,
  ``cv2.matchTemplate`` around the coasting position); where it matches ``reacquire`` it is
  re-acquired (confirmed by the next ``patience`` steps before it counts again). A point that
  left the frame is searched for once its coasting position is back inside.
* **Confidence** per joint and frame (``TrackStats.confidence``): feature share x appearance,
  blended like the positions; joints below ``min_confidence`` are masked.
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
  re-anchors it.
* **Several keyframes**: every keyframe starts a forward track (to the joint's next keyframe or
  the end) and a backward track (to the joint's previous keyframe or the start). Between two
  keyframes ``a < b`` of a joint, where both tracks are valid they are blended with weights by
  temporal distance, ``(b - t) / (b - a)`` for the forward and ``(t - a) / (b - a)`` for the
  backward track; if they disagree by more than ``disagreement`` px the track from the nearer
  keyframe is used alone. Only one valid: that one. Neither: masked. On a keyframe the user's
  point is output as given.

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

import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..cue.cue import Cue
from ..cue.keypoints import Keyframe, keyframes_to_dict, load_keypoints
from ..errors import AnyActError
from ..motion.skeleton import CUE_JOINT_NAMES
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
    # ---- the patch tracker (method "patch"); "point" is the single-pixel tracker of issue 5 ----
    method: str = "patch"         # "patch" (median flow, dense fallback, re-acquisition) or "point"
    patch_grid: int = 5           # features per point: a patch_grid x patch_grid grid, re-seeded every step
    patch_radius: float | None = None   # half side of the grid (None: from the keyframe, per joint)
    pred_min: float = 0.25        # the predicted hypothesis runs when some point moves faster (px per step)
    patch_win: int = 21           # LK window of the grid features (plain hypothesis; levels 0..max_level)
    patch_iterations: int = 30    # LK iterations of the grid features (15 with window 15: faster, less accurate)
    feature_fb: float = 2.0       # a feature whose forward-backward error is larger is dropped
    min_good: int = 4             # fewer good features: the patch has no evidence (then dense flow)
    dense_fallback: bool = True   # DIS dense flow where the patch has too little texture
    dense_fb: float = 2.0         # its forward-backward error limit
    max_speed: float = 0.25       # motion model: at most this share of the short side per frame
    gate_factor: float = 3.0      # ... and at most gate_factor * radius off the constant-velocity prediction
    patch_ncc: float = 0.3        # masked below this appearance score (keyframe or recent template) ...
    patch_drop: float | None = 0.3  # ... or this far below its running average (a point being covered)
    patience: int = 2             # lost after more than this many weak frames in a row
    refresh: int = 2              # the recent template is refreshed every `refresh` confident steps ...
    refresh_min: float = 0.5      # ... where the keyframe template still matches this well (no drift)
    reacquire: float | None = 0.8  # a lost point is re-acquired where the keyframe patch matches this well
    reacquire_radius: float = 0.12  # ... searched within this share of the short side of its coasting position
    min_confidence: float = 0.1   # joints below this confidence are masked
    root_fallback: bool = True    # estimate a lost root from the other joints' tracks

    def __post_init__(self) -> None:
        for name in ("win_size", "pred_win", "ncc_patch", "patch_win"):
            v = getattr(self, name)
            if v < 5 or v % 2 == 0:
                raise ValueError(f"{name} must be an odd int >= 5, got {v}")
        if not (0 <= self.pred_level <= self.max_level <= 8):
            raise ValueError(f"need 0 <= pred_level <= max_level <= 8, got {self.pred_level}, {self.max_level}")
        if self.max_short_side is not None and self.max_short_side < 32:
            raise ValueError(f"max_short_side must be >= 32 or None, got {self.max_short_side}")
        if self.method not in ("patch", "point"):
            raise ValueError(f"method must be 'patch' or 'point', got {self.method!r}")
        if self.patch_grid < 2 or self.min_good < 1:
            raise ValueError("patch_grid must be >= 2 and min_good >= 1")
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
    confidence: np.ndarray | None = None       # (N, 10) per output frame and joint, 0 where masked
    root_estimated: np.ndarray | None = None   # (N,) frames whose root comes from the other joints
    recovered: dict | None = None              # per joint, how often a lost track was re-acquired
    method: str = "patch"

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

    def inside(self, pts: np.ndarray, extra=0.0) -> np.ndarray:
        """Points at least ``border`` (+ ``extra``, per point or one value) px inside the image."""
        b = self.p.border + np.asarray(extra, np.float64)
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


# ----------------------------------------------------------------------------------------------
# the patch tracker (method "patch", the default): median flow around every point
# ----------------------------------------------------------------------------------------------

class _PatchState(_State):
    """A pass of the patch tracker: ``_State`` plus per joint a confidence, a coasting position
    for lost joints (where re-acquisition searches), frames since lost, a recent template and the
    patch radius."""

    def __init__(self, radius: np.ndarray):
        super().__init__()
        self.conf = np.zeros(_NJ)
        self.coast = np.full((_NJ, 2), np.nan)
        self.lost_for = np.zeros(_NJ, np.int64)
        self.recent: list = [None] * _NJ
        self.age = np.zeros(_NJ, np.int64)
        self.radius = np.asarray(radius, np.float64)
        self.recovered = np.zeros(_NJ, np.int64)
        self.weak = np.zeros(_NJ, np.int64)
        self.kf_score = np.ones(_NJ)
        self.confirm = np.zeros(_NJ, np.int64)
        self.off = np.full((_NJ, _NJ, 2), np.nan)   # joint a - joint b where both were last tracked


class _Patch(_LK):
    """One step of the patch tracker (module docstring, "the patch tracker")."""

    def __init__(self, p: TrackerParams, shape: tuple[int, int]):
        super().__init__(p, shape)
        g = np.linspace(-1.0, 1.0, p.patch_grid)
        gx, gy = np.meshgrid(g, g)
        self.grid = np.stack([gx.ravel(), gy.ravel()], axis=1)            # unit offsets (G, 2)
        self.gw = np.exp(-0.5 * (np.linalg.norm(self.grid, axis=1) / 0.6) ** 2)  # centre weights
        self.centre = int(np.argmin(np.linalg.norm(self.grid, axis=1)))
        self.criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, p.patch_iterations, p.epsilon)
        self.short = float(min(shape))
        self._dis = None
        self._flow: dict = {}
        self._used: set = set()      # the dense flows (keys) the current step used ...
        self._ahead: dict = {}       # ... those run ahead in a thread for it: key -> Future
        self._pool = None
        self._pool_dis = None        # the thread's own DIS (it keeps no state between calls)
        self.why: dict[str, int] = {}   # why points were lost: texture, speed, jump, border, appearance

    # ---- dense flow (lazy, once per step; run ahead where the last step needed it) -------------
    def _calc(self, dis_attr: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        if getattr(self, dis_attr) is None:
            setattr(self, dis_attr, cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST))
        return getattr(self, dis_attr).calc(a, b, None)

    def begin_step(self, img0: np.ndarray, img1: np.ndarray) -> None:
        """A new step: where the last step needed the DIS flows, this one likely does too (a dark
        patch stays dark): they are started in a worker thread now and run while the LK calls
        do; the result is the same flow as computed inline."""
        for f in self._ahead.values():  # left over (not needed after all): let it finish
            f.result()
        self._ahead, self._flow = {}, {}
        used, self._used = self._used, set()
        if not used or not self.p.dense_fallback:
            return
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="anyact-dis")
        for key in ("f", "b"):
            if key in used:
                a, b = (img0, img1) if key == "f" else (img1, img0)
                self._ahead[key] = self._pool.submit(self._calc, "_pool_dis", a, b)

    def close(self) -> None:
        for f in self._ahead.values():
            f.result()
        self._ahead = {}
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def flow(self, img0: np.ndarray, img1: np.ndarray, key: str) -> np.ndarray:
        self._used.add(key)
        if key not in self._flow:
            if key in self._ahead:
                self._flow[key] = self._ahead.pop(key).result()
            else:
                a, b = (img0, img1) if key == "f" else (img1, img0)
                self._flow[key] = self._calc("_dis", a, b)
        return self._flow[key]

    def _flow_at(self, flow: np.ndarray, pt: np.ndarray, r: float) -> np.ndarray:
        h, w = flow.shape[:2]
        x0, x1 = int(max(0, np.floor(pt[0] - r))), int(min(w, np.ceil(pt[0] + r) + 1))
        y0, y1 = int(max(0, np.floor(pt[1] - r))), int(min(h, np.ceil(pt[1] + r) + 1))
        if x1 <= x0 or y1 <= y0:
            return np.zeros(2)
        return np.median(flow[y0:y1, x0:x1].reshape(-1, 2), axis=0).astype(np.float64)

    def dense(self, img0, img1, pt: np.ndarray, r: float) -> tuple[np.ndarray, float]:
        """DIS flow estimate of the point's motion: new position and its forward-backward error."""
        d = self._flow_at(self.flow(img0, img1, "f"), pt, r)
        q = pt + d
        back = self._flow_at(self.flow(img0, img1, "b"), q, r)
        return q, float(np.linalg.norm(d + back))

    # ---- appearance ---------------------------------------------------------------------------
    def template(self, gray: np.ndarray, pt: np.ndarray) -> np.ndarray | None:
        t = super().template(gray, pt)
        return t

    def recent_template(self, gray: np.ndarray, pt: np.ndarray) -> np.ndarray | None:
        t = _unit_rows(self.patch(gray, pt).reshape(1, -1))
        return t if np.abs(t).sum() > 0 else None

    def score(self, gray: np.ndarray, pt: np.ndarray, state: _PatchState, j: int) -> float:
        """Appearance: the best of the keyframe template and the recent one (``state.kf_score``
        keeps the keyframe template's, which gates refreshing the recent one)."""
        a = self.appearance(gray, pt, state.templates[j])
        state.kf_score[j] = a
        if state.recent[j] is not None:
            a = max(a, self.appearance(gray, pt, state.recent[j]))
        return a

    def scores(self, gray: np.ndarray, pts: np.ndarray, state: _PatchState, js: np.ndarray) -> np.ndarray:
        """:meth:`score` of the joints ``js`` at ``pts`` (K, 2), the patches of all of them cut
        and normalised at once."""
        out = np.ones(len(js))
        if len(js) == 0:
            return out
        s, m = self.p.ncc_patch, self.p.ncc_search
        regions = np.stack([self.patch(gray, q, s + 2 * m) for q in pts])
        win = np.lib.stride_tricks.sliding_window_view(regions, (s, s), axis=(1, 2))
        unit = _unit_rows(win.reshape(-1, s * s)).reshape(len(js), -1, s * s)
        for k, j in enumerate(js):
            a = 1.0 if state.templates[j] is None else float((state.templates[j] @ unit[k].T).max())
            state.kf_score[j] = a
            if state.recent[j] is not None:
                a = max(a, float((state.recent[j] @ unit[k].T).max()))
            out[k] = a
        return out

    def anchor(self, state: _PatchState, j: int, gray: np.ndarray, pt: np.ndarray) -> None:
        super().anchor(state, j, gray, pt)
        state.conf[j] = 1.0
        state.coast[j] = pt
        state.lost_for[j] = 0
        state.recent[j] = None
        state.age[j] = 0
        state.weak[j] = 0

    # ---- one point's patch ---------------------------------------------------------------------
    def _patch_step(self, img0, img1, p0: np.ndarray, shift: np.ndarray, r: np.ndarray):
        """Median flow of every point's grid of features: (new positions (K, 2), good share (K,),
        residual (K,)) for the plain and the predicted hypothesis, the better one per point.
        The medians are taken for all points at once (no Python loop over features)."""
        p = self.p
        k, g = len(p0), len(self.grid)
        feats = (p0[:, None, :] + self.grid[None] * r[:, None, None]).reshape(-1, 2)
        best_pos, best_share, best_res = p0.copy(), np.zeros(k), np.full(k, np.inf)
        hyps = [(None, p.max_level, p.patch_win)]
        if np.any(np.linalg.norm(shift, axis=1) > p.pred_min):
            hyps.append((np.repeat(shift, g, axis=0), max(1, p.pred_level), p.pred_win))
        refs: dict[int, np.ndarray] = {}
        for guess, level, win in hyps:
            f1, ok = self._lk(img0, img1, feats, None if guess is None else feats + guess, level, win)
            back = np.full_like(f1, np.nan)
            okb = np.zeros(len(f1), bool)
            fi = np.flatnonzero(ok)   # only the features that went forward come back
            if fi.size:
                back[fi], okb[fi] = self._lk(img1, img0, f1[fi], None if guess is None else f1[fi] - guess[fi],
                                             level, win)
            fb = np.where(ok & okb, np.linalg.norm(back - feats, axis=1), np.inf).reshape(k, g)
            disp = (f1 - feats).reshape(k, g, 2)
            good = fb <= p.feature_fb
            n = good.sum(1)
            rows = np.flatnonzero(n >= p.min_good)
            if rows.size == 0:
                continue
            # median-flow: the better half by forward-backward error, centre-weighted median
            srt = np.sort(np.where(good[rows], fb[rows], np.inf), axis=1)
            nr = n[rows]
            lo = srt[np.arange(len(rows)), (nr - 1) // 2]
            hi = srt[np.arange(len(rows)), nr // 2]
            med = np.where(nr % 2 == 1, lo, np.mean(np.stack([lo, hi]), axis=0))
            sel = good[rows] & (fb[rows] <= med[:, None])
            w = np.where(sel, self.gw[None], 0.0)
            dm = np.stack([_weighted_medians(disp[rows, :, d], w) for d in (0, 1)], axis=1)
            # candidates: the median flow and, where its feature is good, the point's own track (it
            # wins where the patch is half background); the one whose patch matches best wins
            own = good[rows, self.centre]
            who = np.concatenate([rows, rows[own]])
            cand = p0[who] + np.concatenate([dm, disp[rows[own], self.centre]])
            for i in rows:
                if i not in refs:
                    refs[i] = self.patch(img0, p0[i]).reshape(-1)
            res = np.abs(np.stack([refs[i] for i in who])
                         - np.stack([self.patch(img1, q).reshape(-1) for q in cand])).mean(axis=1)
            order = np.argsort(np.concatenate([2 * np.arange(len(rows)), 2 * np.flatnonzero(own) + 1]))
            for c in order:  # per point: the median first, then its own track (as before: ties keep the first)
                i = who[c]
                if res[c] < best_res[i]:
                    best_pos[i], best_share[i], best_res[i] = cand[c], n[i] / g, float(res[c])
        return best_pos, best_share, best_res

    def step(self, img0: np.ndarray, img1: np.ndarray, state: _PatchState, gap: float) -> np.ndarray:
        """Move the live points; coast and try to re-acquire the lost ones; returns the mask of
        the points lost in this step (confidences in ``state.conf``)."""
        p = self.p
        self.begin_step(img0, img1)
        lost = np.zeros(_NJ, bool)
        idx = np.flatnonzero(state.alive)
        moved = np.zeros((_NJ, 2))
        if idx.size:
            p0 = state.pts[idx]
            shift = state.vel[idx] * gap
            r = state.radius[idx]
            p1, share, _ = self._patch_step(img0, img1, p0, shift, r)
            ok = share > 0
            src_dense = np.zeros(len(idx), bool)
            if p.dense_fallback:
                for k in np.flatnonzero(~ok):
                    q, fb = self.dense(img0, img1, p0[k], r[k])
                    if fb <= p.dense_fb:
                        p1[k], ok[k], src_dense[k] = q, True, True
            # the motion model: no impossible jumps
            disp = p1 - p0
            dev = np.linalg.norm(disp - shift, axis=1)
            too_fast = np.linalg.norm(disp, axis=1) > p.max_speed * self.short * gap
            jump = dev > p.gate_factor * r + np.linalg.norm(shift, axis=1)
            for why, bad_ in (("texture", ~ok), ("speed", ok & too_fast), ("jump", ok & ~too_fast & jump),
                              ("border", ok & ~too_fast & ~jump & ~self.inside(p1, 0.5 * r))):
                self.why[why] = self.why.get(why, 0) + int(bad_.sum())
            # leaving the frame: lost once the point, or where it is heading, is at the edge
            near_edge = ~self.inside(p1, 0.5 * r) | ~self.inside(p1 + 0.5 * (p1 - p0), 0.0)
            ok &= ~too_fast & ~jump & ~near_edge
            conf = np.zeros(len(idx))
            weak_now: list[int] = []
            oks = np.flatnonzero(ok)
            app = (self.scores(img1, p1[oks], state, idx[oks]) if p.ncc_threshold is not None
                   else np.ones(len(oks)))
            for k, a in zip(oks, app):
                j = idx[k]
                drop = p.patch_drop is not None and a < state.score[j] - p.patch_drop
                if a < p.patch_ncc or drop:
                    # weak appearance: masked in this frame; lost only if it stays weak
                    weak_now.append(j)
                    state.weak[j] += 1
                    if state.weak[j] > p.patience:
                        why = "appearance_drop" if a >= p.patch_ncc else "appearance"
                        self.why[why] = self.why.get(why, 0) + 1
                        ok[k] = False
                    continue
                state.weak[j] = 0
                state.score[j] = 0.7 * state.score[j] + 0.3 * a
                if state.confirm[j] > 0:  # just re-acquired (or moved by the others): not yet trusted
                    if state.kf_score[j] >= p.refresh_min:
                        state.confirm[j] -= 1
                    continue
                ev = 0.6 if src_dense[k] else min(1.0, share[k] / 0.5)
                conf[k] = float(np.clip(ev * np.clip((a - 0.2) / 0.6, 0.05, 1.0), 0.0, 1.0))
            good, bad = idx[ok], idx[~ok]
            moved[good] = p1[ok] - p0[ok]
            state.vel[good] = 0.5 * state.vel[good] + 0.5 * (p1[ok] - p0[ok]) / gap
            state.pts[good] = p1[ok]
            state.conf[good] = conf[ok]
            state.coast[good] = p1[ok]
            state.age[good] += 1
            for j in good:  # the recent template follows slow changes of appearance
                if (state.age[j] % p.refresh == 0 and state.conf[j] >= 0.5 and state.weak[j] == 0
                        and state.kf_score[j] >= p.refresh_min):
                    state.recent[j] = self.recent_template(img1, state.pts[j])
            state.alive[bad] = False
            state.conf[bad] = 0.0
            state.coast[bad] = np.where(near_edge[~ok, None], p1[~ok] + (p1[~ok] - p0[~ok]), p0[~ok] + shift[~ok])
            state.lost_for[bad] = 0
            lost[bad] = True
        # lost points: coast with the body (or the dense flow) and search for them
        # offsets between confidently tracked joints: where a lost joint should be
        sure = state.alive & (state.conf >= 0.5)
        if sure.sum() >= 2:
            si = np.flatnonzero(sure)
            state.off[np.ix_(si, si)] = state.pts[si, None] - state.pts[None, si]
        body = np.median(moved[state.alive], axis=0) if state.alive.any() else None

        def from_others(j):
            votes = [state.pts[k] + state.off[j, k] for k in np.flatnonzero(sure)
                     if k != j and np.isfinite(state.off[j, k]).all()]
            return np.median(np.array(votes), axis=0) if votes else None

        if idx.size:
            for j in weak_now:  # a weak point's own motion is not trusted: it moves with the others
                if state.alive[j]:
                    q = from_others(j)
                    if q is not None and self.inside(q[None])[0]:
                        state.pts[j] = q
                        state.coast[j] = q
                        state.confirm[j] = max(state.confirm[j], p.patience)
        for j in np.flatnonzero(~state.alive & np.isfinite(state.coast).all(1)):
            if lost[j]:
                continue
            q = from_others(j)
            if q is not None:  # from the other joints (their last offsets to it)
                state.coast[j] = q
            elif body is not None:
                state.coast[j] = state.coast[j] + body
            elif p.dense_fallback:
                state.coast[j] = state.coast[j] + self._flow_at(self.flow(img0, img1, "f"), state.coast[j],
                                                                state.radius[j])
            state.lost_for[j] += 1
            # a point that left the frame is searched for only once its coasting position is back inside
            if (p.reacquire is not None and state.templates[j] is not None
                    and self.inside(state.coast[j][None], state.radius[j])[0]):
                self._reacquire(img1, state, j)
        return lost

    def _reacquire(self, gray: np.ndarray, state: _PatchState, j: int) -> None:
        p = self.p
        s = p.ncc_patch
        c = state.coast[j]
        rad = min(p.reacquire_radius * self.short, state.radius[j] + state.lost_for[j] + s)
        half = int(np.ceil(rad)) + s // 2
        region = cv2.getRectSubPix(gray, (2 * half + 1, 2 * half + 1), (float(c[0]), float(c[1]))).astype(np.float32)
        rows = state.templates[j]
        best, at = -1.0, None
        for a in range(len(rows)):  # the keyframe patch in every rotation
            t = rows[a].reshape(s, s).astype(np.float32)
            res = cv2.matchTemplate(region, t, cv2.TM_CCOEFF_NORMED)
            _, mx, _, loc = cv2.minMaxLoc(res)
            if mx > best:
                best, at = mx, loc
        if best < p.reacquire or at is None:
            return
        q = np.array([c[0] - half + s // 2 + at[0], c[1] - half + s // 2 + at[1]], np.float64)
        if not self.inside(q[None], state.radius[j])[0]:
            return
        state.pts[j] = q
        state.alive[j] = True
        state.vel[j] = 0.0
        state.conf[j] = float(np.clip((best - 0.2) / 0.6, 0.05, 1.0)) * 0.8
        state.score[j] = best
        state.coast[j] = q
        state.lost_for[j] = 0
        state.recovered[j] += 1
        state.weak[j] = 0
        state.conf[j] = 0.0  # confirmed by the next steps' appearance before it counts
        state.confirm[j] = p.patience


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    o = np.argsort(x)
    cw = np.cumsum(w[o])
    return float(x[o][np.searchsorted(cw, 0.5 * cw[-1])])


def _weighted_medians(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Row-wise :func:`_weighted_median` of ``x`` (K, G) with weights ``w`` (K, G) (entries of
    weight 0 do not count; every row needs some weight)."""
    o = np.argsort(x, axis=1)
    cw = np.cumsum(np.take_along_axis(w, o, axis=1), axis=1)
    at = np.argmax(cw >= 0.5 * cw[:, -1:], axis=1)
    return np.take_along_axis(x, o, axis=1)[np.arange(len(x)), at]


def _patch_radius(kfs: list[Keyframe], sx: float, sy: float, tsize: tuple[int, int], p: TrackerParams) -> np.ndarray:
    """Per joint, the half side of its feature grid (tracking px): a share of the character's
    size (the median distance of the first keyframe's points to their centre), smaller on limbs."""
    if p.patch_radius is not None:
        return np.full(_NJ, float(p.patch_radius))
    kf = max(kfs, key=lambda k: len(k.points))
    pts = np.array([[x * sx, y * sy] for x, y in kf.points.values()])
    size = float(np.median(np.linalg.norm(pts - pts.mean(0), axis=1))) if len(pts) >= 2 else 0.0
    if size < 4.0:
        size = 0.15 * min(tsize)
    share = np.array([0.3, 0.2] + [0.07] * (_NJ - 2))   # the trunk is big and often poorly textured
    return np.clip(share * size, 4.0, np.array([24.0, 20.0] + [16.0] * (_NJ - 2)))


def _root_fallback(joints: np.ndarray, mask: np.ndarray, conf: np.ndarray, fps: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where the root is masked but other joints are valid, estimate it from them: each valid
    joint k votes ``joint_k(t) - offset_k``, its offset to the root at the nearest frame where both
    were tracked, weighted by its confidence, its part (head and knees steadier than wrists) and
    how far away in time that frame is. Returns joints, mask, conf and the estimated frames."""
    m = len(joints)
    est = np.zeros(m, bool)
    root_ok = mask[:, 0].copy()
    if root_ok.all() or not root_ok.any():
        return joints, mask, conf, est
    part_w = np.array([0.0, 1.0, 0.5, 0.3, 0.5, 0.3, 1.0, 0.5, 1.0, 0.5])
    t = np.arange(m)
    votes = np.full((m, _NJ, 2), np.nan)
    wts = np.zeros((m, _NJ))
    for k in range(1, _NJ):
        both = root_ok & mask[:, k]
        if not both.any():
            continue
        where = np.flatnonzero(both)
        pos = np.searchsorted(where, t)
        lo = where[np.clip(pos - 1, 0, len(where) - 1)]
        hi = where[np.clip(pos, 0, len(where) - 1)]
        near = np.where(np.abs(t - lo) <= np.abs(hi - t), lo, hi)
        off = joints[near, k] - joints[near, 0]
        w = part_w[k] * conf[:, k] / (1.0 + np.abs(t - near) / max(0.1 * fps, 1.0))
        use = mask[:, k] & ~root_ok
        votes[use, k] = joints[use, k] - off[use]
        wts[use, k] = w[use]
    den = wts.sum(1)
    est = ~root_ok & (den > 1e-6)
    joints = joints.copy()
    mask = mask.copy()
    conf = conf.copy()
    for f in np.flatnonzero(est):  # a weighted median of the votes: one wrong limb does not pull it
        ks = np.flatnonzero(wts[f] > 0)
        joints[f, 0] = [_weighted_median(votes[f, ks, d], wts[f, ks]) for d in (0, 1)]
    mask[est, 0] = True
    conf[est, 0] = np.clip(0.5 * den[est] / (den[est] + 0.5), 0.05, 0.5)
    return joints, mask, conf, est


def _prefetch(items, fn, depth: int = 8):
    """Yield ``fn(item)`` for every item of the iterator ``items``, both run ahead (at most
    ``depth`` items) in a background thread: decoding and grey conversion (OpenCV, which releases
    the GIL) overlap the tracking of the previous frames. An exception in the thread is raised
    here, at the item where it happened; leaving early stops the thread."""
    import queue
    import threading

    q: queue.Queue = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()
    done = object()

    def put(x) -> bool:
        while not stop.is_set():
            try:
                q.put(x, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work():
        try:
            for item in items:
                if not put((True, fn(item))):
                    break
            else:
                put((True, done))
        except BaseException as e:  # handed to the consumer
            put((False, e))
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                close()

    th = threading.Thread(target=work, name="anyact-decode", daemon=True)
    th.start()
    try:
        while True:
            ok, x = q.get()
            if not ok:
                raise x
            if x is done:
                return
            yield x
    finally:
        stop.set()
        th.join()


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
    kfs = _as_keyframes(keyframes, info)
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
    lk = (_Patch if patch else _LK)(p, (tsize[1], tsize[0]))
    radius = _patch_radius(kfs, sx, sy, tsize, p)

    def new_state():
        return _PatchState(radius) if patch else _State()

    kf_frames = [k.frame for k in kfs]
    frames = sorted(set(range(start_frame, stop_frame, stride)) | set(kf_frames))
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
    tracks = {d: (np.full((m, _NJ, 2), np.nan), np.zeros((m, _NJ), bool), np.zeros((m, _NJ)))
              for d in ("fwd", "bwd")}
    lost_count = np.zeros(_NJ, np.int64)
    steps = 0
    buf = _FrameBuffer(n_buf, (tsize[1], tsize[0]), p.buffer_mb * 2 ** 20)
    from ..progress import QUIET
    bar = (progress or QUIET).stage("tracking", m + n_buf)
    tick = bar.__enter__()
    try:
        # ---- forward pass: stream the video once ---------------------------------------------
        state, prev, read = new_state(), None, 0
        xy, valid, cf = tracks["fwd"]
        from contextlib import closing  # the decoding thread stops when the pass ends, even on an error
        with closing(_prefetch(iter_frames(video_path, frames=frames, info=info),
                               lambda item: _prepare(item[1], tsize))) as decoded:
            for pos, gray in enumerate(decoded):
                if prev is not None:
                    lost_count += lk.step(prev, gray, state, frames[pos] - frames[pos - 1])
                    steps += 1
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

        # ---- backward pass: from the last keyframe down to the first frame, from the buffer ---
        recovered = state.recovered.copy() if patch else np.zeros(_NJ, np.int64)
        state, prev = new_state(), None
        xy, valid, cf = tracks["bwd"]
        for pos in range(n_buf - 1, -1, -1):
            gray = np.asarray(buf.data[pos])
            if prev is not None:
                lost_count += lk.step(prev, gray, state, frames[pos + 1] - frames[pos])
                steps += 1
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

    joints, mask, conf = _combine(frames, kfs, tracks, p.disagreement, sx, sy, return_conf=True)
    if patch:
        mask &= conf >= p.min_confidence
    grid = np.array([(f - start_frame) % stride == 0 for f in frames])
    joints, mask, conf = joints[grid], mask[grid], conf[grid]
    est = np.zeros(len(joints), bool)
    if patch and p.root_fallback:
        joints, mask, conf, est = _root_fallback(joints, mask, conf, info.fps / stride)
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
        recovered={nm: int(recovered[j]) for j, nm in enumerate(CUE_JOINT_NAMES)}, method=p.method)
    return cue, stats


def _combine(frames: list[int], kfs: list[Keyframe], tracks: dict, disagreement: float,
             sx: float, sy: float, return_conf: bool = False):
    """Blend the forward and backward tracks (module docstring); returns original-pixel joints
    ``(M, 10, 2)`` and the mask ``(M, 10)`` over ``frames`` (and, with ``return_conf``, the
    blended confidence ``(M, 10)``: 1 on keyframes; tracks given as ``(xy, ok)`` count 1 where ok)."""
    fwd, fwd_ok = tracks["fwd"][:2]
    bwd, bwd_ok = tracks["bwd"][:2]
    cf = tracks["fwd"][2] if len(tracks["fwd"]) > 2 else fwd_ok.astype(float)
    cb = tracks["bwd"][2] if len(tracks["bwd"]) > 2 else bwd_ok.astype(float)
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
    if not return_conf:
        return out, fwd_ok | bwd_ok | exact
    wf = w_fwd[..., 0]
    conf = np.where(both, wf * cf + (1.0 - wf) * cb, np.where(fwd_ok, cf, np.where(bwd_ok, cb, 0.0)))
    conf = np.where(apart & nearer_fwd, cf, np.where(apart & ~nearer_fwd, cb, conf))
    conf = np.where(exact, 1.0, conf)
    return out, fwd_ok | bwd_ok | exact, conf
