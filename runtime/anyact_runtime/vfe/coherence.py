"""Path A's coherence gate: joints that have left the character are masked (``TrackerParams.coherence_gate``).

On real footage a patch track can jump to another object and be tracked there confidently: on
the walkway dog, from frame-0 clicks, the tracked joints spread over 600 px of the frame (the dog
and the woman beside it) while the clicked dog spans 220 px. A character does not grow that much
between two keyframes, so the spread itself says that some joints are wrong, even where each
track is confident.

Per frame, the tracked joints are compared with the extent of the clicks: the diagonal of the
bounding box of the nearest keyframe's clicked points (keyframes with at least two). Where the
tracked joints' box is larger than ``factor`` x that, the most confident group of joints whose box
fits is kept (the largest sum of confidences; on a tie the group with the root) and the others are
masked. The clicks themselves are never masked, and frames with no keyframe extent are left alone.
A character that really does grow more than ``factor`` times between keyframes (walking up to the
camera) loses its outer joints there, and the honesty report asks for a keyframe: the cue says
"not tracked" rather than a wrong place.
"""
from __future__ import annotations

import itertools

import numpy as np

from ..cue.keypoints import Keyframe
from ..motion.skeleton import CUE_JOINT_NAMES
from .anchor import box_diagonal

__all__ = ["keyframe_extents", "coherence_gate"]

_NJ = len(CUE_JOINT_NAMES)
# every non-empty group of the 10 joints, as a (1023, 10) bool table; the root (index 0) breaks ties
_GROUPS = np.array(list(itertools.product((False, True), repeat=_NJ))[1:], bool)


def keyframe_extents(frames: list[int], kfs: list[Keyframe]) -> np.ndarray:
    """(M,) the clicked extent (bounding-box diagonal, pixels) of the nearest keyframe with at least
    two clicked points, for each of ``frames``; NaN with no such keyframe."""
    ref = [(k.frame, box_diagonal(list(k.points.values()))) for k in kfs if len(k.points) >= 2]
    if not ref:
        return np.full(len(frames), np.nan)
    at = np.array([f for f, _ in ref], float)
    ext = np.array([e for _, e in ref])
    near = np.abs(np.asarray(frames, float)[:, None] - at[None]).argmin(1)
    return ext[near]


def coherence_gate(joints: np.ndarray, mask: np.ndarray, conf: np.ndarray, extent: np.ndarray, factor: float,
                   keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mask the joints outside the most confident group that fits in ``factor * extent`` (module
    docstring). ``joints`` (M, 10, 2), ``mask`` / ``conf`` (M, 10), ``extent`` (M,) (NaN: no gate
    there), ``keep`` (M, 10) bool entries never masked (the clicks). Returns the new mask and the
    (M, 10) bool of the entries it masked."""
    if not factor > 0:
        raise ValueError(f"the coherence gate's factor must be > 0, got {factor}")
    joints, mask, conf = np.asarray(joints, np.float64), np.asarray(mask, bool), np.asarray(conf, np.float64)
    keep = np.zeros_like(mask) if keep is None else np.asarray(keep, bool)
    out = mask.copy()
    gated = np.zeros_like(mask)
    for i in range(len(joints)):
        v = mask[i]
        if not np.isfinite(extent[i]) or v.sum() < 2:
            continue
        p = joints[i, v]
        limit = factor * extent[i]
        if box_diagonal(p) <= limit:
            continue
        full = _GROUPS[(~_GROUPS[:, ~v]).all(1) & _GROUPS[:, keep[i] & v].all(1)]  # groups of valid joints with the clicks
        groups = full[:, v]
        lo = np.where(groups[..., None], p[None], np.inf).min(1)
        hi = np.where(groups[..., None], p[None], -np.inf).max(1)
        fits = np.hypot(*(hi - lo).T) <= limit
        if not fits.any():  # even the clicks alone do not fit: leave the frame to them
            fits = groups.sum(1) == groups.sum(1).min()
        score = groups @ np.maximum(conf[i, v], 1e-3) + 1e-6 * full[:, 0]
        best = groups[np.flatnonzero(fits)[np.argmax(score[fits])]]
        drop = np.flatnonzero(v)[~best]
        out[i, drop] = False
        gated[i, drop] = True
    return out, gated
