"""The sparse local 2D cue: file format, validation, resampling and the one normalisation.

A *cue* is the only thing AnyAct needs from a video: per frame, the 2D image positions of 10
joints (:data:`~anyact_runtime.motion.skeleton.CUE_JOINT_NAMES`: root, head, elbows, wrists, knees,
ankles) plus a visibility mask.

Conventions
-----------
* ``joints``: float32 ``(N, 10, 2)`` in **image pixels**, x to the right, y **down**, origin at
  the top-left corner of the image (continuous coordinates: the image spans
  ``[0, width] x [0, height]``).
* ``mask``: bool ``(N, 10)``, True where the joint is observed. Masked joints are stored as 0.
* ``fps``: the source frame rate; ``size``: ``(width, height)`` of the source image in pixels.

File format (``.npz``, see :meth:`Cue.save` / :meth:`Cue.load`): keys ``joints`` float32
``(N, 10, 2)``, ``mask`` bool ``(N, 10)``, ``fps`` float ``()`` and ``size`` int ``(2,)``.

The model consumes cues at :data:`CUE_FPS` (20 fps) after :func:`normalized`, which is
:func:`resample_cue` followed by :func:`normalize_cue_array`; that pair is THE normalisation
used by training, evaluation and the runtime.
"""
from __future__ import annotations

import numbers
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import AnyActError
from ..motion.skeleton import CUE_JOINT_NAMES

__all__ = [
    "NUM_CUE_JOINTS", "CUE_FPS", "CUE_KEYS", "CueError", "Cue",
    "normalize_cue_array", "resample_cue", "normalized", "normalize_local_3d",
]

NUM_CUE_JOINTS = len(CUE_JOINT_NAMES)
CUE_FPS = 20.0
CUE_KEYS: tuple[str, ...] = ("joints", "mask", "fps", "size")

# Two times closer than this (in source frames) are considered equal by `resample_cue`.
_TIME_EPS = 1e-6


class CueError(AnyActError):
    """A cue (array or file) that is malformed; the message names what is wrong."""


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


# ----------------------------------------------------------------------------------------------
# The Cue type
# ----------------------------------------------------------------------------------------------

def _check_fps(fps: object, what: str = "Cue.fps") -> float:
    """``fps`` as a float, or CueError unless it is a finite real number > 0."""
    arr = np.asarray(fps) if not isinstance(fps, (str, bytes)) else None
    if (arr is None or arr.ndim != 0 or arr.dtype.kind not in "fiu" or isinstance(fps, bool)
            or arr.dtype == bool):
        raise CueError(f"{what} must be a finite real number > 0, got {fps!r}")
    value = float(arr)
    if not np.isfinite(value) or value <= 0:
        raise CueError(f"{what} must be a finite real number > 0, got {value}")
    return value


def _check_size(size: object) -> tuple[int, int]:
    """``size`` as ``(width, height)`` python ints, or CueError unless it is 2 positive ints."""
    try:
        items = tuple(np.asarray(size).reshape(-1).tolist()) if isinstance(size, np.ndarray) \
            else tuple(size)  # type: ignore[arg-type]
    except TypeError:
        raise CueError(f"Cue.size must be 2 positive ints (width, height), got {size!r}") from None
    ok = len(items) == 2 and all(
        isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_)) and v > 0
        for v in items)
    if not ok:
        raise CueError(f"Cue.size must be 2 positive ints (width, height), got {size!r}")
    return int(items[0]), int(items[1])


