"""Rotation helpers in numpy: Euler <-> matrix, 6D, quaternions, yaw. Angles in radians."""
from __future__ import annotations

import math

import numpy as np

_AXES = {"X": 0, "Y": 1, "Z": 2}


def axis_rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about one principal axis by ``angle`` radians."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(c), np.zeros_like(c)
    if axis == "X":
        m = [one, zero, zero, zero, c, -s, zero, s, c]
    elif axis == "Y":
        m = [c, zero, s, zero, one, zero, -s, zero, c]
    elif axis == "Z":
        m = [c, -s, zero, s, c, zero, zero, zero, one]
    else:
        raise ValueError(f"unknown rotation axis {axis!r}")
    return np.stack(m, axis=-1).reshape(angle.shape + (3, 3))


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """BVH Euler angles (..., 3) in channel ``order`` (e.g. "ZXY") -> R = R_o0 @ R_o1 @ R_o2."""
    angles = np.asarray(angles, dtype=np.float64)
    out = axis_rotation(order[0], angles[..., 0])
    for k in (1, 2):
        out = out @ axis_rotation(order[k], angles[..., k])
    return out


def matrix_to_euler_zxy(m: np.ndarray) -> np.ndarray:
    """Inverse of ``euler_to_matrix(., "ZXY")``: (..., 3, 3) -> (..., 3) angles (z, x, y).

    R = Rz(a) Rx(b) Ry(c) has R[2,1] = sin b, R[0,1] = -sin a cos b, R[1,1] = cos a cos b,
    R[2,0] = -cos b sin c, R[2,2] = cos b cos c. At the gimbal lock (|cos b| ~ 0) c is set to 0.
    """
    m = np.asarray(m, dtype=np.float64)
    sb = np.clip(m[..., 2, 1], -1.0, 1.0)
    b = np.arcsin(sb)
    cb = np.sqrt(m[..., 0, 1] ** 2 + m[..., 1, 1] ** 2)
    regular = cb > 1e-9
    a = np.where(regular, np.arctan2(-m[..., 0, 1], m[..., 1, 1]), np.arctan2(m[..., 1, 0], m[..., 0, 0]))
    c = np.where(regular, np.arctan2(-m[..., 2, 0], m[..., 2, 2]), 0.0)
    return np.stack([a, b, c], axis=-1)


def matrix_to_rot6d(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6): the first two columns (Zhou et al. 2019), column-major."""
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def rot6d_to_matrix(d6: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt; exact inverse of matrix_to_rot6d on rotations."""
    d6 = np.asarray(d6, dtype=np.float64)
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / np.linalg.norm(a1, axis=-1, keepdims=True).clip(1e-12)
    a2 = a2 - (b1 * a2).sum(-1, keepdims=True) * b1
    b2 = a2 / np.linalg.norm(a2, axis=-1, keepdims=True).clip(1e-12)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> unit quaternions (..., 4) as (w, x, y, z), numerically robust."""
    m = np.asarray(m, dtype=np.float64)
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = np.stack([
        np.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                  m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]], -1),
        np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0],
                  1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], m[..., 1, 2] + m[..., 2, 1]], -1),
        np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0],
                  m[..., 1, 2] + m[..., 2, 1], 1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2]], -1),
    ], axis=-2)  # (..., 4, 4): candidate k is large in component k
    diag = np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
         2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
         2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]
    return np.stack(m, axis=-1).reshape(q.shape[:-1] + (3, 3))


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (..., 4) with weights t (broadcast to (...))."""
    dot = (q0 * q1).sum(-1)
    q1 = np.where(dot[..., None] < 0, -q1, q1)
    dot = np.abs(dot).clip(-1.0, 1.0)
    t = np.broadcast_to(np.asarray(t, dtype=np.float64), dot.shape)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-8
    w0 = np.where(small, 1 - t, np.sin((1 - t) * theta) / np.where(small, 1, sin))
    w1 = np.where(small, t, np.sin(t * theta) / np.where(small, 1, sin))
    q = w0[..., None] * q0 + w1[..., None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def yaw_matrix(theta: np.ndarray) -> np.ndarray:
    """Rotation about +y by theta: maps +z to (sin theta, 0, cos theta)."""
    return axis_rotation("Y", theta)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The shortest rotations (..., 3, 3) that turn directions ``a`` into ``b`` (both (..., 3), any
    non-zero length). Opposite directions turn by 180 degrees about an axis perpendicular to ``a``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True).clip(1e-12)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True).clip(1e-12)
    a, b = np.broadcast_arrays(a, b)
    v = np.cross(a, b)
    c = (a * b).sum(-1)
    # Rodrigues with k = v / |v|, sin = |v|, cos = c:  R = I + [v]x + [v]x^2 / (1 + c)
    vx = np.zeros(a.shape[:-1] + (3, 3))
    vx[..., 0, 1], vx[..., 0, 2] = -v[..., 2], v[..., 1]
    vx[..., 1, 0], vx[..., 1, 2] = v[..., 2], -v[..., 0]
    vx[..., 2, 0], vx[..., 2, 1] = -v[..., 1], v[..., 0]
    opposite = c < -1.0 + 1e-9
    out = np.eye(3) + vx + (vx @ vx) / np.where(opposite, 1.0, 1.0 + c)[..., None, None]
    if np.any(opposite):
        aa = a[opposite]
        # any axis perpendicular to a: cross with the coordinate axis least aligned with it
        helper = np.eye(3)[np.argmin(np.abs(aa), axis=-1)]
        k = np.cross(aa, helper)
        k /= np.linalg.norm(k, axis=-1, keepdims=True)
        out[opposite] = 2.0 * k[..., :, None] * k[..., None, :] - np.eye(3)  # 180 degrees about k
    return out


def unit_vector(v: np.ndarray) -> np.ndarray:
    """One 3-vector scaled to unit length (float64; a zero vector stays ~0)."""
    v = np.asarray(v, dtype=np.float64)
    return v / max(float(np.linalg.norm(v)), 1e-12)


def cross3(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (much cheaper than np.cross for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]], dtype=np.float64)


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` about the 3-vector ``axis`` (any length) by ``angle`` radians,
    right hand (Rodrigues); for batches of principal-axis turns see :func:`axis_rotation`."""
    k = unit_vector(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def frame_from_z(d: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector along ``d``."""
    z = unit_vector(d)
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = unit_vector(cross3(helper, z))
    return np.stack([x, cross3(z, x), z], axis=1)


def frame_from_lateral_up(lat: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation with columns (lateral, up, forward) from an approximate lateral and up direction:
    up is kept, lateral is orthogonalised, forward = lateral x up (+z when lateral = +x, up = +y)."""
    up = unit_vector(up)
    lat = unit_vector(lat - np.dot(lat, up) * up)
    return np.stack([lat, up, cross3(lat, up)], axis=1)
