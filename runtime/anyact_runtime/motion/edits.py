"""Edits on a Motion (pure functions: a new Motion is returned, the input is untouched).

They act on the motion's rotations and root, so the edited motion writes to BVH like any other.

* :func:`scale_jump` — scale the root's vertical offset above its grounded height;
* :func:`spread_arms` — rotate both shoulders about the body's forward axis, mirrored;
* :func:`follow_path` — a **post-hoc** root trajectory override along planar waypoints.
"""
from __future__ import annotations

import numpy as np

from ..errors import AnyActError
from . import skeleton as sk
from .features import facing_angles
from .motion import Motion
from .rotations import axis_rotation, yaw_matrix

GROUND_TOLERANCE = 0.05  # m: a frame is grounded when its lowest foot joint is this close to y = 0


def _copy(m: Motion, rotations=None, root=None) -> Motion:
    return Motion(m.rotations.copy() if rotations is None else rotations,
                  m.root_positions.copy() if root is None else root, m.fps, m.skeleton_offsets)


def grounded_root_height(m: Motion) -> float:
    """The root's height when standing: its median over the frames whose lowest foot joint is
    within GROUND_TOLERANCE of the floor (all frames' minimum if there are none)."""
    j = m.joints()
    lowest = j[:, list(sk.FOOT_JOINTS), 1].min(axis=1)
    y = m.root_positions[:, 1]
    grounded = lowest < lowest.min() + GROUND_TOLERANCE
    return float(np.median(y[grounded])) if grounded.any() else float(y.min())


def scale_jump(m: Motion, factor: float) -> Motion:
    """Jump height: the root's offset above its grounded height is multiplied by `factor`
    (offsets below it — crouches — are kept). factor 1 changes nothing, 2 doubles the apex."""
    if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not np.isfinite(factor) or not 0 <= factor <= 10:
        raise AnyActError(f"jump height factor must be a number in [0, 10], got {factor!r}")
    base = grounded_root_height(m)
    root = m.root_positions.copy()
    up = np.maximum(root[:, 1] - base, 0.0)
    root[:, 1] = root[:, 1] - up + factor * up
    return _copy(m, root=root)


def spread_arms(m: Motion, degrees: float) -> Motion:
    """Arm spread: both shoulders rotate about the body's forward axis (through each shoulder
    joint) by `degrees`, mirrored so that positive values lift both arms away from the body."""
    if isinstance(degrees, bool) or not isinstance(degrees, (int, float)) or not np.isfinite(degrees) or abs(degrees) > 180:
        raise AnyActError(f"arm spread must be an angle in degrees within [-180, 180], got {degrees!r}")
    wr, wp = m.world()
    theta = facing_angles(wp)
    rot = m.rotations.copy()
    for name, sign in (("Shoulder_L", 1.0), ("Shoulder_R", -1.0)):
        k = sk.JOINT_INDEX[name]
        parent = sk.PARENTS[k]
        # rotation about the world forward axis = yaw . Rz(angle) . yaw^T (forward of yaw 0 is +z)
        roll = axis_rotation("Z", np.full(len(theta), sign * np.deg2rad(degrees)))
        a = yaw_matrix(theta) @ roll @ np.swapaxes(yaw_matrix(theta), -1, -2)
        pw = wr[:, parent]
        rot[:, k] = np.swapaxes(pw, -1, -2) @ a @ pw @ m.rotations[:, k]
    return _copy(m, rotations=rot)


def follow_path(m: Motion, waypoints) -> Motion:
    """Post-hoc root trajectory override (not MaskControl-style guided generation).

    `waypoints`: (K >= 2, 2) planar (x, z) points in metres. The root keeps its own travelled
    distance per frame (so the gait's speed, and with it the foot timing, is unchanged) but
    moves along the polyline through the waypoints, its facing turned with the path's tangent
    (the body's offset from its original heading is kept). Past the path's end the root stops
    at the last waypoint. Feet may slide where the path curves more than the original did."""
    w = np.asarray(waypoints, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 2 or len(w) < 2 or not np.isfinite(w).all():
        raise AnyActError(f"waypoints must be a list of >= 2 finite [x, z] pairs (metres), got shape {w.shape}")
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    if (seg < 1e-6).any():
        raise AnyActError("waypoints must not repeat (two consecutive points coincide)")
    wr, wp = m.world()
    hips = wp[:, sk.JOINT_INDEX["Hips"]]
    step = np.linalg.norm(np.diff(hips[:, [0, 2]], axis=0), axis=1)
    dist = np.concatenate([[0.0], np.cumsum(step)])
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    d = np.clip(dist, 0.0, cum[-1])
    i = np.clip(np.searchsorted(cum, d, side="right") - 1, 0, len(seg) - 1)
    t = (d - cum[i]) / seg[i]
    pos = w[i] + (w[i + 1] - w[i]) * t[:, None]
    tangent = (w[i + 1] - w[i]) / seg[i][:, None]
    path_yaw = np.arctan2(tangent[:, 0], tangent[:, 1])
    # the original travel direction per frame (smoothed heading of the root's own path)
    theta = facing_angles(wp)
    orig_dir = np.full(len(hips), theta[0])
    if dist[-1] > 1e-3:
        v = np.gradient(hips[:, [0, 2]], axis=0)
        kernel = np.ones(9) / 9.0  # smooth away the gait's sway before taking directions
        v = np.stack([np.convolve(np.pad(v[:, c], 4, mode="edge"), kernel, mode="valid") for c in (0, 1)], axis=1)
        moving = np.linalg.norm(v, axis=1) > 1e-4
        orig_dir = np.unwrap(np.where(moving, np.arctan2(v[:, 0], v[:, 1]), theta))
    delta = np.unwrap(path_yaw) - orig_dir
    rot = m.rotations.copy()
    hip = sk.JOINT_INDEX["Hips"]
    r0 = m.rotations[:, 0]
    rot[:, hip] = np.swapaxes(r0, -1, -2) @ yaw_matrix(delta) @ wr[:, hip]
    root = m.root_positions.copy()
    root[:, 0] = pos[:, 0] - (hips[:, 0] - m.root_positions[:, 0])
    root[:, 2] = pos[:, 1] - (hips[:, 2] - m.root_positions[:, 2])
    return _copy(m, rotations=rot, root=root)