@dataclass(eq=False)
class Cue:
    """A sparse 2D cue as produced from a video (or by :func:`~anyact_runtime.geometry.projection.project_cue`).

    Attributes
    ----------
    joints: float32 ``(N, 10, 2)``, image pixels, x right, y down (order of ``CUE_JOINT_NAMES``).
    mask:   bool ``(N, 10)``, True where the joint is observed.
    fps:    frames per second of the cue (finite, > 0).
    size:   ``(width, height)`` of the image in pixels.

    The constructor calls :meth:`validate`, so a ``Cue`` that exists is valid and canonical:
    joints are float32, the mask is bool and masked joints are 0 (on input they may hold
    anything, NaN included). Call :meth:`validate` again after mutating the fields.
    """

    joints: np.ndarray
    mask: np.ndarray
    fps: float
    size: tuple[int, int]

    def __post_init__(self) -> None:
        self.validate()

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    def validate(self) -> Cue:
        """Check every field and canonicalise them in place; returns ``self``.

        Raises :class:`CueError` naming the problem: wrong shape or dtype of ``joints`` /
        ``mask``, no frame (N == 0), every joint masked, NaN/inf in a valid joint, ``fps`` not a
        finite number > 0, ``size`` not two positive ints.
        """
        try:
            joints = np.asarray(self.joints)
            mask = np.asarray(self.mask)
        except (ValueError, TypeError) as exc:
            raise CueError(f"Cue.joints / Cue.mask must be arrays: {exc}") from None
        if joints.dtype.kind not in "fiu":
            raise CueError(f"Cue.joints must be a real numeric (float32) array, got dtype {joints.dtype}")
        if joints.ndim != 3 or joints.shape[1:] != (NUM_CUE_JOINTS, 2):
            raise CueError(f"Cue.joints must have shape (N, {NUM_CUE_JOINTS}, 2), got shape {joints.shape}")
        n = joints.shape[0]
        if n == 0:
            raise CueError("Cue has no frame (N == 0): a cue needs at least one frame")
        if mask.dtype != bool:
            if mask.dtype.kind in "iu" and mask.size and np.isin(mask, (0, 1)).all():
                mask = mask.astype(bool)
            else:
                raise CueError(f"Cue.mask must be a bool array, got dtype {mask.dtype}")
        if mask.shape != (n, NUM_CUE_JOINTS):
            raise CueError(f"Cue.mask must have shape ({n}, {NUM_CUE_JOINTS}) to match joints, "
                           f"got shape {mask.shape}")
        if not mask.any():
            raise CueError("Cue.mask: all joints are masked; a cue needs at least one valid joint")
        with np.errstate(over="ignore", invalid="ignore"):
            joints32 = joints.astype(np.float32)
        bad = mask & ~np.isfinite(joints32).all(-1)
        if bad.any():
            f, j = np.argwhere(bad)[0]
            raise CueError(f"Cue.joints has NaN/inf in {int(bad.sum())} valid (unmasked) joint(s), "
                           f"first at frame {f}, joint {j} ({CUE_JOINT_NAMES[j]}); "
                           f"mask them or give finite values")
        self.fps = _check_fps(self.fps)
        self.size = _check_size(self.size)
        self.joints = np.where(mask[..., None], joints32, np.float32(0.0))
        self.mask = mask.copy()
        return self

    def save(self, path: str | Path) -> Path:
        """Write the cue to ``path`` (exactly that name; no suffix is appended) as an ``.npz``.

        Keys: ``joints`` float32 (N, 10, 2), ``mask`` bool (N, 10), ``fps`` float64 (),
        ``size`` int64 (2,). Returns the path.
        """
        self.validate()
        path = Path(path)
        with open(path, "wb") as fh:
            np.savez_compressed(
                fh, joints=self.joints.astype(np.float32), mask=self.mask.astype(bool),
                fps=np.array(self.fps, dtype=np.float64), size=np.array(self.size, dtype=np.int64))
        return path

    @classmethod
    def load(cls, path: str | Path) -> Cue:
        """Read a cue written by :meth:`save` (round trip is exact).

        Raises :class:`CueError` naming the file and the problem: missing file, not an npz
        archive, missing key, or any :meth:`validate` failure (shapes, NaN, ...).
        """
        path = Path(path)
        if not path.exists():
            raise CueError(f"{path}: cue file not found (no such file)")
        if not path.is_file():
            raise CueError(f"{path}: not a file")
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise CueError(f"{path}: not an npz archive or unreadable ({type(exc).__name__}: {exc})") from exc
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise CueError(f"{path}: not an npz archive (it holds a single .npy array)")
        with data:
            missing = [k for k in CUE_KEYS if k not in data.files]
            if missing:
                raise CueError(f"{path}: cue file is missing key(s) {', '.join(map(repr, missing))} "
                               f"(has {sorted(data.files)}, needs {list(CUE_KEYS)})")
            try:
                arrays = {k: data[k] for k in CUE_KEYS}
            except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
                raise CueError(f"{path}: corrupt npz archive ({type(exc).__name__}: {exc})") from exc

        fps, size = arrays["fps"], arrays["size"]
        if fps.size != 1 or fps.ndim > 1:
            raise CueError(f"{path}: key 'fps' must be a scalar, got shape {fps.shape}")
        if size.shape != (2,):
            raise CueError(f"{path}: key 'size' must have shape (2,), got shape {size.shape}")
        try:
            return cls(joints=arrays["joints"], mask=arrays["mask"], fps=fps.reshape(()),
                       size=tuple(size.tolist()))
        except CueError as exc:
            raise CueError(f"{path}: {exc}") from exc


