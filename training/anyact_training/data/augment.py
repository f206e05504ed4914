"""Augmentation against the class shortcut of the cue adapter (issue 10 section 2).

Trained on (motion tokens, 2D cue) pairs from a few thousand mocap takes, the cue adapter can
learn to *recognise* which of the 27 known motions a cue resembles instead of *following* it.
These augmentations break that shortcut from both sides: the motion side produces motions that
are not in the data (other speeds, non-uniform timing, mirrored, one take's legs with another's
arms), the cue side makes the same motion look like a non-human character filmed doing it
(other proportions, crouched, arms on the ground, head far forward), and text dropout makes the
text+cue row rely on the cue. numpy only.

Motion level -- each returns a new :class:`~anyact_runtime.motion.motion.Motion`; the caller
re-encodes the tokens (and the conditions) from it:

* :func:`time_warp` -- uniform speed factor; same fps, ``round(F / speed)`` frames.
* :func:`smooth_warp` -- smooth, monotone, non-uniform warp with the same first and last frame.
* :func:`mirror` -- left-right mirror (exact involution); use :func:`mirror_caption` on the text.
* :func:`recombine` -- the lower body of one take with the upper body of another.
* :func:`random_motion_augment` -- each of the above with its probability.

Cue level -- applied to the 3D joints ``(F, 22, 3)`` before projection; the target motion (the
tokens) is unchanged:

* :func:`limb_scale_3d` (:func:`draw_limb_scales` + :func:`scale_limbs`) -- per-limb lengths;
* :func:`crouch_root`, :func:`arms_to_ground`, :func:`head_forward` -- pose distortions;
* :func:`random_cue_augment` -- each of those with its probability;
* :func:`augmented_views` -- per view :func:`random_cue_augment`, then
  :func:`~anyact_runtime.geometry.projection.project_cue` + :func:`~anyact_runtime.cue.cue.normalized`, exactly
  as ``condition_data.take_conditions`` builds ``local2d`` (a drop-in for that loop).

Text: :func:`text_for_cue_row` -- the trainer uses it for the caption of the **text + cue** row
(the row whose cue is not dropped): a neutral prompt, the empty prompt or the caption, so the
cue branch cannot lean on the caption to pick the motion.

Probabilities and ranges (module constants; every range is sampled uniformly unless stated):

======================  ===========  ======================================================
augmentation            probability  range
======================  ===========  ======================================================
time_warp               0.5          speed log-uniform in [0.5, 2] (``TIME_WARP_SPEED``)
smooth_warp             0.3          instantaneous rate in [0.6, 1.6], mean 1; strength
                                     U(0.5, 1); rate = Gaussian-smoothed noise (sigma 0.4 s)
mirror                  0.5          -
recombine               0.2          partner uniform from ``pool``; this take gives the lower
                                     body with probability 0.5, else the upper body
limb_scale_3d           0.3          arms 0.5-1.3x, legs 0.8-1.6x, neck + head 1-2x; each side
                                     x U(0.9, 1.1) of the shared limb scale, clipped to range
crouch_root             0.15         strength U(0.3, 1): hips lowered by strength x their
                                     height above the knees, knees re-solved (2-bone IK)
arms_to_ground          0.15         strength U(0.3, 1): elbows/wrists moved toward a straight
                                     "front leg" whose wrist is on the floor, 0.3 x shoulder
                                     height in front of the shoulder
head_forward            0.15         strength U(0.3, 1): head moved forward by strength x
                                     1.0 x the mean hips-head distance (the neck by half)
text (text + cue row)   0.3 / 0.2    neutral "a person moves" / empty "" / caption (0.5)
======================  ===========  ======================================================

Randomness follows the :mod:`anyact_runtime.geometry.projection` convention: everything takes a
``numpy.random.Generator``, is deterministic given it, and the random* functions make the same
draws in the same order whatever is applied (the only length-dependent draw, the smooth warp's
noise, comes from a child generator seeded by one fixed draw), so switching one augmentation off
leaves the others' draws unchanged.
"""
from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from anyact_runtime.geometry.smoothing import gaussian_smooth
from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.motion import Motion
from anyact_runtime.motion.rotations import matrix_to_quat, quat_slerp, quat_to_matrix

