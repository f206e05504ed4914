"""Source motion capture on *any* skeleton: BVH (any hierarchy) and ASF/AMC (Acclaim, CMU/HDM05).

Both readers return a :class:`SourceTake`: joint names and parents (parents before children),
rest offsets in metres, per-frame local rotation matrices, the root's translation in metres and
the frame rate. ``retarget.retarget`` maps a SourceTake onto the 22-joint skeleton.

Conventions (the same as the rest of the project): ``rotations[f, j]`` maps vectors of joint
``j``'s frame into its parent's frame; a joint's world position is its parent's world position
plus the parent's world rotation applied to the joint's local offset; metres, y up.

* BVH: parsed by :mod:`anyact_runtime.motion.bvh` (any channel count and Euler order per joint, End
  Sites, position channels on non-root joints, which replace that joint's OFFSET for the frame).
  The file's unit is not stored in the file: ``units_to_m`` says it (0.01: centimetres, as in
  every BVH here). A z-up file can be turned y-up with ``up="z"``.
* ASF/AMC: ``:units`` ``length L`` means file lengths (bone lengths and root translations) are in
  units of 1/L inches, the Acclaim/CMU convention (HDM05: ``length 0.45``); ``angle deg|rad``.
  Each bone becomes a joint at the bone's *start* (its parent bone's end), so the joint named
  ``lfemur`` is the hip joint and rotates the thigh. With a bone's ``axis`` rotation C (Euler
  angles in the axis' order, first letter applied first) and the frame's dof rotation M (the
  ``dof`` values in their listed order, first applied first), the local rotation is
  ``C M C^-1``: joint frames are world-aligned in the rest pose, so the zero pose *is* the ASF
  rest pose (a T-pose-like stance). AMC files carry no frame rate: pass ``fps`` (HDM05: 120).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from anyact_runtime.errors import AnyActError
from anyact_runtime.motion.bvh import read_bvh


class MocapError(AnyActError):
    """A motion capture file (BVH, ASF or AMC) that cannot be read; the message names the file."""


@dataclass
class SourceTake:
    """One take on its own skeleton. ``translations`` is only set where position channels animate
    non-root joints (``None``: every non-root joint sits at its rest offset in every frame)."""

    names: list[str]
    parents: list[int]
    offsets: np.ndarray              # (J, 3) metres, rest offset of each joint in its parent's frame
    rotations: np.ndarray            # (F, J, 3, 3) local rotations (joint frame -> parent frame)
    root_translation: np.ndarray     # (F, 3) metres, world position of the root joint
    fps: float
    translations: np.ndarray | None = None       # (F, J, 3) metres, per-frame local offsets
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)  # joint -> End Site offset (metres)
    path: str = "<take>"

    def __post_init__(self) -> None:
        self.names = [str(n) for n in self.names]
        self.parents = [int(p) for p in self.parents]
        self.offsets = np.asarray(self.offsets, dtype=np.float64)
        self.rotations = np.asarray(self.rotations, dtype=np.float64)
        self.root_translation = np.asarray(self.root_translation, dtype=np.float64)
        j = len(self.names)
        where = self.path
        if j == 0 or len(self.parents) != j:
            raise MocapError(f"{where}: {j} joint names but {len(self.parents)} parents")
        if len(set(self.names)) != j:
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise MocapError(f"{where}: duplicate joint name(s) {dup}")
        if self.parents[0] != -1 or any(not (0 <= p < k) for k, p in enumerate(self.parents) if k > 0):
            raise MocapError(f"{where}: joint 0 must be the root and every parent must come before its children")
        if self.offsets.shape != (j, 3):
            raise MocapError(f"{where}: offsets must be ({j}, 3), got {self.offsets.shape}")
        if self.rotations.ndim != 4 or self.rotations.shape[1:] != (j, 3, 3) or self.rotations.shape[0] < 1:
            raise MocapError(f"{where}: rotations must be (F >= 1, {j}, 3, 3), got {self.rotations.shape}")
        f = self.rotations.shape[0]
        if self.root_translation.shape != (f, 3):
            raise MocapError(f"{where}: root_translation must be ({f}, 3), got {self.root_translation.shape}")
        if self.translations is not None:
            self.translations = np.asarray(self.translations, dtype=np.float64)
            if self.translations.shape != (f, j, 3):
                raise MocapError(f"{where}: translations must be ({f}, {j}, 3), got {self.translations.shape}")
        arrays = [self.offsets, self.rotations, self.root_translation] + \
            ([self.translations] if self.translations is not None else [])
        if not all(np.isfinite(a).all() for a in arrays):
            raise MocapError(f"{where}: NaN or inf in the take")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise MocapError(f"{where}: frame rate must be positive, got {self.fps}")
        self.fps = float(self.fps)
        self.end_sites = {int(k): np.asarray(v, dtype=np.float64) for k, v in self.end_sites.items()}

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise MocapError(f"{self.path}: no joint named {name!r}") from None

    def local_translations(self) -> np.ndarray:
        """(F, J, 3): each joint's offset per frame (the root's is its world translation)."""
        if self.translations is not None:
            t = self.translations.copy()
        else:
            t = np.broadcast_to(self.offsets, (self.num_frames, self.num_joints, 3)).copy()
        t[:, 0] = self.root_translation
        return t

    def world(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (F, J, 3, 3) and positions (F, J, 3) by forward kinematics."""
        trans = self.local_translations()
        wr = np.empty_like(self.rotations)
        wp = np.empty_like(trans)
        for k, p in enumerate(self.parents):
            if p < 0:
                wr[:, k], wp[:, k] = self.rotations[:, k], trans[:, k]
            else:
                wr[:, k] = wr[:, p] @ self.rotations[:, k]
                wp[:, k] = wp[:, p] + np.einsum("fab,fb->fa", wr[:, p], trans[:, k])
        return wr, wp

    def slice(self, start: int, stop: int) -> SourceTake:
        """Frames [start, stop) as a new take."""
        if not (0 <= start < stop <= self.num_frames):
            raise ValueError(f"bad frame range [{start}, {stop}) for a take of {self.num_frames} frames")
        return SourceTake(self.names, self.parents, self.offsets, self.rotations[start:stop],
                          self.root_translation[start:stop], self.fps,
                          None if self.translations is None else self.translations[start:stop],
                          self.end_sites, self.path)

    def rest_positions(self) -> np.ndarray:
        """(J, 3) joint positions of the zero pose (every rotation identity, root at the origin)."""
        pos = np.zeros((self.num_joints, 3))
        for k, p in enumerate(self.parents):
            if p >= 0:
                pos[k] = pos[p] + self.offsets[k]
        return pos


