"""The patch tracker (``TrackerParams.method = "patch"``, the default): median flow around every point, the
DIS dense-flow fallback, the motion model, appearance checks and re-acquisition (see the docstring of
:mod:`anyact_runtime.vfe.tracking`)."""
from __future__ import annotations

import cv2
import numpy as np

from ..cue.keypoints import Keyframe
from ..motion.skeleton import CUE_JOINT_NAMES
from .point_tracker import PointState, PointTracker, unit_rows
from .tracker_params import TrackerParams

__all__ = ["PatchState", "PatchTracker", "patch_radius"]

_NJ = len(CUE_JOINT_NAMES)


class PatchState(PointState):
    """A pass of the patch tracker: ``PointState`` plus per joint a confidence, a coasting position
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
        self.off_age = np.full((_NJ, _NJ), np.inf)  # ... how many frames ago


class PatchTracker(PointTracker):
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
        t = unit_rows(self.patch(gray, pt).reshape(1, -1))
        return t if np.abs(t).sum() > 0 else None

    def score(self, gray: np.ndarray, pt: np.ndarray, state: PatchState, j: int) -> float:
        """Appearance: the best of the keyframe template and the recent one (``state.kf_score``
        keeps the keyframe template's, which gates refreshing the recent one)."""
        a = self.appearance(gray, pt, state.templates[j])
        state.kf_score[j] = a
        if state.recent[j] is not None:
            a = max(a, self.appearance(gray, pt, state.recent[j]))
        return a

    def scores(self, gray: np.ndarray, pts: np.ndarray, state: PatchState, js: np.ndarray) -> np.ndarray:
        """:meth:`score` of the joints ``js`` at ``pts`` (K, 2), the patches of all of them cut
        and normalised at once."""
        out = np.ones(len(js))
        if len(js) == 0:
            return out
        s, m = self.p.ncc_patch, self.p.ncc_search
        regions = np.stack([self.patch(gray, q, s + 2 * m) for q in pts])
        win = np.lib.stride_tricks.sliding_window_view(regions, (s, s), axis=(1, 2))
        unit = unit_rows(win.reshape(-1, s * s)).reshape(len(js), -1, s * s)
        for k, j in enumerate(js):
            a = 1.0 if state.templates[j] is None else float((state.templates[j] @ unit[k].T).max())
            state.kf_score[j] = a
            if state.recent[j] is not None:
                a = max(a, float((state.recent[j] @ unit[k].T).max()))
            out[k] = a
        return out

    def anchor(self, state: PatchState, j: int, gray: np.ndarray, pt: np.ndarray) -> None:
        super().anchor(state, j, gray, pt)
        # offsets to the joints clicked on the same keyframe (anchored just before): exact, and fresh
        now = np.flatnonzero(state.alive & (state.age == 0) & (state.conf >= 1.0) & (np.arange(_NJ) != j))
        state.off[j, now], state.off[now, j] = pt - state.pts[now], state.pts[now] - pt
        state.off_age[j, now] = state.off_age[now, j] = 0.0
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

    def step(self, img0: np.ndarray, img1: np.ndarray, state: PatchState, gap: float) -> np.ndarray:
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
        state.off_age += gap
        if sure.sum() >= 2:
            si = np.flatnonzero(sure)
            state.off[np.ix_(si, si)] = state.pts[si, None] - state.pts[None, si]
            state.off_age[np.ix_(si, si)] = 0.0
        body = np.median(moved[state.alive], axis=0) if state.alive.any() else None

        def from_others(j):
            votes = [state.pts[k] + state.off[j, k] for k in np.flatnonzero(sure)   # offsets seen lately only:
                     if k != j and state.off_age[j, k] <= p.offset_age]            # the body changes shape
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

    def _reacquire(self, gray: np.ndarray, state: PatchState, j: int) -> None:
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


def _weighted_medians(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Row-wise weighted median (as in :mod:`.root_fallback`) of ``x`` (K, G) with weights ``w`` (K, G) (entries of
    weight 0 do not count; every row needs some weight)."""
    o = np.argsort(x, axis=1)
    cw = np.cumsum(np.take_along_axis(w, o, axis=1), axis=1)
    at = np.argmax(cw >= 0.5 * cw[:, -1:], axis=1)
    return np.take_along_axis(x, o, axis=1)[np.arange(len(x)), at]


def patch_radius(kfs: list[Keyframe], sx: float, sy: float, tsize: tuple[int, int], p: TrackerParams) -> np.ndarray:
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

