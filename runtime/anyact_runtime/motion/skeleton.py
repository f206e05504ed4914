"""The canonical 22-joint skeleton every AnyAct motion lives on.

It is the Bandai-Namco Research Motion Dataset hierarchy with its joint names. All takes of
that dataset share one skeleton (their per-joint position channels are constant and equal the
values below to 1e-6 cm); the offsets here are the per-joint medians over the data, in
**metres** (the BVH files store centimetres; :mod:`anyact_runtime.motion.bvh` converts).

Conventions, stated once for the whole project:

* units: metres inside the runtime and training; BVH files are written in centimetres;
* axes: y up, a character at rest faces +z with its left side towards +x;
* rotations: ``R_local[j]`` maps vectors of joint ``j``'s frame into its parent's frame;
  BVH Euler channels are ``Zrotation Xrotation Yrotation``, i.e. ``R = Rz @ Rx @ Ry``.

``joint_Root`` is the hierarchy root: a ground-level point below the hips that carries the
global translation; ``Hips`` hangs off it at a fixed height and carries the pelvis rotation.
"""
from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "joint_Root", "Hips", "Spine", "Chest", "Neck", "Head",
    "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L",
    "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R",
    "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L",
    "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R",
)
NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

PARENTS: tuple[int, ...] = (
    -1, 0, 1, 2, 3, 4,
    3, 6, 7, 8,
    3, 10, 11, 12,
    1, 14, 15, 16,
    1, 18, 19, 20,
)

# Median offsets over the dataset, centimetres (converted to metres below).
_OFFSETS_CM = np.array([
    [0.0, 0.0, 0.0],            # joint_Root
    [0.0, 90.7983, 0.0],        # Hips (fixed height above joint_Root)
    [15.7357, 0.0, 0.0],        # Spine
    [8.98455, -0.406207, 0.0],  # Chest
    [16.3773, 0.0, 0.0],        # Neck
    [6.45672, 0.0, 0.0],        # Head
    [12.9942, -0.242716, 4.98039],   # Shoulder_L
    [5.34809, 0.0, 0.0],        # UpperArm_L
    [24.3286, 0.0, 0.0],        # LowerArm_L
    [22.2916, 0.0, 0.0],        # Hand_L
    [12.9945, -0.242716, -4.98039],  # Shoulder_R
    [-5.34813, 0.0, 0.0],       # UpperArm_R
    [-24.3289, 0.0, 0.0],       # LowerArm_R
    [-22.2915, 0.0, 0.0],       # Hand_R
    [-2.19248, -6.46944, 0.0],  # UpperLeg_L
    [39.0811, 0.0, 0.0],        # LowerLeg_L
    [40.9854, 0.0, 0.0],        # Foot_L
    [11.7543, 0.0, 0.0],        # Toes_L
    [-2.19251, 6.46944, 0.0],   # UpperLeg_R
    [-39.0811, 0.0, 0.0],       # LowerLeg_R
    [-40.9854, 0.0, 0.0],       # Foot_R
    [-11.7543, 0.0, 0.0],       # Toes_R
], dtype=np.float64)
OFFSETS: np.ndarray = _OFFSETS_CM / 100.0
OFFSETS.setflags(write=False)

# Joints that end a chain get an End Site in BVH files (zero offset, as in the source data).
END_SITE_JOINTS = tuple(i for i in range(NUM_JOINTS) if i not in PARENTS)

FOOT_JOINTS = (JOINT_INDEX["Foot_L"], JOINT_INDEX["Toes_L"], JOINT_INDEX["Foot_R"], JOINT_INDEX["Toes_R"])

# The sparse cue: 10 joints in 5 parts, in this fixed order.
CUE_JOINT_NAMES: tuple[str, ...] = (
    "root", "head", "l_elbow", "l_wrist", "r_elbow", "r_wrist", "l_knee", "l_ankle", "r_knee", "r_ankle",
)
CUE_SKELETON_JOINTS: tuple[str, ...] = (
    "Hips", "Head", "LowerArm_L", "Hand_L", "LowerArm_R", "Hand_R", "LowerLeg_L", "Foot_L", "LowerLeg_R", "Foot_R",
)
CUE_JOINT_INDICES: tuple[int, ...] = tuple(JOINT_INDEX[n] for n in CUE_SKELETON_JOINTS)
CUE_PARTS: dict[str, tuple[int, ...]] = {  # indices into the 10 cue joints
    "root_head": (0, 1),
    "left_arm": (2, 3),
    "right_arm": (4, 5),
    "left_leg": (6, 7),
    "right_leg": (8, 9),
}
# Left/right swap of the 10 cue joints (for mirroring).
CUE_MIRROR: tuple[int, ...] = (0, 1, 4, 5, 2, 3, 8, 9, 6, 7)


def children(j: int) -> list[int]:
    return [i for i, p in enumerate(PARENTS) if p == j]