def longest_clean_run(take: SourceTake, joints: list[str] | None = None,
                      max_speed: float = 15.0) -> tuple[int, int, int]:
    """The longest frame range [start, stop) without a discontinuity, and how many there are.

    A discontinuity is a step between consecutive frames in which one of ``joints`` (default:
    all) moves faster than ``max_speed`` m/s: no body joint does that, a corrupt frame does (a
    bind pose spliced in front of a take, a knee flipping to the other side of the leg)."""
    idx = list(range(take.num_joints)) if joints is None else [take.index(n) for n in joints]
    if take.num_frames < 2:
        return 0, take.num_frames, 0
    _, wp = take.world()
    speed = np.linalg.norm(np.diff(wp[:, idx], axis=0), axis=-1).max(axis=1) * take.fps
    cuts = np.flatnonzero(speed > max_speed)
    bounds = np.concatenate([[0], cuts + 1, [take.num_frames]])
    k = int(np.argmax(np.diff(bounds)))
    return int(bounds[k]), int(bounds[k + 1]), int(len(cuts))


def _round_fps(fps: float) -> float:
    """'Frame Time: 0.016667' is 60 fps and 0.0333333 is 30 fps: snap rates within 0.01 of an integer."""
    return float(round(fps)) if abs(fps - round(fps)) < 1e-2 else float(fps)


# z-up -> y-up: (x, y, z) -> (x, z, -y); a z-up figure facing -y then faces +z.
_Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


# ==============================================================================================
# BVH
# ==============================================================================================

def read_bvh_take(path: str | Path, *, units_to_m: float = 0.01, up: str = "y") -> SourceTake:
    """Any BVH file -> SourceTake in metres, y up. Raises BvhError (an AnyActError) naming the file."""
    path = Path(path)
    if up not in ("y", "z"):
        raise ValueError(f"up must be 'y' or 'z', got {up!r}")
    if not (math.isfinite(units_to_m) and units_to_m > 0):
        raise ValueError(f"units_to_m must be positive, got {units_to_m}")
    data = read_bvh(path)
    rot, trans = data.local_transforms()
    trans = trans * units_to_m
    root_t = trans[:, 0].copy()
    animated = any(any(c.endswith("position") for c in chans) for chans in data.channels[1:])
    if up == "z":
        rot[:, 0] = _Z_UP_TO_Y_UP @ rot[:, 0]
        root_t = root_t @ _Z_UP_TO_Y_UP.T
    return SourceTake(
        names=list(data.names), parents=list(data.parents), offsets=data.offsets * units_to_m,
        rotations=rot, root_translation=root_t, fps=_round_fps(1.0 / data.frame_time),
        translations=trans if animated else None,
        end_sites={k: v * units_to_m for k, v in data.end_sites.items()}, path=str(path))
