"""`Motion`: the one motion type that crosses every boundary (training, export, runtime, CLI).

A Motion is a sequence of local joint rotations on the canonical skeleton plus the world
position of ``joint_Root`` per frame, in metres, at ``fps`` frames per second.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import BvhError
from . import skeleton as sk
from .bvh import BvhData, read_bvh, write_bvh
from .rotations import matrix_to_euler_zxy, matrix_to_quat, quat_slerp, quat_to_matrix

CM = 100.0  # BVH files are in centimetres


def forward_kinematics(rotations: np.ndarray, root_positions: np.ndarray,
                       offsets: np.ndarray = sk.OFFSETS, parents=sk.PARENTS) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (F, J, 3, 3) and positions (F, J, 3) from local rotations and the root."""
    f, j = rotations.shape[:2]
    wr = np.empty((f, j, 3, 3))
    wp = np.empty((f, j, 3))
    for k, p in enumerate(parents):
        if p < 0:
            wr[:, k] = rotations[:, k]
            wp[:, k] = root_positions
        else:
            wr[:, k] = wr[:, p] @ rotations[:, k]
            wp[:, k] = wp[:, p] + wr[:, p] @ offsets[k]
    return wr, wp


def local_rotations(world: np.ndarray, parents=sk.PARENTS) -> np.ndarray:
    """The inverse of :func:`forward_kinematics`' rotations: world rotations (F, J, 3, 3) -> local
    ones, ``R_j = W_parent^T W_j`` (the root keeps its world rotation)."""
    world = np.asarray(world, dtype=np.float64)
    up = np.array([max(p, 0) for p in parents])
    local = np.swapaxes(world[:, up], -1, -2) @ world
    roots = [k for k, p in enumerate(parents) if p < 0]
    local[:, roots] = world[:, roots]
    return local