# ----------------------------------------------------------------------------------------------
# Resampling and normalisation
# ----------------------------------------------------------------------------------------------

def resample_cue(joints: np.ndarray, mask: np.ndarray, fps: float,
                 target_fps: float = CUE_FPS) -> tuple[np.ndarray, np.ndarray]:
    """Resample a cue in time from ``fps`` to ``target_fps`` by linear interpolation.

    ``joints``: ``(N, J, D)`` (pixels or metres, any J and D), ``mask``: ``(N, J)`` bool.

    * Output frame ``k`` is at time ``k / target_fps`` (source frame ``i`` is at ``i / fps``),
      for every ``k >= 0`` with ``k / target_fps <= (N - 1) / fps``: the output never
      extrapolates past the last source frame, so it has ``floor((N-1) * target_fps / fps) + 1``
      frames.
    * A time between source frames ``i`` and ``i + 1`` (weight ``w`` in (0, 1)) gives
      ``(1 - w) * joints[i] + w * joints[i + 1]``; the joint is valid only if it is valid in
      **both** bracketing frames.
    * A time that hits a source frame exactly (to 1e-6 frame) copies that frame, value and
      validity; the neighbour does not matter. Hence ``fps == target_fps`` is the identity.
    * Invalid output joints are 0.

    Returns float32 joints ``(M, J, D)`` and bool mask ``(M, J)``. Raises CueError on bad
    shapes, N == 0 or non-positive rates.
    """
    joints = np.asarray(joints, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    if joints.ndim != 3:
        raise CueError(f"resample_cue: joints must have shape (N, J, D), got shape {joints.shape}")
    if mask.shape != joints.shape[:2]:
        raise CueError(f"resample_cue: mask must have shape {joints.shape[:2]}, got shape {mask.shape}")
    fps = _check_fps(fps, "resample_cue: fps")
    target_fps = _check_fps(target_fps, "resample_cue: target_fps")
    n = joints.shape[0]
    if n == 0:
        raise CueError("resample_cue: the cue has no frame (N == 0)")

    ratio = fps / target_fps                      # source frames per output frame
    m = int(np.floor((n - 1 + _TIME_EPS) / ratio)) + 1
    src = np.arange(m, dtype=np.float64) * ratio  # output times, in source frames
    nearest = np.rint(src)
    src = np.where(np.abs(src - nearest) < _TIME_EPS, nearest, src)
    src = np.minimum(src, n - 1)
    i0 = np.floor(src).astype(np.int64)
    i1 = np.minimum(i0 + 1, n - 1)
    w = src - i0
    exact = w == 0.0

    clean = np.where(mask[..., None], joints, 0.0)  # masked inputs may hold NaN
    wb = w[:, None, None]
    out = (1.0 - wb) * clean[i0] + wb * clean[i1]
    out_mask = mask[i0] & (exact[:, None] | mask[i1])
    out = np.where(out_mask[..., None], out, 0.0)
    return out.astype(np.float32), out_mask


def normalized(cue: Cue) -> tuple[np.ndarray, np.ndarray]:
    """THE cue normalisation: resample to 20 fps (:func:`resample_cue`), then
    :func:`normalize_cue_array` (root anchoring + one global scale).

    Returns float32 joints ``(M, 10, 2)`` (root at 0, mean norm of valid non-root joints 1,
    masked joints 0) and the bool mask ``(M, 10)``. Raises CueError if nothing can be scaled.
    """
    joints, mask = resample_cue(cue.joints, cue.mask, cue.fps, CUE_FPS)
    try:
        return normalize_cue_array(joints, mask)
    except ValueError as exc:
        raise CueError(f"cannot normalise cue: {exc}") from exc


def normalize_local_3d(joints3d: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`normalize_cue_array` for 3D cue joints ``(F, 10, 3)`` in metres, already at 20 fps.

    ``mask``: ``(F, 10)`` bool, default all valid. Returns float32 ``(F, 10, 3)`` and the mask.
    """
    joints3d = np.asarray(joints3d, dtype=np.float64)
    if joints3d.ndim != 3 or joints3d.shape[1:] != (NUM_CUE_JOINTS, 3):
        raise CueError(f"normalize_local_3d: joints must have shape (F, {NUM_CUE_JOINTS}, 3), "
                       f"got shape {joints3d.shape}")
    if mask is None:
        mask = np.ones(joints3d.shape[:2], dtype=bool)
    try:
        return normalize_cue_array(joints3d, mask)
    except ValueError as exc:
        raise CueError(f"normalize_local_3d: {exc}") from exc
