"""Evaluation metrics for generated motions — numpy only (the runtime never imports torch).

Every metric takes plain arrays and returns plain Python numbers. Conventions are those of
:mod:`anyact_runtime.motion.skeleton`: joint positions in **metres**, **y up**, the floor is the plane
``y = 0``, a character at rest faces +z with its left side towards +x. ``joints`` arrays are
``(F, 22, 3)`` (frames, skeleton joints, xyz) sampled at ``fps`` frames per second (the model
rate is 20 fps). Every function raises ``ValueError`` with a message naming the problem for a
wrong shape, non-finite values, a non-positive ``fps`` or too few frames.

Metrics
-------
* :func:`jd` / :func:`jd_min` — joint distance between the generated motion seen through a
  camera and the input sparse local 2D cue; JD-Min is the minimum over the fixed view set
  :data:`JD_VIEWS`.
* :func:`jitter` — mean third-derivative magnitude (m/s^3).
* :func:`foot_skating_ratio` (FSR), :func:`foot_floating` (FFL),
  :func:`foot_sliding_distance` (FSD) — foot-contact quality.
* :func:`compute_metrics` — all of the above in one JSON-serialisable dict.

Views and projection
--------------------
The fixed view set :data:`JD_VIEWS` and the orthographic projection are those of
:mod:`anyact_runtime.geometry.views` (its docstring states the camera convention). Translation and
scale do not matter because both sides of JD are normalised by
:func:`anyact_runtime.cue.cue.normalize_cue_array`.
"""
from __future__ import annotations

import numbers

import numpy as np

from ..cue.cue import normalize_cue_array
from ..motion.skeleton import CUE_JOINT_INDICES, CUE_JOINT_NAMES, JOINT_INDEX, NUM_JOINTS
from .views import JD_VIEWS, camera_axes, orthographic_project_views, orthographic_view_project

NUM_CUE_JOINTS = len(CUE_JOINT_NAMES)

__all__ = [
    "JD_VIEWS",
    "FOOT_PAIRS",
    "jd",
    "jd_min",
    "jd_per_view",
    "view_axes",
    "jitter",
    "root_relative_mpjpe",
    "foot_skating_ratio",
    "foot_floating",
    "foot_sliding_distance",
    "compute_metrics",
    "dominant_frequency",
    "band_power_share",
    "power_spectrum",
]

# --------------------------------------------------------------------------------------------
# View set
# --------------------------------------------------------------------------------------------

# the view set and the orthographic projection: anyact_runtime.geometry.views


# --------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------

