"""Per-frame motion features (HumanML3D / SnapMoGen spirit) and their exact decoding.

Layout of one frame (D = 257), every length in metres, every velocity per frame:

====================  =====  =====================================================================
slice                 size   meaning
====================  =====  =====================================================================
[0]                   1      root yaw velocity  theta[t+1] - theta[t]  (rad / frame)
[1:3]                 2      root planar velocity (x, z) in the facing frame of frame t (m / frame)
[3]                   1      root height: world y of Hips (m)
[4:130]               126    6D local rotations of joints 1..21 (Hips: in the facing frame)
[130:190]             60     positions of joints 2..21 relative to Hips, facing frame (x, z),
                             y absolute (m)
[190:253]             63     velocities of joints 1..21, p[t+1] - p[t] in the facing frame of t
[253:257]             4      foot contacts Foot_L, Toes_L, Foot_R, Toes_R (0/1)
====================  =====  =====================================================================

The facing angle theta is the yaw of the body's forward direction (the horizontal vector
perpendicular to the averaged hip and shoulder left-right axes); theta = 0 faces +z. The last
frame's velocities repeat the previous frame's (they are never used to decode).

Decoding uses only the root channels and the rotations: integrate the yaw and the planar
velocity from a start (x, z, theta) — (0, 0, 0) by default, or the true start — then forward
kinematics. It is exact up to floating point: the redundant positions, velocities and contacts
are there for learning (and losses), not for decoding.
"""
from __future__ import annotations

import numpy as np

from . import skeleton as sk
from .motion import Motion
from .rotations import matrix_to_rot6d, rot6d_to_matrix, yaw_matrix

FEATURE_DIM = 257
FPS = 20.0
SL_YAW = slice(0, 1)
SL_VEL = slice(1, 3)
SL_HEIGHT = slice(3, 4)
SL_ROT = slice(4, 130)
SL_POS = slice(130, 190)
SL_JVEL = slice(190, 253)
SL_CONTACT = slice(253, 257)

HIPS = sk.JOINT_INDEX["Hips"]
CONTACT_SPEED = 0.5    # m/s: a foot joint slower than this ...
CONTACT_HEIGHT = 0.05  # m:   ... and within this of its lowest height in the take is in contact


def facing_angles(joints: np.ndarray) -> np.ndarray:
    """Yaw theta (F,) of the body forward direction from world joints (F, 22, 3), unwrapped."""
    j = sk.JOINT_INDEX
    across = (joints[:, j["UpperLeg_L"]] - joints[:, j["UpperLeg_R"]]) + (joints[:, j["UpperArm_L"]] - joints[:, j["UpperArm_R"]])
    fwd_x, fwd_z = -across[:, 2], across[:, 0]  # cross(across, up)
    return np.unwrap(np.arctan2(fwd_x, fwd_z))


def _to_facing(vec: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rotate world vectors (F, ..., 3) into the facing frame of each frame (inverse yaw)."""
    rinv = np.swapaxes(yaw_matrix(theta), -1, -2)
    return np.einsum("fab,f...b->f...a", rinv, vec)


def foot_contacts(joints: np.ndarray, fps: float) -> np.ndarray:
    feet = joints[:, list(sk.FOOT_JOINTS)]
    vel = np.zeros(feet.shape[:2])
    if len(feet) > 1:
        v = np.linalg.norm(np.diff(feet, axis=0), axis=-1) * fps
        vel = np.concatenate([v, v[-1:]], axis=0)
    h = feet[..., 1] - feet[..., 1].min(axis=0, keepdims=True)
    return ((vel < CONTACT_SPEED) & (h < CONTACT_HEIGHT)).astype(np.float64)


def motion_to_features(motion: Motion) -> np.ndarray:
    """(F, 257) float64 features of a motion (any fps; the model uses 20 fps). Needs F >= 2."""
    if motion.num_frames < 2:
        raise ValueError(f"features need at least 2 frames, got {motion.num_frames}")
    wr, wp = motion.world()
    theta = facing_angles(wp)
    f = motion.num_frames
    dtheta = np.diff(theta)
    dtheta = np.concatenate([dtheta, dtheta[-1:]])
    hips = wp[:, HIPS]
    dp = np.diff(hips, axis=0)
    dp = np.concatenate([dp, dp[-1:]], axis=0)
    vel = _to_facing(dp, theta)[:, [0, 2]]
    rot = motion.rotations[:, 1:].copy()
    rot[:, 0] = np.swapaxes(yaw_matrix(theta), -1, -2) @ wr[:, HIPS]
    rel = wp[:, 2:] - hips[:, None] * np.array([1.0, 0.0, 1.0])
    pos = _to_facing(rel, theta)
    jv = np.diff(wp[:, 1:], axis=0)
    jv = _to_facing(np.concatenate([jv, jv[-1:]], axis=0), theta)
    return np.concatenate([
        dtheta[:, None], vel, hips[:, 1:2], matrix_to_rot6d(rot).reshape(f, -1),
        pos.reshape(f, -1), jv.reshape(f, -1), foot_contacts(wp, motion.fps)], axis=1)


def motion_start(motion: Motion) -> np.ndarray:
    """The (x, z, theta) of frame 0 that `features_to_motion` needs to put the motion back."""
    wp = motion.joints()
    return np.array([wp[0, HIPS, 0], wp[0, HIPS, 2], facing_angles(wp[:1])[0]])


def features_to_motion(features: np.ndarray, fps: float = FPS, start=(0.0, 0.0, 0.0)) -> Motion:
    """Exact inverse of `motion_to_features` (up to the start pose). features: (F, 257)."""
    feats = np.asarray(features, dtype=np.float64)
    if feats.ndim != 2 or feats.shape[1] != FEATURE_DIM:
        raise ValueError(f"features must be (F, {FEATURE_DIM}), got {feats.shape}")
    if not np.isfinite(feats).all():
        raise ValueError("features contain NaN or inf")
    f = feats.shape[0]
    x0, z0, th0 = (float(v) for v in start)
    theta = th0 + np.concatenate([[0.0], np.cumsum(feats[:-1, 0])])
    ry = yaw_matrix(theta)
    v = np.zeros((f, 3))
    v[:, 0], v[:, 2] = feats[:, 1], feats[:, 2]
    step = np.einsum("fab,fb->fa", ry, v)
    hips = np.zeros((f, 3))
    hips[:, 0] = x0 + np.concatenate([[0.0], np.cumsum(step[:-1, 0])])
    hips[:, 2] = z0 + np.concatenate([[0.0], np.cumsum(step[:-1, 2])])
    hips[:, 1] = feats[:, 3]
    rot = np.empty((f, sk.NUM_JOINTS, 3, 3))
    rot[:, 0] = np.eye(3)
    rot[:, 1:] = rot6d_to_matrix(feats[:, SL_ROT].reshape(f, sk.NUM_JOINTS - 1, 6))
    rot[:, 1] = ry @ rot[:, 1]
    root = hips - sk.OFFSETS[HIPS]
    return Motion(rot, root, fps)
