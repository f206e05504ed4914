"""3D -> 2D through the one pinhole camera model (:mod:`~anyact_runtime.geometry.camera`): seeded
random (slowly drifting, subject-following) cameras, the 2D cue augmentation and the augmented cue
projection.

Training turns 3D motions into cues with :func:`project_cue`, which returns the very
:class:`~anyact_runtime.cue.cue.Cue` a video would give, so training and runtime share one path.

Conventions
-----------
* World, camera and image: those of the one camera model, :mod:`~anyact_runtime.geometry.camera`
  (metres, y up; OpenCV camera axes, x right, y down, looking along +z; pixels, principal point
  at the image centre), whose names this module re-exports.
* Angles: radians in function arguments, degrees in the ``*Params`` dataclasses.
  ``yaw`` is the direction *from the subject to the camera* around the vertical axis: yaw 0
  puts the camera on the +z side, in front of a character at rest, so the camera sees its
  front; positive yaw turns that direction from +z towards +x. ``pitch`` > 0 raises the camera
  above the subject, looking down.
* Everything random takes a ``numpy.random.Generator`` and is deterministic given it; the
  number and order of draws do not depend on the parameter values (except the length of the
  sequence and the part-dropout block length), so switching one augmentation off leaves the
  others' draws unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..cue.cue import CUE_FPS, Cue
from ..motion.skeleton import CUE_JOINT_INDICES, CUE_PARTS, JOINT_INDEX, NUM_JOINTS
from .camera import DEFAULT_SIZE, Camera, in_image, look_at_camera, project
from .smoothing import gaussian_smooth

__all__ = [
    "CameraParams", "random_camera", "AugmentParams", "augment_cue_2d", "project_cue",
    "LIMB_BASE_JOINTS", "ROOT_JOINT",
]

ROOT_JOINT = JOINT_INDEX["Hips"]
# The joints each limb of the cue is scaled about (see AugmentParams), in this order:
# left shoulder, right shoulder, left hip, right hip.
LIMB_BASE_JOINTS: tuple[int, ...] = tuple(
    JOINT_INDEX[n] for n in ("UpperArm_L", "UpperArm_R", "UpperLeg_L", "UpperLeg_R"))
_ARM_JOINTS = np.array([[2, 3], [4, 5]])  # cue indices (elbow, wrist) of the left, right arm
_LEG_JOINTS = np.array([[6, 7], [8, 9]])  # cue indices (knee, ankle) of the left, right leg
_PART_OF_JOINT = np.empty(10, dtype=np.int64)
for _p, _joints in enumerate(CUE_PARTS.values()):
    _PART_OF_JOINT[list(_joints)] = _p


def _eye_direction(yaw: np.ndarray | float, pitch: np.ndarray | float) -> np.ndarray:
    """Unit vector(s) from the subject to the camera: ``(cos p sin y, sin p, cos p cos y)``."""
    yaw, pitch = np.broadcast_arrays(np.asarray(yaw, dtype=np.float64), np.asarray(pitch, dtype=np.float64))
    cp = np.cos(pitch)
    return np.stack([cp * np.sin(yaw), np.sin(pitch), cp * np.cos(yaw)], axis=-1)


# ----------------------------------------------------------------------------------------------
# Random cameras
# ----------------------------------------------------------------------------------------------

def _check_range(name: str, rng_: tuple[float, float], lo: float = -np.inf, hi: float = np.inf) -> None:
    a, b = rng_
    if not (np.isfinite(a) and np.isfinite(b) and lo <= a <= b <= hi):
        raise ValueError(f"{name} must be a (low, high) range with {lo} <= low <= high <= {hi}, got {rng_}")


@dataclass(frozen=True)
class CameraParams:
    """Distribution of :func:`random_camera`. Ranges are ``(low, high)``, sampled uniformly
    once per sequence; set ``low == high`` to fix a value.

    Base view (degrees / metres):
      ``yaw_deg=(-180, 180)`` full circle; ``pitch_deg=(-10, 40)`` (> 0: above, looking down);
      ``roll_deg=(-10, 10)``; ``distance=(2.5, 8.0)`` m from the look-at point;
      ``fov_deg=(45, 75)`` **horizontal** field of view, ``focal = (width/2) / tan(fov/2)``;
      ``size=(640, 480)`` (width, height) pixels.
    Following: the camera looks at (and its eye moves with) the point
      ``(1 - a) * mean(target) + a * smooth(target)(t)``, ``a`` drawn from ``follow=(0, 1)``:
      0 is a static tripod looking at the centre of the trajectory, 1 a tracking camera that
      keeps the subject centred. ``smooth`` is a Gaussian of ``follow_smoothing_s=0.5`` s.
    Drift (slow, bounded, smooth camera motion): ``yaw``, ``pitch``, ``roll`` and the relative
      distance each get ``A * sin(2 pi f t + phase)`` with amplitude ``A`` from
      ``drift_yaw_deg=(5, 15)``, ``drift_pitch_deg=(0, 5)``, ``drift_roll_deg=(0, 2)``,
      ``drift_distance=(0, 0.15)`` (fraction of the distance), frequency ``f`` from
      ``drift_freq_hz=(0.01, 0.05)`` (periods of 20 to 100 s) and a uniform phase. The camera's
      angular speed is thus at most ``2 pi * max(f) * (A_yaw + A_pitch + A_roll)``
      (:meth:`max_angular_speed`: 6.9 deg/s, 0.35 deg per frame at 20 fps, with the defaults;
      typically far less). The eye additionally moves with the followed point.
    Framing: the subject is a sphere of radius ``subject_radius=1.0`` m about the target
      (:func:`project_cue` passes the motion's real radius); the distance is raised, and then
      the follow weight ``a``, just enough that this sphere plus the look-at lag always fits
      in ``max_fill=0.9`` of the half-extent of the image's shorter side. The subject then
      never leaves the frame (``max_fill > 1`` allows it to).
    """

    yaw_deg: tuple[float, float] = (-180.0, 180.0)
    pitch_deg: tuple[float, float] = (-10.0, 40.0)
    roll_deg: tuple[float, float] = (-10.0, 10.0)
    distance: tuple[float, float] = (2.5, 8.0)
    fov_deg: tuple[float, float] = (45.0, 75.0)
    size: tuple[int, int] = DEFAULT_SIZE
    follow: tuple[float, float] = (0.0, 1.0)
    follow_smoothing_s: float = 0.5
    drift_yaw_deg: tuple[float, float] = (5.0, 15.0)
    drift_pitch_deg: tuple[float, float] = (0.0, 5.0)
    drift_roll_deg: tuple[float, float] = (0.0, 2.0)
    drift_distance: tuple[float, float] = (0.0, 0.15)
    drift_freq_hz: tuple[float, float] = (0.01, 0.05)
    subject_radius: float = 1.0
    max_fill: float = 0.9

    def __post_init__(self) -> None:
        _check_range("yaw_deg", self.yaw_deg)
        _check_range("pitch_deg", self.pitch_deg, -89.0, 89.0)
        _check_range("roll_deg", self.roll_deg)
        _check_range("distance", self.distance, 1e-3)
        _check_range("fov_deg", self.fov_deg, 1.0, 170.0)
        _check_range("follow", self.follow, 0.0, 1.0)
        _check_range("drift_yaw_deg", self.drift_yaw_deg, 0.0)
        _check_range("drift_pitch_deg", self.drift_pitch_deg, 0.0)
        _check_range("drift_roll_deg", self.drift_roll_deg, 0.0)
        _check_range("drift_distance", self.drift_distance, 0.0, 0.9)
        _check_range("drift_freq_hz", self.drift_freq_hz, 0.0)
        if len(self.size) != 2 or min(self.size) <= 0:
            raise ValueError(f"size must be (width, height) > 0, got {self.size}")
        if not (self.follow_smoothing_s >= 0 and self.subject_radius > 0 and self.max_fill > 0):
            raise ValueError("follow_smoothing_s must be >= 0, subject_radius and max_fill > 0")

    @classmethod
    def static(cls, **overrides) -> CameraParams:
        """The defaults without drift (``overrides`` replace any field)."""
        base = cls(drift_yaw_deg=(0.0, 0.0), drift_pitch_deg=(0.0, 0.0), drift_roll_deg=(0.0, 0.0),
                   drift_distance=(0.0, 0.0))
        return replace(base, **overrides)

    def max_angular_speed(self) -> float:
        """Upper bound of the drift's camera angular speed, radians per second."""
        amps = np.deg2rad(self.drift_yaw_deg[1] + self.drift_pitch_deg[1] + self.drift_roll_deg[1])
        return float(2.0 * np.pi * self.drift_freq_hz[1] * amps)


def random_camera(rng: np.random.Generator, target: np.ndarray, params: CameraParams = CameraParams(),
                  *, fps: float = CUE_FPS, subject_radius: float | None = None) -> Camera:
    """A seeded random camera filming a subject moving along ``target`` ``(F, 3)`` (metres, e.g.
    the root trajectory), sampled from ``params`` (see :class:`CameraParams`); ``fps`` sets the
    time scale of drift and smoothing; ``subject_radius`` (metres) overrides
    ``params.subject_radius``. Returns a :class:`Camera` with F frames; ``camera.meta`` holds
    the sampled base values (the distance and follow weight after the framing adjustment).
    """
    target = np.atleast_2d(np.asarray(target, dtype=np.float64))
    if target.ndim != 2 or target.shape[1] != 3 or target.shape[0] == 0:
        raise ValueError(f"target must have shape (F, 3), got {target.shape}")
    if not np.isfinite(target).all():
        raise ValueError("target contains NaN/inf")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be finite and > 0, got {fps}")
    p = params
    radius = float(p.subject_radius if subject_radius is None else subject_radius)
    n = target.shape[0]

    # --- draws, in a fixed order -------------------------------------------------------------
    yaw0 = np.deg2rad(rng.uniform(*p.yaw_deg))
    pitch0 = np.deg2rad(rng.uniform(*p.pitch_deg))
    roll0 = np.deg2rad(rng.uniform(*p.roll_deg))
    dist0 = rng.uniform(*p.distance)
    fov = np.deg2rad(rng.uniform(*p.fov_deg))
    follow = rng.uniform(*p.follow)
    ranges = np.array([p.drift_yaw_deg, p.drift_pitch_deg, p.drift_roll_deg, p.drift_distance])
    amps = rng.uniform(ranges[:, 0], ranges[:, 1])
    amps[:3] = np.deg2rad(amps[:3])
    freqs = rng.uniform(*p.drift_freq_hz, size=4)
    phases = rng.uniform(0.0, 2.0 * np.pi, size=4)

    # --- smooth drift paths ------------------------------------------------------------------
    time = np.arange(n) / fps
    waves = amps[:, None] * np.sin(2.0 * np.pi * freqs[:, None] * time + phases[:, None])  # (4, F)
    yaw = yaw0 + waves[0]
    pitch = np.clip(pitch0 + waves[1], np.deg2rad(-89.0), np.deg2rad(89.0))
    roll = roll0 + waves[2]
    dist = dist0 * (1.0 + waves[3])

    # --- framing: distance first, then the follow weight ---------------------------------------
    width, height = p.size
    focal = (width / 2.0) / np.tan(fov / 2.0)
    k = p.max_fill * (min(width, height) / 2.0) / focal  # tan of the usable half-angle
    sin_half = k / np.sqrt(1.0 + k * k)  # a sphere of radius r at distance d fits iff r <= d * sin_half
    center = target.mean(axis=0)
    smooth = gaussian_smooth(target, p.follow_smoothing_s * fps)
    lag_static = float(np.linalg.norm(center - target, axis=-1).max())
    lag_follow = float(np.linalg.norm(smooth - target, axis=-1).max())
    need = (radius + lag_follow) / sin_half
    dist_scale = max(1.0, need / float(dist.min()))
    dist = dist * dist_scale
    allowed_lag = sin_half * dist.min() - radius  # >= lag_follow
    if lag_static > allowed_lag:  # lag <= (1 - a) lag_static + a lag_follow <= allowed_lag
        follow = max(follow, (lag_static - allowed_lag) / max(lag_static - lag_follow, 1e-12))
    follow = float(min(follow, 1.0))

    anchor = (1.0 - follow) * center + follow * smooth
    eye = anchor + dist[:, None] * _eye_direction(yaw, pitch)
    cam = look_at_camera(eye, anchor, roll, focal, p.size)
    cam.meta = dict(yaw_deg=float(np.rad2deg(yaw0)), pitch_deg=float(np.rad2deg(pitch0)),
                    roll_deg=float(np.rad2deg(roll0)), distance=float(dist0 * dist_scale),
                    fov_deg=float(np.rad2deg(fov)), follow=follow,
                    drift_amplitudes=amps.tolist(), drift_freq_hz=freqs.tolist())
    return cam


# ----------------------------------------------------------------------------------------------
# 2D augmentation
# ----------------------------------------------------------------------------------------------

def _check_prob(name: str, value: float) -> None:
    if not (0.0 <= value <= 1.0):
        raise ValueError(f"{name} must be a probability in [0, 1], got {value}")


@dataclass(frozen=True)
class AugmentParams:
    """Augmentation of a projected cue (:func:`augment_cue_2d`), applied in this order:

    1. **Proportions** (one draw per sequence, from these ranges, multiplicative):
       ``torso_scale=(0.9, 1.1)`` scales head and shoulders about the root;
       ``arm_scale=(0.8, 1.2)``: ONE scale for both arms, scaling the upper-arm and forearm 2D
       segments alike about the (torso-scaled) shoulder; ``leg_scale=(0.8, 1.2)``: ONE scale
       for both legs, thigh and shin about the hip joint. (Forearm/shin 2D lengths are thus
       multiplied exactly by the arm/leg scale, left and right alike; shoulders and hips come
       from the 3D skeleton but are not part of the cue.)
    2. **Global in-plane rotation** about the root, angle uniform in ``rotation_deg=(-10, 10)``,
       one per sequence; positive turns clockwise on screen (mathematically positive in the
       y-down image frame).
    3. **Jitter**: i.i.d. Gaussian noise on every joint coordinate of every frame (root
       included) with std ``jitter_sigma=0.02`` **times the body's 2D scale**, where the body
       scale is the mean 2D distance of the visible non-root joints to the root over the
       sequence (the scale :func:`~anyact_runtime.cue.cue.normalize_cue_array` divides by, so the
       noise std is ``jitter_sigma`` in normalised units, independent of distance and focal).
    4. **Dropout** (masking): each non-root joint of each frame independently with
       ``joint_dropout=0.05``; each part of ``CUE_PARTS`` in blocks of
       ``part_dropout_seconds=0.5`` s (random phase) with ``part_dropout=0.02``, both its
       joints together; the root is never dropped by these, only independently per frame with
       ``root_dropout=0.0``.

    Augmented joints may lie slightly outside the image (visibility is decided before).
    :meth:`none` disables everything: the cue is then exactly the pinhole projection.
    """

    torso_scale: tuple[float, float] = (0.9, 1.1)
    arm_scale: tuple[float, float] = (0.8, 1.2)
    leg_scale: tuple[float, float] = (0.8, 1.2)
    rotation_deg: tuple[float, float] = (-10.0, 10.0)
    jitter_sigma: float = 0.02
    joint_dropout: float = 0.05
    part_dropout: float = 0.02
    part_dropout_seconds: float = 0.5
    root_dropout: float = 0.0

    def __post_init__(self) -> None:
        for name in ("torso_scale", "arm_scale", "leg_scale"):
            _check_range(name, getattr(self, name), 1e-3)
        _check_range("rotation_deg", self.rotation_deg, -180.0, 180.0)
        if not (self.jitter_sigma >= 0 and self.part_dropout_seconds > 0):
            raise ValueError("jitter_sigma must be >= 0 and part_dropout_seconds > 0")
        for name in ("joint_dropout", "part_dropout", "root_dropout"):
            _check_prob(name, getattr(self, name))

    @classmethod
    def none(cls) -> AugmentParams:
        """No augmentation at all."""
        return cls(torso_scale=(1.0, 1.0), arm_scale=(1.0, 1.0), leg_scale=(1.0, 1.0),
                   rotation_deg=(0.0, 0.0), jitter_sigma=0.0, joint_dropout=0.0,
                   part_dropout=0.0, root_dropout=0.0)


def augment_cue_2d(uv: np.ndarray, limb_bases: np.ndarray, visible: np.ndarray, rng: np.random.Generator,
                   params: AugmentParams = AugmentParams(), fps: float = CUE_FPS) -> tuple[np.ndarray, np.ndarray]:
    """Apply :class:`AugmentParams` to projected cue joints.

    ``uv``: ``(F, 10, 2)`` pixels (NaN where not projectable); ``limb_bases``: ``(F, 4, 2)``
    pixels of the left/right shoulder and left/right hip (:data:`LIMB_BASE_JOINTS`);
    ``visible``: ``(F, 10)`` bool. Returns float64 joints ``(F, 10, 2)`` and the mask
    ``visible & finite & ~dropped``. All updates are written as ``p + (factor - 1) * ...`` so
    identity parameters leave ``uv`` bit-exact.
    """
    uv = np.asarray(uv, dtype=np.float64)
    bases = np.asarray(limb_bases, dtype=np.float64)
    visible = np.asarray(visible, dtype=bool)
    n = uv.shape[0]
    if uv.shape != (n, 10, 2) or bases.shape != (n, 4, 2) or visible.shape != (n, 10):
        raise ValueError(f"expected uv (F, 10, 2), limb_bases (F, 4, 2), visible (F, 10); got "
                         f"{uv.shape}, {bases.shape}, {visible.shape}")
    p = params

    # --- draws, in a fixed order (part dropout last: its count depends on the block length) --
    s_torso = rng.uniform(*p.torso_scale)
    s_arm = rng.uniform(*p.arm_scale)
    s_leg = rng.uniform(*p.leg_scale)
    theta = np.deg2rad(rng.uniform(*p.rotation_deg))
    noise = rng.standard_normal((n, 10, 2))
    u_joint = rng.random((n, 10))
    u_root = rng.random(n)
    block = max(1, int(round(p.part_dropout_seconds * fps)))
    phase = int(rng.integers(block))
    u_part = rng.random(((n - 1 + phase) // block + 1, len(CUE_PARTS)))

    # Finite pivots, so that identity factors (x 0) never turn a finite joint into NaN: a root
    # that is not projectable (behind the camera) is replaced by the mean of the frame's finite
    # joints (0 if none), a missing limb base by the root.
    finite = np.isfinite(uv).all(-1)
    fallback = np.where(finite[..., None], uv, 0.0).sum(1) / np.maximum(finite.sum(1), 1)[:, None]
    root = np.where(finite[:, :1], uv[:, 0], fallback)
    bases = np.where(np.isfinite(bases), bases, root[:, None])

    # 1. proportions
    out = uv.copy()
    out[:, 1] += (s_torso - 1.0) * (uv[:, 1] - root)
    shoulders, hips = bases[:, :2], bases[:, 2:]
    out[:, _ARM_JOINTS] += ((s_torso - 1.0) * (shoulders - root[:, None]))[:, :, None] \
        + (s_arm - 1.0) * (uv[:, _ARM_JOINTS] - shoulders[:, :, None])
    out[:, _LEG_JOINTS] += (s_leg - 1.0) * (uv[:, _LEG_JOINTS] - hips[:, :, None])

    # 2. in-plane rotation about the root
    c, s = np.cos(theta), np.sin(theta)
    rot_minus_eye = np.array([[c - 1.0, -s], [s, c - 1.0]])
    out = out + (out - root[:, None]) @ rot_minus_eye.T

    # 3. jitter relative to the body's 2D scale
    valid = visible & np.isfinite(out).all(-1)
    pairs = valid[:, 1:] & valid[:, :1]
    dists = np.linalg.norm(out[:, 1:] - out[:, :1], axis=-1)[pairs]
    body_scale = float(dists.mean()) if dists.size else 0.0
    out = out + (p.jitter_sigma * body_scale) * noise

    # 4. dropout
    dropped = u_joint < p.joint_dropout
    part_dropped = u_part[(np.arange(n) + phase) // block] < p.part_dropout  # (F, 5)
    dropped |= part_dropped[:, _PART_OF_JOINT]
    dropped[:, 0] = u_root < p.root_dropout
    return out, valid & ~dropped


def project_cue(joints22: np.ndarray, fps: float, rng: np.random.Generator,
                camera_params: CameraParams = CameraParams(), augment: AugmentParams = AugmentParams(),
                *, return_camera: bool = False) -> Cue | tuple[Cue, Camera]:
    """Film a 3D motion with a random camera and return its augmented 2D cue.

    ``joints22``: ``(F, 22, 3)`` world joint positions in metres (skeleton order), ``fps`` its
    frame rate. Steps: pick the 10 cue joints (:data:`CUE_JOINT_INDICES`); draw a
    :func:`random_camera` following the root (``Hips``) with the motion's own subject radius
    (max distance of a cue joint to the root); project; mask points behind the camera or
    outside the image; then :func:`augment_cue_2d`. Returns a :class:`Cue` (pixels, ``fps``,
    ``size`` = the camera's), and the camera too if ``return_camera``. Deterministic given
    ``rng``. Raises CueError if no joint ends up visible.
    """
    joints22 = np.asarray(joints22, dtype=np.float64)
    if joints22.ndim != 3 or joints22.shape[1:] != (NUM_JOINTS, 3) or joints22.shape[0] == 0:
        raise ValueError(f"joints22 must have shape (F, {NUM_JOINTS}, 3) with F >= 1, got {joints22.shape}")
    if not np.isfinite(joints22).all():
        raise ValueError("joints22 contains NaN/inf")
    root = joints22[:, ROOT_JOINT]
    cue3d = joints22[:, list(CUE_JOINT_INDICES)]
    radius = max(float(np.linalg.norm(cue3d - root[:, None], axis=-1).max()), 0.05)
    camera = random_camera(rng, root, camera_params, fps=fps, subject_radius=radius)
    uv, _ = project(np.concatenate([cue3d, joints22[:, list(LIMB_BASE_JOINTS)]], axis=1), camera)
    cue_uv, bases = uv[:, :10], uv[:, 10:]
    visible = in_image(cue_uv, camera.size)
    joints, mask = augment_cue_2d(cue_uv, bases, visible, rng, augment, fps)
    cue = Cue(joints=joints.astype(np.float32), mask=mask, fps=float(fps), size=camera.size)
    return (cue, camera) if return_camera else cue
