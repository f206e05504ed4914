"""The condition channel layout, defined once: what the cue adapters read per motion frame.

* ``local2d`` (:data:`LOCAL2D_DIM` = 30): the 10 cue joints' normalised image ``(x, y)`` (order of
  :data:`~anyact_runtime.motion.skeleton.CUE_JOINT_NAMES`, from :func:`~anyact_runtime.cue.cue.normalized`),
  then their 10 mask flags: the 2D-LA input, and the cue graph's ``cue`` input at run time;
* ``local3d`` (:data:`LOCAL3D_DIM` = 40): the 10 joints root-anchored in 3D and globally L2-normalised
  (:func:`~anyact_runtime.cue.cue.normalize_local_3d`), then their mask flags: the 3D-LA input;
* ``global`` (:data:`GLOBAL_DIM` = 5): root planar position x, z, root height, yaw sin, cos: the 3D-GA input.

:data:`TOKEN_STRIDE`: motion frames per token (the tokenizer's temporal downsampling, ``2 ** down_t``;
the shipped card states it as ``config.downsample``): a cue is cropped to whole tokens.
"""
from __future__ import annotations

import numpy as np

from ..motion.skeleton import CUE_JOINT_NAMES

NUM_CUE_JOINTS = len(CUE_JOINT_NAMES)  # 10
LOCAL2D_DIM = NUM_CUE_JOINTS * 2 + NUM_CUE_JOINTS  # 30
LOCAL3D_DIM = NUM_CUE_JOINTS * 3 + NUM_CUE_JOINTS  # 40
GLOBAL_DIM = 5
CONDITION_DIMS = {"local3d": LOCAL3D_DIM, "local2d": LOCAL2D_DIM, "global": GLOBAL_DIM}
TOKEN_STRIDE = 4


def whole_tokens(frames: int) -> int:
    """The frame count cropped to whole tokens (a multiple of :data:`TOKEN_STRIDE`)."""
    return frames // TOKEN_STRIDE * TOKEN_STRIDE


def condition_rows(points: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``(F, 10, d)`` normalised joints and ``(F, 10)`` mask -> the ``(F, 10 d + 10)`` rows of the
    layout above (``d = 2``: local2d, ``d = 3``: local3d): the points flattened, then the mask."""
    f = len(points)
    return np.concatenate([points.reshape(f, -1), mask.astype(np.float32)], axis=1)
