"""Path A's root fallback: a lost root estimated from the other joints' tracks (``TrackerParams.root_fallback``)."""
from __future__ import annotations

import numpy as np

from ..motion.skeleton import CUE_JOINT_NAMES

__all__ = ["root_fallback"]

_NJ = len(CUE_JOINT_NAMES)


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    o = np.argsort(x)
    cw = np.cumsum(w[o])
    return float(x[o][np.searchsorted(cw, 0.5 * cw[-1])])


def root_fallback(joints: np.ndarray, mask: np.ndarray, conf: np.ndarray, fps: float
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


