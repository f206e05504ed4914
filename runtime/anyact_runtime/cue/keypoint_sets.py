"""The learned heads' keypoint sets and their mapping to the 10 cue joints, in one place.

* ``COCO17``: the COCO person keypoints (human head), in COCO's order.
* ``AP10K``: the AP-10K animal keypoints (animal head), in AP-10K's order.

``to_cue(points, conf, kind)`` maps (F, 17, 2) detections and (F, 17) confidences to the cue's
10 joints (order of :data:`~anyact_runtime.motion.skeleton.CUE_JOINT_NAMES`) and a per-joint
confidence. Each cue joint is the confidence-weighted mean of its source keypoints; its
confidence is the *minimum* over the sources it needs (``all``) or the maximum over the ones it
can use (``any``):

=========  ==============================  ==============================
cue joint  COCO-17 (human)                 AP-10K (animal)
=========  ==============================  ==============================
root       mid of l_hip, r_hip (all)       mid of l_hip, r_hip (all)
head       nose, eyes, ears (any)          nose, eyes (any)
l_elbow    l_elbow                         l_elbow (front leg)
l_wrist    l_wrist                         l_front_paw
r_elbow    r_elbow                         r_elbow
r_wrist    r_wrist                         r_front_paw
l_knee     l_knee                          l_knee (hind leg)
l_ankle    l_ankle                         l_back_paw
r_knee     r_knee                          r_knee
r_ankle    r_ankle                         r_back_paw
=========  ==============================  ==============================

AP-10K's root of the tail is not used (its hips' midpoint is the root, as for a person); the
animal's neck is used as the head only when no face keypoint is confident (``fallback``).
"""
from __future__ import annotations

import numpy as np

from ..motion.skeleton import CUE_JOINT_NAMES

COCO17 = ("nose", "l_eye", "r_eye", "l_ear", "r_ear", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow",
          "l_wrist", "r_wrist", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle")
AP10K = ("l_eye", "r_eye", "nose", "neck", "tail_root", "l_shoulder", "l_elbow", "l_front_paw",
         "r_shoulder", "r_elbow", "r_front_paw", "l_hip", "l_knee", "l_back_paw", "r_hip", "r_knee",
         "r_back_paw")
KEYPOINT_SETS = {"human": COCO17, "animal": AP10K}

# left/right pairs, for horizontal-flip augmentation and mirrored predictions
FLIP_PAIRS = {
    "human": [(1, 2), (3, 4), (5, 6), (7, 8), (9, 10), (11, 12), (13, 14), (15, 16)],
    "animal": [(0, 1), (5, 8), (6, 9), (7, 10), (11, 14), (12, 15), (13, 16)],
}


def flip_permutation(kind: str) -> np.ndarray:
    """Index array mapping each keypoint of ``kind``'s set to its mirror (left <-> right): the
    keypoints of a mirrored image are ``kp[perm]`` with x mirrored."""
    perm = np.arange(len(KEYPOINT_SETS[kind]))
    for a, b in FLIP_PAIRS[kind]:
        perm[a], perm[b] = b, a
    return perm

# cue joint -> (rule, source keypoint names[, fallback names])
_MAPS = {
    "human": {"root": ("all", ("l_hip", "r_hip")), "head": ("any", ("nose", "l_eye", "r_eye", "l_ear", "r_ear")),
              "l_elbow": ("all", ("l_elbow",)), "l_wrist": ("all", ("l_wrist",)),
              "r_elbow": ("all", ("r_elbow",)), "r_wrist": ("all", ("r_wrist",)),
              "l_knee": ("all", ("l_knee",)), "l_ankle": ("all", ("l_ankle",)),
              "r_knee": ("all", ("r_knee",)), "r_ankle": ("all", ("r_ankle",))},
    "animal": {"root": ("all", ("l_hip", "r_hip")), "head": ("any", ("nose", "l_eye", "r_eye"), ("neck",)),
               "l_elbow": ("all", ("l_elbow",)), "l_wrist": ("all", ("l_front_paw",)),
               "r_elbow": ("all", ("r_elbow",)), "r_wrist": ("all", ("r_front_paw",)),
               "l_knee": ("all", ("l_knee",)), "l_ankle": ("all", ("l_back_paw",)),
               "r_knee": ("all", ("r_knee",)), "r_ankle": ("all", ("r_back_paw",))},
}
assert all(tuple(m) == CUE_JOINT_NAMES for m in _MAPS.values())


def _combine(points, conf, idx, rule, threshold):
    p, c = points[:, idx], conf[:, idx]
    if rule == "all":
        w = np.ones_like(c)
        out_c = c.min(axis=1)
    else:  # any: the confident ones, weighted by confidence
        w = np.where(c >= threshold, c, 0.0)
        out_c = c.max(axis=1)
    ws = w.sum(axis=1, keepdims=True)
    out_p = (p * w[..., None]).sum(axis=1) / np.where(ws > 0, ws, 1.0)
    return out_p, out_c


def to_cue(points: np.ndarray, conf: np.ndarray, kind: str, threshold: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(F, 17, 2) keypoints + (F, 17) confidences of head ``kind`` -> (F, 10, 2) cue joints and
    (F, 10) confidences (the caller thresholds them into the mask)."""
    if kind not in _MAPS:
        raise ValueError(f"unknown keypoint set {kind!r}; expected one of {sorted(_MAPS)}")
    names = KEYPOINT_SETS[kind]
    points, conf = np.asarray(points, np.float64), np.asarray(conf, np.float64)
    if points.ndim != 3 or points.shape[1:] != (len(names), 2) or conf.shape != points.shape[:2]:
        raise ValueError(f"expected ({len(names)}, 2) points and ({len(names)},) confidences per frame, got "
                         f"{points.shape} and {conf.shape}")
    out_p = np.zeros((len(points), len(CUE_JOINT_NAMES), 2))
    out_c = np.zeros((len(points), len(CUE_JOINT_NAMES)))
    for j, cue_name in enumerate(CUE_JOINT_NAMES):
        rule, src, *fallback = _MAPS[kind][cue_name]
        p, c = _combine(points, conf, [names.index(s) for s in src], rule, threshold)
        if fallback:
            fp, fc = _combine(points, conf, [names.index(s) for s in fallback[0]], "all", threshold)
            use = c < threshold
            p[use], c[use] = fp[use], fc[use]
        out_p[:, j], out_c[:, j] = p, c
    return out_p, out_c