__all__ = [
    "TIME_WARP_PROB", "TIME_WARP_SPEED", "SMOOTH_WARP_PROB", "SMOOTH_WARP_RATE", "SMOOTH_WARP_STRENGTH",
    "SMOOTH_WARP_SIGMA_S", "MIRROR_PROB", "RECOMBINE_PROB", "RECOMBINE_LOWER_PROB",
    "NEUTRAL_PROMPT", "TEXT_NEUTRAL_PROB", "TEXT_EMPTY_PROB", "TEXT_CAPTION_PROB",
    "LOWER_BODY_JOINTS", "UPPER_BODY_JOINTS", "MIRROR_PERMUTATION", "MIRROR_SIGNS",
    "time_warp", "smooth_warp_times", "smooth_warp", "mirror", "mirror_caption", "recombine", "random_motion_augment",
    "text_for_cue_row",
]


# ---- motion level ---------------------------------------------------------------------------
TIME_WARP_PROB = 0.5
TIME_WARP_SPEED = (0.5, 2.0)        # log-uniform
SMOOTH_WARP_PROB = 0.3
SMOOTH_WARP_RATE = (0.6, 1.6)       # bounds of the instantaneous rate (source frames per frame)
SMOOTH_WARP_STRENGTH = (0.5, 1.0)   # uniform; 1 = the rate touches one of the bounds
SMOOTH_WARP_SIGMA_S = 0.4           # Gaussian smoothing of the random rate, seconds
MIRROR_PROB = 0.5
RECOMBINE_PROB = 0.2
RECOMBINE_LOWER_PROB = 0.5          # the augmented take keeps its lower body (else its upper body)

# ---- text -----------------------------------------------------------------------------------
NEUTRAL_PROMPT = "a person moves"
TEXT_NEUTRAL_PROB = 0.3
TEXT_EMPTY_PROB = 0.2
TEXT_CAPTION_PROB = 1.0 - TEXT_NEUTRAL_PROB - TEXT_EMPTY_PROB

_J = sk.JOINT_INDEX
LOWER_BODY_JOINTS: tuple[int, ...] = tuple(_J[n] for n in (
    "joint_Root", "Hips", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L",
    "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"))
UPPER_BODY_JOINTS: tuple[int, ...] = tuple(j for j in range(sk.NUM_JOINTS) if j not in LOWER_BODY_JOINTS)


def _swap_side(name: str) -> str:
    if name.endswith("_L"):
        return name[:-2] + "_R"
    if name.endswith("_R"):
        return name[:-2] + "_L"
    return name


MIRROR_PERMUTATION: tuple[int, ...] = tuple(_J[_swap_side(n)] for n in sk.JOINT_NAMES)

# The mirror of each joint's local frame (diagonal reflections, as sign vectors). A single
# conjugation by diag(-1, 1, 1) is only right when every joint frame is world-aligned at rest;
# on this skeleton the bones lie along their local x axes, so each frame has its own reflection:
# joint_Root (world-aligned): x; Hips: y; Spine, Chest, Neck, Head: z; every limb joint: all
# three (-I). Each is the one diagonal reflection P_j with P_j @ offset(child) = offset(mirror of
# child) for every child (up to the skeleton's 7.4e-6 m asymmetry), and for the leaf joints (Head,
# Hand, Toes) and the rest of the ambiguity it was read off the data: the mean over 300 train
# takes of the facing-aligned W_mirror(j)^T diag(-1, 1, 1) W_j has these diagonal signs
# (|diag| 0.26-0.99, off-diagonal <= 0.35; tests/test_augment.py re-checks it on the data).
_SIGN_OF = {"joint_Root": (-1.0, 1.0, 1.0), "Hips": (1.0, -1.0, 1.0)}
for _n in ("Spine", "Chest", "Neck", "Head"):
    _SIGN_OF[_n] = (1.0, 1.0, -1.0)
MIRROR_SIGNS: np.ndarray = np.array([_SIGN_OF.get(n, (-1.0, -1.0, -1.0)) for n in sk.JOINT_NAMES])
MIRROR_SIGNS.setflags(write=False)
_WORLD_MIRROR = np.array([-1.0, 1.0, 1.0])


# ==============================================================================================
# argument checks
# ==============================================================================================