@dataclass
class Motion:
    """rotations: (F, 22, 3, 3) local rotation matrices (joint frame -> parent frame);
    root_positions: (F, 3) world position of joint_Root in metres; fps: frames per second."""

    rotations: np.ndarray
    root_positions: np.ndarray
    fps: float
    skeleton_offsets: np.ndarray = field(default_factory=lambda: sk.OFFSETS.copy())

    def __post_init__(self) -> None:
        self.rotations = np.asarray(self.rotations, dtype=np.float64)
        self.root_positions = np.asarray(self.root_positions, dtype=np.float64)
        f = self.rotations.shape[0] if self.rotations.ndim == 4 else -1
        if self.rotations.shape != (f, sk.NUM_JOINTS, 3, 3) or f < 1:
            raise ValueError(f"Motion.rotations must be (F>=1, {sk.NUM_JOINTS}, 3, 3), got {self.rotations.shape}")
        if self.root_positions.shape != (f, 3):
            raise ValueError(f"Motion.root_positions must be ({f}, 3), got {self.root_positions.shape}")
        if not (np.isfinite(self.rotations).all() and np.isfinite(self.root_positions).all()):
            raise ValueError("Motion contains NaN or inf")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"Motion.fps must be positive, got {self.fps}")
        self.fps = float(self.fps)

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def seconds(self) -> float:
        return self.num_frames / self.fps

    def world(self) -> tuple[np.ndarray, np.ndarray]:
        return forward_kinematics(self.rotations, self.root_positions, self.skeleton_offsets)

    def joints(self) -> np.ndarray:
        """World joint positions (F, 22, 3) in metres."""
        return self.world()[1]

    # ---- conversions -------------------------------------------------------------------
    @classmethod
    def from_bvh_data(cls, data: BvhData, path: str | Path = "<bvh>") -> Motion:
        """Map any BVH with the canonical joint names onto the canonical skeleton.

        Each joint keeps its local rotation; joint_Root's and Hips' transforms are folded into
        one world Hips transform, so the canonical joint_Root has identity rotation and sits
        below the hips by the canonical Hips offset. Bone lengths become the canonical ones.
        """
        missing = [n for n in sk.JOINT_NAMES if n not in data.names]
        unknown = [n for n in data.names if n not in sk.JOINT_INDEX]
        if unknown:
            raise BvhError(f"{path}: unknown joint(s) {unknown}; expected the 22 canonical joints {list(sk.JOINT_NAMES)}")
        if missing:
            raise BvhError(f"{path}: missing joint(s) {missing}")
        for k, name in enumerate(data.names):
            p = data.parents[k]
            want = sk.PARENTS[sk.JOINT_INDEX[name]]
            if (p < 0 and want >= 0) or (p >= 0 and sk.JOINT_INDEX[data.names[p]] != want):
                raise BvhError(f"{path}: joint {name!r} has parent "
                               f"{data.names[p] if p >= 0 else None!r}, expected {sk.JOINT_NAMES[want] if want >= 0 else None!r}")
        local_r, _ = data.local_transforms()
        wr, wp = data.world_transforms()
        order = [data.names.index(n) for n in sk.JOINT_NAMES]
        rot = local_r[:, order].copy()
        rot[:, 0] = np.eye(3)
        hips = sk.JOINT_INDEX["Hips"]
        rot[:, hips] = wr[:, order[hips]]
        root = wp[:, order[hips]] / CM - sk.OFFSETS[hips]
        fps = 1.0 / data.frame_time
        if abs(fps - round(fps)) < 1e-3:  # "Frame Time: 0.0333333" means 30 fps
            fps = float(round(fps))
        return cls(rot, root, fps)

    @classmethod
    def load_bvh(cls, path: str | Path) -> Motion:
        return cls.from_bvh_data(read_bvh(path), path)

    def to_bvh_data(self) -> BvhData:
        """joint_Root: 6 channels (position in cm + ZXY rotation); every other joint: 3 ZXY channels."""
        eul = np.rad2deg(matrix_to_euler_zxy(self.rotations))  # (F, J, 3)
        eul = np.rad2deg(np.unwrap(np.deg2rad(eul), axis=0))   # continuous tracks, same rotations
        cols = [self.root_positions * CM] + [eul[:, k] for k in range(sk.NUM_JOINTS)]
        values = np.concatenate(cols, axis=1)
        channels = [["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]]
        channels += [["Zrotation", "Xrotation", "Yrotation"] for _ in range(sk.NUM_JOINTS - 1)]
        return BvhData(
            names=list(sk.JOINT_NAMES), parents=list(sk.PARENTS), offsets=self.skeleton_offsets * CM,
            channels=channels, end_sites={k: np.zeros(3) for k in sk.END_SITE_JOINTS},
            frame_time=1.0 / self.fps, values=values)

    def save_bvh(self, path: str | Path) -> None:
        write_bvh(path, self.to_bvh_data())

    # ---- time ------------------------------------------------------------------------
    def resample(self, fps: float) -> Motion:
        """Resample in time: output frame k at k/fps for every k with k/fps <= (F-1)/self.fps.

        Rotations are slerped, the root translation interpolated linearly.
        """
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"target fps must be positive, got {fps}")
        if abs(fps - self.fps) < 1e-9:
            return Motion(self.rotations.copy(), self.root_positions.copy(), self.fps, self.skeleton_offsets)
        duration = (self.num_frames - 1) / self.fps
        n = int(np.floor(duration * fps + 1e-6)) + 1
        src = np.arange(n) * (self.fps / fps)
        i0 = np.clip(np.floor(src + 1e-9).astype(int), 0, self.num_frames - 1)
        i1 = np.minimum(i0 + 1, self.num_frames - 1)
        w = np.clip(src - i0, 0.0, 1.0)
        q = matrix_to_quat(self.rotations)
        rot = quat_to_matrix(quat_slerp(q[i0], q[i1], w[:, None]))
        root = self.root_positions[i0] * (1 - w[:, None]) + self.root_positions[i1] * w[:, None]
        return Motion(rot, root, fps, self.skeleton_offsets)

    def slice(self, start: int, stop: int) -> Motion:
        return Motion(self.rotations[start:stop], self.root_positions[start:stop], self.fps, self.skeleton_offsets)

    def render(self, path, **kwargs):
        """Write a preview video/GIF of this motion; see :func:`anyact_runtime.render.preview.render`."""
        from ..render.preview import render
        return render(self, path, **kwargs)
