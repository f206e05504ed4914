"""The sparse local 2D cue: file format, validation, resampling and the one normalisation.

(The rest of this module — the Cue type, .npz I/O, validation, resampling — is being written.)
"""
from __future__ import annotations

import numpy as np

from .skeleton import CUE_JOINT_NAMES

NUM_CUE_JOINTS = len(CUE_JOINT_NAMES)
CUE_FPS = 20.0


def normalize_cue_array(joints: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Root-anchor and globally scale a cue that is already at the model rate (20 fps).

    ``joints``: (N, 10, D) with D = 2 (image pixels, x right, y down) or 3 (metres);
    ``mask``: (N, 10) bool, True where the joint is observed.

    1. A frame whose root (joint 0) is masked cannot be made root-relative: every joint of that
       frame is masked.
    2. Per frame, the root is subtracted, so the root is 0 wherever it is valid.
    3. One global scale per sequence: all joints are divided by the mean L2 norm of the valid
       non-root joints over the whole sequence, so that mean becomes exactly 1.
    4. Masked joints are set to 0.

    Returns float32 joints (N, 10, D) and the (possibly reduced) bool mask. Raises ValueError if
    no non-root joint is valid anywhere (nothing to scale by).
    """
    joints = np.asarray(joints, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    if joints.ndim != 3 or joints.shape[1] != NUM_CUE_JOINTS or joints.shape[2] not in (2, 3):
        raise ValueError(f"cue joints must have shape (N, {NUM_CUE_JOINTS}, 2|3), got {joints.shape}")
    if mask.shape != joints.shape[:2]:
        raise ValueError(f"cue mask must have shape {joints.shape[:2]}, got {mask.shape}")
    mask = mask & mask[:, :1]
    valid = mask & np.isfinite(joints).all(-1)
    local = joints - np.where(valid[:, :1, None], joints[:, :1], 0.0)
    local = np.where(valid[..., None], local, 0.0)
    norms = np.linalg.norm(local[:, 1:], axis=-1)[valid[:, 1:]]
    if norms.size == 0:
        raise ValueError("cue has no valid non-root joint in any frame whose root is valid")
    scale = norms.mean()
    if not np.isfinite(scale) or scale <= 1e-9:
        raise ValueError("cue is degenerate: every valid joint coincides with the root")
    return (local / scale).astype(np.float32), valid