def _as_float_array(x: object, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array: {exc}") from exc
    return arr


def _check_motion(joints: object, name: str, min_frames: int, num_joints: int | None = NUM_JOINTS) -> np.ndarray:
    """``(F, num_joints, 3)`` finite float64 with ``F >= min_frames`` (``num_joints=None``: any J >= 1)."""
    arr = _as_float_array(joints, name)
    j_ok = arr.ndim == 3 and (arr.shape[1] == num_joints if num_joints is not None else arr.shape[1] >= 1)
    if arr.ndim != 3 or not j_ok or arr.shape[2] != 3:
        want = f"(F, {num_joints}, 3)" if num_joints is not None else "(F, J, 3)"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if arr.shape[0] < min_frames:
        raise ValueError(f"{name} needs at least {min_frames} frames, got {arr.shape[0]}")
    if not np.isfinite(arr).all():
        bad = int((~np.isfinite(arr)).any(axis=(1, 2)).sum())
        raise ValueError(f"{name} contains non-finite values (NaN or inf) in {bad} frame(s)")
    return arr


def _check_fps(fps: object) -> float:
    if isinstance(fps, (bool, np.bool_)) or not isinstance(fps, numbers.Real):
        raise ValueError(f"fps must be a real number, got {fps!r}")
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0.0:
        raise ValueError(f"fps must be finite and > 0, got {fps}")
    return fps


def _check_positive_float(value: object, name: str, allow_zero: bool = False) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not np.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
        raise ValueError(f"{name} must be finite and {'>=' if allow_zero else '>'} 0, got {value}")
    return value


def _check_cue(cue_joints: object, cue_mask: object, num_frames: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Validate a 2D cue; returns it passed through :func:`normalize_cue_array` and the reduced mask."""
    cue = _as_float_array(cue_joints, "cue_joints")
    if cue.ndim != 3 or cue.shape[1] != NUM_CUE_JOINTS or cue.shape[2] != 2:
        raise ValueError(f"cue_joints must have shape (F, {NUM_CUE_JOINTS}, 2), got {cue.shape}")
    mask = np.asarray(cue_mask)
    if mask.shape != cue.shape[:2]:
        raise ValueError(f"cue_mask must have shape {cue.shape[:2]} (matching cue_joints), got {mask.shape}")
    if mask.dtype != bool:
        if not np.issubdtype(mask.dtype, np.number) or not np.isin(mask, (0, 1)).all():
            raise ValueError(f"cue_mask must be boolean (or 0/1), got dtype {mask.dtype}")
        mask = mask.astype(bool)
    if num_frames is not None and cue.shape[0] != num_frames:
        raise ValueError(
            f"frame counts differ: the motion has {num_frames} frames but the cue has {cue.shape[0]} "
            "(resample both to the same rate and length first)"
        )
    if cue.shape[0] < 1:
        raise ValueError("cue_joints needs at least 1 frame, got 0")
    if not np.isfinite(cue[mask]).all():
        raise ValueError("cue_joints contains non-finite values (NaN or inf) at joints that cue_mask marks valid")
    norm, valid = normalize_cue_array(cue, mask)  # ValueError if nothing valid / degenerate
    if not valid[:, 1:].any():  # pragma: no cover - normalize_cue_array already raises
        raise ValueError("cue has no valid non-root joint")
    return norm.astype(np.float64), valid


def _check_views(views: object) -> np.ndarray:
    v = _as_float_array(views, "views")
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 1:
        raise ValueError(f"views must have shape (V, 2) (yaw, pitch) radians with V >= 1, got {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError("views contains non-finite values")
    return v


# --------------------------------------------------------------------------------------------
# JD / JD-Min
# --------------------------------------------------------------------------------------------

def jd(
    sparse3d: np.ndarray,
    cue_joints: np.ndarray,
    cue_mask: np.ndarray,
    yaw: float,
    pitch: float,
) -> float:
    """Joint distance (JD) between 10 generated 3D cue joints seen from one view and a 2D cue.

    Definition (dimensionless, in normalised cue units):

    1. ``sparse3d`` ``(F, 10, 3)`` — the generated motion's 10 cue joints in the order of
       :data:`anyact_runtime.motion.skeleton.CUE_SKELETON_JOINTS` — is projected with the orthographic
       view projection of the module docstring at ``(yaw, pitch)`` (radians) to ``(F, 10, 2)``
       (x right, y down).
    2. The projection is normalised with ``normalize_cue_array(proj, cue mask)``: root
       anchoring per frame and one global scale computed over the *same* valid joints as the
       cue's (so a part that is missing from the cue does not change the generated side's
       scale, and a perfect match scores 0 whatever the mask).
    3. The cue ``cue_joints`` ``(F, 10, 2)`` with ``cue_mask`` ``(F, 10)`` is passed through
       ``normalize_cue_array(cue_joints, cue_mask)`` too. That is a no-op (up to float32
       rounding) on an already-normalised cue and makes raw pixel cues (x right, y down) usable
       as well; it also drops every joint of a frame whose root is masked.
    4. ``JD = mean of ||gen[t, j] - cue[t, j]||_2`` over the valid non-root entries ``(t, j)``,
       ``j = 1..9``, of the resulting cue mask. The root (joint 0) is excluded: it is 0 on both
       sides after anchoring.

    Raises ValueError for wrong shapes, different frame counts, non-finite motion values or
    non-finite cue values at valid joints, a cue with no valid non-root joint, or a projection
    that is degenerate (every joint projects onto the root).
    """
    pts = _check_motion(sparse3d, "sparse3d", 1, NUM_CUE_JOINTS)
    cue, valid = _check_cue(cue_joints, cue_mask, pts.shape[0])
    yaw = _check_angle(yaw, "yaw")
    pitch = _check_angle(pitch, "pitch")
    proj = orthographic_view_project(pts, yaw, pitch)
    gen, _ = normalize_cue_array(proj, valid)
    dist = np.linalg.norm(gen.astype(np.float64) - cue, axis=-1)[:, 1:]
    return float(dist[valid[:, 1:]].mean())


def _check_angle(value: object, name: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number (radians), got {value!r}")
    value = float(value)
    if not np.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def _jd_all_views(sparse3d: np.ndarray, cue: np.ndarray, valid: np.ndarray, views: np.ndarray) -> np.ndarray:
    """JD for every view at once, ``(V,)``; ``cue``/``valid`` already normalised/validated.

    Equal to :func:`jd` per view (the normalisation is ``normalize_cue_array`` with the cue's
    mask, written out so that it broadcasts over views; orthographic
    projection is linear, so anchoring before projecting is the same as after). A view in which
    the projection is degenerate (all joints on the root) gets ``inf``.
    """
    local = sparse3d - sparse3d[:, :1]  # root anchoring, (F, 10, 3)
    proj = orthographic_project_views(local, views)  # (V, F, 10, 2)
    norms = np.linalg.norm(proj[:, :, 1:], axis=-1)  # (V, F, 9)
    w = valid[None, :, 1:]
    scale = (norms * w).sum(axis=(1, 2)) / w.sum()  # (V,) over the cue's valid joints
    ok = scale > 1e-9
    gen = proj / np.where(ok, scale, 1.0)[:, None, None, None]
    dist = np.linalg.norm(gen - cue[None], axis=-1)[:, :, 1:]  # (V, F, 9)
    out = (dist * w).sum(axis=(1, 2)) / w.sum()
    return np.where(ok, out, np.inf)


def jd_per_view(sparse3d: np.ndarray, cue_joints: np.ndarray, cue_mask: np.ndarray,
                views: np.ndarray = JD_VIEWS) -> np.ndarray:
    """:func:`jd` of 10 sparse 3D joints ``(F, 10, 3)`` against a cue in every view of ``views``
    ``(V, 2)`` at once: ``(V,)`` float64, ``inf`` where the projection is degenerate. Inputs are
    validated as in :func:`jd` (ValueError naming the problem)."""
    pts = _check_motion(sparse3d, "sparse3d", 1, NUM_CUE_JOINTS)
    cue, valid = _check_cue(cue_joints, cue_mask, pts.shape[0])
    return _jd_all_views(pts, cue, valid, _check_views(views))


def view_axes(yaw: float, pitch: float) -> tuple[np.ndarray, np.ndarray]:
    """The world directions ``(3,)`` of image x (right) and image y (down) of view (yaw, pitch),
    radians, in the convention of the module docstring."""
    return camera_axes(np.float64(_check_angle(yaw, "yaw")), np.float64(_check_angle(pitch, "pitch")))


def jd_min(
    joints22: np.ndarray,
    cue_joints: np.ndarray,
    cue_mask: np.ndarray,
    views: np.ndarray = JD_VIEWS,
) -> tuple[float, int]:
    """JD-Min: the minimum of :func:`jd` over a view set, and the index of the best view.

    ``joints22`` ``(F, 22, 3)`` (metres); its :data:`~anyact_runtime.motion.skeleton.CUE_JOINT_INDICES`
    give the 10 sparse 3D joints. ``cue_joints`` ``(F, 10, 2)`` and ``cue_mask`` ``(F, 10)`` as in
    :func:`jd`; the motion and the cue must have the same number of frames (ValueError naming both
    otherwise). ``views`` ``(V, 2)`` (yaw, pitch) radians, by default the 100 views
    :data:`JD_VIEWS`. JD is computed for all views in one vectorised pass (identical to
    :func:`jd` per view up to float32 rounding in ``normalize_cue_array``); views in which the
    projection is degenerate are skipped. Ties go to the lowest index.

    Returns ``(jd_min, best_view_index)`` as a Python float and int (index into ``views``).
    """
    joints = _check_motion(joints22, "joints22", 1)
    cue, valid = _check_cue(cue_joints, cue_mask, joints.shape[0])
    v = _check_views(views)
    per_view = _jd_all_views(joints[:, list(CUE_JOINT_INDICES)], cue, valid, v)
    if not np.isfinite(per_view).any():
        raise ValueError("the motion's projection is degenerate (all cue joints on the root) in every view")
    best = int(np.argmin(per_view))
    return float(per_view[best]), best


# --------------------------------------------------------------------------------------------
# Jitter
# --------------------------------------------------------------------------------------------

def jitter(joints: np.ndarray, fps: float) -> float:
    """Mean jerk magnitude, m/s^3.

    ``jitter = mean over t = 0..F-4 and all joints j of ||x[t+3, j] - 3 x[t+2, j] + 3 x[t+1, j]
    - x[t, j]||_2 * fps**3`` — the norm of the third forward finite difference of positions,
    scaled to m/s^3; no smoothing. ``joints`` is ``(F, J, 3)`` metres (any J >= 1, normally 22);
    needs ``F >= 4``. A still or constant-acceleration motion gives 0; ``x = t^3`` along one
    axis gives exactly 6.
    """
    x = _check_motion(joints, "joints", 4, None)
    fps = _check_fps(fps)
    d3 = np.diff(x, n=3, axis=0)
    return float(np.linalg.norm(d3, axis=-1).mean() * fps**3)


def root_relative_mpjpe(pred: np.ndarray, ref: np.ndarray) -> float:
    """Mean per-joint position error in millimetres, each pose taken relative to its own hips.

    ``1000 * mean over frames t and joints j of ||(pred[t, j] - pred[t, Hips]) - (ref[t, j] -
    ref[t, Hips])||_2`` for two ``(F, 22, 3)`` motions in metres of the same length: the error of
    the pose, whatever the root trajectory. Equal motions give 0; a constant offset of the whole
    body gives 0; moving one joint by 1 cm in every frame gives 10 / 22 mm.
    """
    a = _check_motion(pred, "pred", 1)
    b = _check_motion(ref, "ref", 1)
    if a.shape != b.shape:
        raise ValueError(f"pred and ref must have the same shape, got {a.shape} and {b.shape}")
    h = JOINT_INDEX["Hips"]
    return 1000.0 * float(np.linalg.norm((a - a[:, h:h + 1]) - (b - b[:, h:h + 1]), axis=-1).mean())


# --------------------------------------------------------------------------------------------
# Foot contact metrics
# --------------------------------------------------------------------------------------------

#: Per foot (left, right): (ankle joint index, toe joint index) in the 22 joints.
FOOT_PAIRS: tuple[tuple[int, int], ...] = (
    (JOINT_INDEX["Foot_L"], JOINT_INDEX["Toes_L"]),
    (JOINT_INDEX["Foot_R"], JOINT_INDEX["Toes_R"]),
)
_FOOT_JOINT_LIST = [j for pair in FOOT_PAIRS for j in pair]


def _smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average over axis 0 with point-reflection (odd) edge padding.

    The sequence is extended at each end by ``window // 2`` samples ``2 x[0] - x[k]`` (and
    ``2 x[-1] - x[-1-k]``), k = 1..window//2, then averaged over ``window`` consecutive samples,
    so the output has the input's length and constant *and linear* trajectories are preserved
    exactly, including at the edges. ``window = 1`` is the identity.
    """
    half = window // 2
    if half == 0:
        return x.copy()
    pad = [(half, half)] + [(0, 0)] * (x.ndim - 1)
    padded = np.pad(x, pad, mode="reflect", reflect_type="odd")
    # (not a cumsum: summing each window directly keeps a constant input exactly constant)
    return np.lib.stride_tricks.sliding_window_view(padded, window, axis=0).mean(axis=-1)


def _check_smooth(smooth: object) -> int:
    if isinstance(smooth, (bool, np.bool_)) or not isinstance(smooth, numbers.Integral) or smooth < 1 or smooth % 2 == 0:
        raise ValueError(f"smooth must be a positive odd integer (frames), got {smooth!r}")
    return int(smooth)


def _foot_tracks(joints: np.ndarray, smooth: int) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed per-foot toe height ``(F, 2)`` and foot-centre xz position ``(F, 2, 2)``."""
    feet = _smooth(joints[:, _FOOT_JOINT_LIST], smooth).reshape(joints.shape[0], 2, 2, 3)  # (F, foot, ankle/toe, xyz)
    height = feet[:, :, 1, 1]  # toe y
    centre_xz = feet[:, :, :, [0, 2]].mean(axis=2)  # mean of ankle and toe, xz
    return height, centre_xz


def _contact_pairs(joints: np.ndarray, fps: float, height_thresh: float, smooth: int) -> tuple[np.ndarray, np.ndarray]:
    """Per frame pair and foot: contact flag ``(F-1, 2)`` and horizontal speed m/s ``(F-1, 2)``."""
    height, xz = _foot_tracks(joints, smooth)
    low = height < height_thresh
    contact = low[1:] & low[:-1]
    speed = np.linalg.norm(np.diff(xz, axis=0), axis=-1) * fps
    return contact, speed


def foot_skating_ratio(
    joints: np.ndarray,
    fps: float,
    height_thresh: float = 0.05,
    speed_thresh: float = 0.5,
    smooth: int = 5,
) -> float:
    """Foot skating ratio (FSR), dimensionless in [0, 1].

    Definition, per foot (left = Foot_L/Toes_L, right = Foot_R/Toes_R, see :data:`FOOT_PAIRS`):

    * The four foot joints are smoothed over time with a centred moving average of ``smooth``
      frames (odd; 1 = none). Edges use point-reflection padding (``2 x[0] - x[k]``), which keeps
      the output length and reproduces constant and linear motion exactly.
    * The foot's *height* is the smoothed **Toes** joint's y above the floor ``y = 0`` (metres);
      its *horizontal speed* between frames t and t+1 is ``||c_xz[t+1] - c_xz[t]|| * fps`` (m/s)
      where ``c`` is the midpoint of the smoothed Foot (ankle) and Toes joints.
    * Frame pair (t, t+1) is *skating* for the foot if its height is ``< height_thresh`` in both
      frames **and** its horizontal speed is ``> speed_thresh``.

    ``FSR = (number of frame pairs t = 0..F-2 in which at least one foot skates) / (F - 1)``.
    Needs ``F >= max(2, smooth)`` frames of ``(F, 22, 3)`` metres.
    """
    smooth = _check_smooth(smooth)
    x = _check_motion(joints, "joints", max(2, smooth))
    fps = _check_fps(fps)
    height_thresh = _check_positive_float(height_thresh, "height_thresh")
    speed_thresh = _check_positive_float(speed_thresh, "speed_thresh", allow_zero=True)
    contact, speed = _contact_pairs(x, fps, height_thresh, smooth)
    skating = (contact & (speed > speed_thresh)).any(axis=1)
    return float(skating.mean())


def foot_floating(
    joints: np.ndarray,
    fps: float,
    height_thresh: float = 0.05,
    tolerance: float = 0.05,
) -> float:
    """Foot floating (FFL): share of frames in which no foot touches the ground, in [0, 1].

    Frame t floats if the lowest of the four foot joints (Foot_L, Toes_L, Foot_R, Toes_R), i.e.
    ``min_j y[t, j]``, is ``> height_thresh + tolerance`` metres above the floor ``y = 0``
    (default 0.10 m: the Toes joint of a grounded foot sits at about 0.04-0.06 m in the
    training data). Raw positions, no smoothing. ``FFL = (floating frames) / F``. ``fps`` is
    validated but does not enter the per-frame definition. Needs ``F >= 1``.
    """
    x = _check_motion(joints, "joints", 1)
    _check_fps(fps)
    height_thresh = _check_positive_float(height_thresh, "height_thresh")
    tolerance = _check_positive_float(tolerance, "tolerance", allow_zero=True)
    lowest = x[:, _FOOT_JOINT_LIST, 1].min(axis=1)
    return float((lowest > height_thresh + tolerance).mean())


def foot_sliding_distance(
    joints: np.ndarray,
    fps: float,
    height_thresh: float = 0.05,
    smooth: int = 5,
) -> float:
    """Foot sliding distance (FSD): horizontal distance a foot travels while in contact, m/s.

    Same smoothing, height and foot centre as :func:`foot_skating_ratio`. A foot is in contact
    over frame pair (t, t+1) if its smoothed Toes height is ``< height_thresh`` in both frames
    (no speed threshold). With ``d[t, f] = ||c_xz[t+1, f] - c_xz[t, f]||`` (metres)::

        FSD = (1/2) * sum_{feet f} sum_{t in contact} d[t, f] / ((F - 1) / fps)

    i.e. metres slid per second of motion, averaged over the two feet: a motion with both feet
    planted and dragged at v m/s has FSD = v. Needs ``F >= max(2, smooth)``.
    """
    smooth = _check_smooth(smooth)
    x = _check_motion(joints, "joints", max(2, smooth))
    fps = _check_fps(fps)
    height_thresh = _check_positive_float(height_thresh, "height_thresh")
    contact, speed = _contact_pairs(x, fps, height_thresh, smooth)
    dist = speed / fps  # metres per frame pair
    duration = (x.shape[0] - 1) / fps
    return float((dist * contact).sum() / (2.0 * duration))


# --------------------------------------------------------------------------------------------
# All at once
# --------------------------------------------------------------------------------------------

def compute_metrics(
    joints22: np.ndarray,
    fps: float,
    cue_joints: np.ndarray | None = None,
    cue_mask: np.ndarray | None = None,
) -> dict[str, float | int]:
    """All metrics with their default parameters, as a JSON-serialisable dict of plain numbers.

    Keys: ``jitter`` (m/s^3), ``fsr``, ``ffl`` (ratios), ``fsd`` (m/s) and, when ``cue_joints``
    is given, ``jd_min`` (float) and ``jd_min_view`` (int index into :data:`JD_VIEWS`).
    ``cue_mask`` defaults to all-valid when a cue is given; a mask without a cue is an error. The
    cue must have the motion's frame count (both at the same rate). Needs ``F >= 5`` frames
    (jitter needs 4, the 5-frame foot smoothing needs 5).
    """
    x = _check_motion(joints22, "joints22", 5)
    fps = _check_fps(fps)
    out: dict[str, float | int] = {
        "jitter": jitter(x, fps),
        "fsr": foot_skating_ratio(x, fps),
        "ffl": foot_floating(x, fps),
        "fsd": foot_sliding_distance(x, fps),
    }
    if cue_joints is None:
        if cue_mask is not None:
            raise ValueError("cue_mask was given without cue_joints")
        return out
    if cue_mask is None:
        cue_mask = np.ones(np.shape(cue_joints)[:2], dtype=bool)
    value, view = jd_min(x, cue_joints, cue_mask)
    out["jd_min"] = value
    out["jd_min_view"] = view
    return out


# --------------------------------------------------------------------------------------------
# Rhythm
# --------------------------------------------------------------------------------------------

def dominant_frequency(signal: np.ndarray, fps: float, min_hz: float = 0.3, max_hz: float = 5.0) -> float:
    """Dominant frequency (Hz) of a motion signal ``(F, K)`` (e.g. normalised 2D joint tracks
    flattened per frame): the mean-removed, Hann-windowed power spectra of the K channels are
    summed and the peak in ``[min_hz, max_hz]`` is returned (zero-padded to >= 1024 bins for
    resolution). Raises ValueError if the signal is shorter than two periods of ``min_hz``."""
    freqs, power = _band_spectrum(signal, fps, min_hz, max_hz)
    return float(freqs[np.argmax(power)])


def band_power_share(signal: np.ndarray, fps: float, hz: float, tol: float = 0.1,
                     min_hz: float = 0.3, max_hz: float = 5.0) -> float:
    """Share of a motion signal's power (the spectrum of :func:`dominant_frequency`, in
    ``[min_hz, max_hz]``) that lies within ``tol`` (relative) of ``hz``: 1 for a pure oscillation
    at ``hz``, near 0 when slower or faster motion dominates; 0 for a signal with no power in the
    band. How strongly a motion carries a known beat, whatever else it does."""
    if not (np.isfinite(hz) and min_hz <= hz <= max_hz and 0 < tol < 1):
        raise ValueError(f"hz {hz} must lie in [{min_hz}, {max_hz}] and tol {tol} in (0, 1)")
    freqs, power = _band_spectrum(signal, fps, min_hz, max_hz)
    total = float(power.sum())
    if total <= 0:
        return 0.0
    return float(power[np.abs(freqs - hz) <= tol * hz].sum() / total)


def power_spectrum(signal: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """(freqs, power) of a motion signal ``(F, K)`` or ``(F,)``: the mean-removed, Hann-windowed
    channels' power spectra summed, zero-padded to >= 1024 bins (the spectrum behind
    :func:`dominant_frequency` and :func:`band_power_share`)."""
    x = np.asarray(signal, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    fps = _check_fps(fps)
    if x.ndim != 2 or not np.isfinite(x).all():
        raise ValueError(f"signal must be a finite (F, K) array, got shape {x.shape}")
    x = (x - x.mean(0)) * np.hanning(x.shape[0])[:, None]
    n = max(1024, 1 << int(np.ceil(np.log2(max(x.shape[0], 1)))))
    return np.fft.rfftfreq(n, 1.0 / fps), (np.abs(np.fft.rfft(x, n=n, axis=0)) ** 2).sum(1)


def _band_spectrum(signal, fps: float, min_hz: float, max_hz: float):
    """:func:`power_spectrum` in ``[min_hz, max_hz]``; the signal must span two periods of ``min_hz``."""
    n = np.shape(signal)[0] if np.ndim(signal) else 0
    if n < 2 * _check_fps(fps) / min_hz:
        raise ValueError(f"signal of {n} frames is too short for {min_hz} Hz at {fps} fps")
    freqs, power = power_spectrum(signal, fps)
    band = (freqs >= min_hz) & (freqs <= max_hz)
    return freqs[band], power[band]