def _check_motion(motion, what: str = "motion") -> Motion:
    if not isinstance(motion, Motion):
        raise TypeError(f"{what} must be an anyact_runtime Motion, got {type(motion).__name__}")
    return motion


def check_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), "
                        f"got {type(rng).__name__}")
    return rng


def check_strength(strength, what: str) -> float:
    try:
        s = float(strength)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: strength must be a number in [0, 1], got {strength!r}") from None
    if not (0.0 <= s <= 1.0):
        raise ValueError(f"{what}: strength must be a number in [0, 1], got {strength!r}")
    return s


def check_joints(joints22, what: str) -> np.ndarray:
    x = np.asarray(joints22, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != (sk.NUM_JOINTS, 3) or x.shape[0] == 0:
        raise ValueError(f"{what}: joints22 must have shape (F >= 1, {sk.NUM_JOINTS}, 3) "
                         f"(world joints in metres, skeleton order), got {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{what}: joints22 contains NaN/inf")
    return x


# ==============================================================================================
# motion level
# ==============================================================================================

def _sample_frames(motion: Motion, src: np.ndarray) -> Motion:
    """The motion at fractional source frames ``src`` (clipped to the take), same fps:
    rotations slerped, the root interpolated linearly (as :meth:`Motion.resample`)."""
    n = motion.num_frames
    src = np.clip(np.asarray(src, dtype=np.float64), 0.0, n - 1)
    i0 = np.minimum(np.floor(src).astype(np.int64), n - 1)
    i1 = np.minimum(i0 + 1, n - 1)
    w = src - i0
    q = matrix_to_quat(motion.rotations)
    rot = quat_to_matrix(quat_slerp(q[i0], q[i1], w[:, None]))
    root = motion.root_positions[i0] * (1.0 - w[:, None]) + motion.root_positions[i1] * w[:, None]
    return Motion(rot, root, motion.fps, motion.skeleton_offsets.copy())


def time_warp(motion: Motion, speed: float) -> Motion:
    """Play ``motion`` ``speed`` times as fast (0.5 = half speed), at the same fps.

    The output has ``round(F / speed)`` frames (Python ``round``, at least 1); output frame ``k``
    is source frame ``k * (F - 1) / (n - 1)``, so the first and last frames are kept and the
    realised speed ``(F - 1) / (n - 1)`` is within one frame over the take of ``speed``.
    Rotations are slerped, the root position interpolated linearly (so the root's velocity
    scales with ``speed`` too). Raises ValueError unless ``speed`` is finite and > 0.
    """
    _check_motion(motion)
    try:
        speed = float(speed)
    except (TypeError, ValueError):
        raise ValueError(f"time_warp: speed must be a finite number > 0, got {speed!r}") from None
    if not (np.isfinite(speed) and speed > 0):
        raise ValueError(f"time_warp: speed must be a finite number > 0, got {speed!r}")
    f = motion.num_frames
    n = max(1, round(f / speed))
    src = np.linspace(0.0, f - 1.0, n) if n > 1 else np.zeros(1)
    return _sample_frames(motion, src)


def smooth_warp_times(num_frames: int, fps: float, rng: np.random.Generator, strength: float) -> np.ndarray:
    """The source frame times ``(num_frames,)`` of :func:`smooth_warp`: strictly increasing from
    exactly 0 to exactly ``num_frames - 1``, with steps (the instantaneous rate) in
    :data:`SMOOTH_WARP_RATE`. Draws ``num_frames - 1`` standard normals from ``rng``."""
    check_rng(rng)
    strength = check_strength(strength, "smooth_warp")
    n = int(num_frames)
    if n < 3:
        return np.arange(n, dtype=np.float64)
    z = gaussian_smooth(rng.standard_normal((n - 1, 1)), SMOOTH_WARP_SIGMA_S * fps)[:, 0]
    z = z - z.mean()
    lo, hi = SMOOTH_WARP_RATE
    top, bottom = float(z.max()), float(-z.min())
    if top <= 1e-12 or bottom <= 1e-12:  # no variation: the identity warp
        return np.arange(n, dtype=np.float64)
    rate = 1.0 + strength * min((hi - 1.0) / top, (1.0 - lo) / bottom) * z  # mean exactly 1
    src = np.concatenate([[0.0], np.cumsum(rate)])
    src *= (n - 1) / src[-1]  # removes the rounding of the cumulative sum; src[-1] == n - 1
    src[-1] = n - 1.0
    return src


def smooth_warp(motion: Motion, rng: np.random.Generator, strength: float = 1.0) -> Motion:
    """A smooth, monotone, non-uniform time warp with the same length, first and last frame.

    The instantaneous rate (source frames per output frame) is ``1 + c * z(t)``: ``z`` white
    noise smoothed by a Gaussian of :data:`SMOOTH_WARP_SIGMA_S` seconds with its mean removed,
    ``c`` the largest factor that keeps the rate inside :data:`SMOOTH_WARP_RATE` (0.6-1.6x) times
    ``strength`` in [0, 1] (0 = identity). The rate's mean is exactly 1, so output frame
    ``F - 1`` is source frame ``F - 1``; the warp is the rate's cumulative sum. Rotations are
    slerped, the root interpolated. Motions of fewer than 3 frames are returned unchanged.
    """
    _check_motion(motion)
    src = smooth_warp_times(motion.num_frames, motion.fps, rng, strength)
    return _sample_frames(motion, src)


def mirror(motion: Motion) -> Motion:
    """Left-right mirror through the world plane x = 0.

    World joints map to ``diag(-1, 1, 1) @`` the mirror joint's (``_L`` <-> ``_R``), up to the
    skeleton's own left/right offset asymmetry (at most 7.4 micrometres, at the wrists;
    tests/test_augment.py bounds it joint by joint).
    Local rotations: ``R'_j = P_parent(j) @ R_mirror(j) @ P_j`` with the per-joint reflections
    :data:`MIRROR_SIGNS` (the world mirror for the parent of joint_Root); joint_Root's position
    gets x negated. Only signs flip and joints swap, so ``mirror(mirror(m))`` is ``m`` exactly.
    Left/right words in the caption swap too: :func:`mirror_caption`.
    """
    _check_motion(motion)
    perm = list(MIRROR_PERMUTATION)
    parent_signs = np.array([MIRROR_SIGNS[p] if p >= 0 else _WORLD_MIRROR for p in sk.PARENTS])
    rot = parent_signs[None, :, :, None] * motion.rotations[:, perm] * MIRROR_SIGNS[None, :, None, :]
    return Motion(rot, motion.root_positions * _WORLD_MIRROR, motion.fps, motion.skeleton_offsets.copy())


_LEFT_RIGHT = re.compile(r"\b(left|right)\b", re.IGNORECASE)


def mirror_caption(text: str) -> str:
    """Swap the words "left" and "right" (whole words, case kept: Left -> Right) for a mirrored
    motion's caption ("waves the left hand" -> "waves the right hand")."""
    if not isinstance(text, str):
        raise TypeError(f"mirror_caption: text must be a str, got {type(text).__name__}")

    def swap(m: re.Match) -> str:
        w = m.group(0)
        new = "right" if w.lower() == "left" else "left"
        return new.upper() if w.isupper() else new.capitalize() if w[0].isupper() else new

    return _LEFT_RIGHT.sub(swap, text)


def recombine(lower: Motion, upper: Motion) -> Motion:
    """The lower body of ``lower`` with the upper body of ``upper``, over the shorter length.

    Local rotations of :data:`LOWER_BODY_JOINTS` (joint_Root, Hips, both legs) and the root
    trajectory come from ``lower``, those of :data:`UPPER_BODY_JOINTS` (Spine and everything
    above it: chest, neck, head, shoulders, arms) from ``upper``, so the legs' forward kinematics
    is exactly ``lower``'s and the torso and arms move relative to ``lower``'s pelvis as they did
    relative to ``upper``'s. Skeleton offsets come from ``lower``. The two must have the same fps
    (ValueError otherwise: resample one first).
    """
    _check_motion(lower, "lower")
    _check_motion(upper, "upper")
    if abs(lower.fps - upper.fps) > 1e-9 * max(lower.fps, upper.fps):
        raise ValueError(f"recombine: the two motions must have the same fps, got {lower.fps} (lower) "
                         f"and {upper.fps} (upper); resample one with Motion.resample first")
    n = min(lower.num_frames, upper.num_frames)
    rot = lower.rotations[:n].copy()
    up = list(UPPER_BODY_JOINTS)
    rot[:, up] = upper.rotations[:n, up]
    return Motion(rot, lower.root_positions[:n].copy(), lower.fps, lower.skeleton_offsets.copy())


def random_motion_augment(motion: Motion, rng: np.random.Generator,
                          pool: Sequence[Motion] | None = None) -> tuple[Motion, dict]:
    """Apply each motion-level augmentation with its probability, in this order: recombine
    (:data:`RECOMBINE_PROB`, only if ``pool`` is a non-empty sequence of Motions at this fps;
    the partner is drawn uniformly from it), mirror (:data:`MIRROR_PROB`), uniform time warp
    (:data:`TIME_WARP_PROB`, speed log-uniform in :data:`TIME_WARP_SPEED`), smooth warp
    (:data:`SMOOTH_WARP_PROB`, strength uniform in :data:`SMOOTH_WARP_STRENGTH`).

    Returns the new motion and what was applied: ``{"recombine": None or {"partner": index into
    pool, "kept": "lower" or "upper"}, "mirror": bool, "time_warp": speed or None,
    "smooth_warp": strength or None}``. When ``mirror`` is True the caption needs
    :func:`mirror_caption`; after a recombination the take's caption describes only one half of
    the body (a neutral or empty prompt, :func:`text_for_cue_row`, fits it better).
    """
    _check_motion(motion)
    check_rng(rng)
    if pool is not None:
        pool = list(pool)
        for i, m in enumerate(pool):
            _check_motion(m, f"pool[{i}]")
    # draws, in a fixed order
    u = rng.random(4)  # recombine, mirror, time warp, smooth warp
    u_partner, u_kept = rng.random(2)
    speed = float(np.exp(rng.uniform(np.log(TIME_WARP_SPEED[0]), np.log(TIME_WARP_SPEED[1]))))
    strength = float(rng.uniform(*SMOOTH_WARP_STRENGTH))
    warp_rng = np.random.default_rng(int(rng.integers(2 ** 63)))

    applied: dict = {"recombine": None, "mirror": False, "time_warp": None, "smooth_warp": None}
    out = motion
    if u[0] < RECOMBINE_PROB and pool:
        k = min(int(u_partner * len(pool)), len(pool) - 1)
        kept = "lower" if u_kept < RECOMBINE_LOWER_PROB else "upper"
        out = recombine(out, pool[k]) if kept == "lower" else recombine(pool[k], out)
        applied["recombine"] = {"partner": k, "kept": kept}
    if u[1] < MIRROR_PROB:
        out = mirror(out)
        applied["mirror"] = True
    if u[2] < TIME_WARP_PROB:
        out = time_warp(out, speed)
        applied["time_warp"] = speed
    if u[3] < SMOOTH_WARP_PROB:
        out = smooth_warp(out, warp_rng, strength)
        applied["smooth_warp"] = strength
    if out is motion:
        out = Motion(motion.rotations.copy(), motion.root_positions.copy(), motion.fps,
                     motion.skeleton_offsets.copy())
    return out, applied


# ==============================================================================================
# text dropout for the cue row
# ==============================================================================================

def text_for_cue_row(captions: str | Sequence[str], rng: np.random.Generator) -> str:
    """The prompt for the trainer's **text + cue** row: :data:`NEUTRAL_PROMPT` ("a person moves")
    with :data:`TEXT_NEUTRAL_PROB`, the empty prompt "" with :data:`TEXT_EMPTY_PROB`, else (0.5)
    one of ``captions`` (a str, or a non-empty sequence of str, picked uniformly). 2 draws."""
    check_rng(rng)
    caps = [captions] if isinstance(captions, str) else list(captions) if captions is not None else []
    if not caps:
        raise ValueError("text_for_cue_row: captions must be a str or a non-empty sequence of str")
    bad = [type(c).__name__ for c in caps if not isinstance(c, str)]
    if bad:
        raise TypeError(f"text_for_cue_row: every caption must be a str, got {bad[0]}")
    u = rng.random()
    k = int(rng.integers(len(caps)))
    if u < TEXT_NEUTRAL_PROB:
        return NEUTRAL_PROMPT
    if u < TEXT_NEUTRAL_PROB + TEXT_EMPTY_PROB:
        return ""
    return caps[k]
