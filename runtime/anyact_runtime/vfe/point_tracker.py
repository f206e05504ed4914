"""The single-pixel LK tracker of issue 5 (``TrackerParams.method = "point"``): the tracks of one pass and
one tracking step (see the docstring of :mod:`anyact_runtime.vfe.tracking`); the patch tracker builds on it."""
from __future__ import annotations

import cv2
import numpy as np

from ..motion.skeleton import CUE_JOINT_NAMES
from .tracker_params import TrackerParams

__all__ = ["PointState", "PointTracker", "unit_rows"]

_NJ = len(CUE_JOINT_NAMES)
_ANGLES = tuple(range(0, 360, 15))


def unit_rows(x: np.ndarray) -> np.ndarray:
    """Rows of ``x`` made zero-mean and unit-norm; flat rows become 0 (they correlate with
    nothing)."""
    x = x.astype(np.float32)
    x = x - x.mean(axis=1, keepdims=True)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return np.where(n > 1e-3 * np.sqrt(x.shape[1]), x / np.maximum(n, 1e-12), 0.0)


class PointState:
    """The tracks of one pass: positions (tracking px, OpenCV convention), velocities (px per
    frame), alive flags, keyframe appearance templates and the running appearance score."""

    def __init__(self):
        self.pts = np.zeros((_NJ, 2))
        self.vel = np.zeros((_NJ, 2))
        self.alive = np.zeros(_NJ, bool)
        self.templates: list = [None] * _NJ
        self.score = np.ones(_NJ)


class PointTracker:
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
        t = unit_rows(np.stack(rows))
        return t if np.abs(t).sum() > 0 else None

    def appearance(self, gray: np.ndarray, pt: np.ndarray, template: np.ndarray | None) -> float:
        """Best normalised cross-correlation of the patch at ``pt`` with the keyframe patch over
        its rotations and shifts of up to ``ncc_search`` px (1 if the keyframe patch was flat)."""
        if template is None:
            return 1.0
        s, m = self.p.ncc_patch, self.p.ncc_search
        region = self.patch(gray, pt, s + 2 * m)
        win = np.lib.stride_tricks.sliding_window_view(region, (s, s)).reshape(-1, s * s)
        return float((template @ unit_rows(win).T).max())

    def anchor(self, state: PointState, j: int, gray: np.ndarray, pt: np.ndarray) -> None:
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

    def step(self, img0: np.ndarray, img1: np.ndarray, state: PointState, gap: float) -> np.ndarray:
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
