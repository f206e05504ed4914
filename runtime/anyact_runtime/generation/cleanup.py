"""Motion clean-up after decoding: a light temporal filter that leaves feet on the floor where they were.

    cleaned, report = clean_motion(motion, smooth=SMOOTH_SIGMA, foot_hold=True)

A geometric post-process (numpy, on the motion's rotations and root, so bone lengths are kept
exactly), never part of the learned result: ``generate()`` applies it to every generated motion
by default, after the cue-fit refinement (``cleanup=0`` turns it off), and the benchmarks
report it as rows of its own (``python -m anyact_training.eval.condition --cleanup``).

Why: at 20 fps the decoded motions are jerkier than the mocap they were trained on. On the 100
Bandai test takes of ``make eval`` the mean jerk (:func:`anyact_runtime.geometry.metrics.jitter`)
of text-only generations and of cue-guided ones is well above that of the takes themselves (the
``(gt)`` row of ``results/condition.md``); the difference is high-frequency wobble that the eye
sees as jitter, not motion.

Method:

1. **Filter.** Each joint's local rotation (unit quaternions, signs made continuous over time) and
   the root's position are Gaussian-smoothed over ``smooth`` frames (sigma; the ends extrapolated
   by point reflection, so a steady drift is followed to the last frame), quaternions renormalised.
2. **Feet on the floor** are found on the *unfiltered* motion: a foot whose toe is within
   ``PLANT_HEIGHT`` of the floor, in runs of at least ``MIN_SPAN`` frames.
3. **Hold.** A filter blends a foot on the floor with the swing around it, which makes it slide;
   so over each such run the ankle goes back to its unfiltered position by two-bone IK (thigh and
   shin turn; the knee stays on the side it bent to) and the foot to its unfiltered world
   rotation, easing to the filtered leg over ``EASE`` frames at either end (smoothstep). The
   filter never moves a foot on the floor, so it adds no foot skating of its own.

``report``: the filter sigma, whether feet were held, each foot's share of frames on the floor,
and the jitter (m/s^3) before and after.
"""
from __future__ import annotations

import numbers

import numpy as np

from ..errors import AnyActError
from ..geometry.metrics import jitter
from ..geometry.smoothing import gaussian_smooth
from ..motion import skeleton as sk
from ..motion.ik import two_bone_ik
from ..motion.motion import Motion, forward_kinematics, local_rotations
from ..motion.rotations import matrix_to_quat, quat_to_matrix, rotation_between

__all__ = ["clean_motion", "smooth_motion", "planted_runs", "check_sigma", "SMOOTH_SIGMA", "DEFAULT_CLEANUP"]

SMOOTH_SIGMA = 0.75   # frames (at the motion's fps): the default Gaussian filter
DEFAULT_CLEANUP = SMOOTH_SIGMA  # what generate() applies when cleanup is not given
PLANT_HEIGHT = 0.07   # m: a toe this close to the floor (y = 0) is on the floor (the metrics' contact: 0.05)
MIN_SPAN = 3          # frames: shorter runs on the floor are left to the filter
EASE = 4              # frames: the hold eases in and out over this many frames at each end of a run

J = sk.JOINT_INDEX
_LEGS = ((J["UpperLeg_L"], J["LowerLeg_L"], J["Foot_L"], J["Toes_L"]),
         (J["UpperLeg_R"], J["LowerLeg_R"], J["Foot_R"], J["Toes_R"]))


def check_sigma(value: object) -> float:
    """``value`` as a filter sigma in frames, 0..5, or AnyActError naming it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not np.isfinite(value) \
            or not 0.0 <= float(value) <= 5.0:
        raise AnyActError(f"cleanup smooth must be a number of frames in [0, 5], got {value!r}")
    return float(value)


def smooth_motion(motion: Motion, sigma: float) -> Motion:
    """Step 1 alone: local rotations and root position Gaussian-filtered over ``sigma`` frames."""
    sigma = check_sigma(sigma)
    if sigma < 0.5 or motion.num_frames < 2:  # gaussian_smooth's own threshold: nothing to do
        return Motion(motion.rotations.copy(), motion.root_positions.copy(), motion.fps, motion.skeleton_offsets.copy())
    q = matrix_to_quat(motion.rotations)  # (F, J, 4)
    flip = np.cumsum((q[1:] * q[:-1]).sum(-1) < 0, axis=0) % 2  # continuous signs over time
    q[1:] *= np.where(flip[..., None] == 1, -1.0, 1.0)
    f = motion.num_frames
    qs = gaussian_smooth(q.reshape(f, -1), sigma, ends="extrapolate").reshape(q.shape)
    qs /= np.maximum(np.linalg.norm(qs, axis=-1, keepdims=True), 1e-12)
    root = gaussian_smooth(motion.root_positions, sigma, ends="extrapolate")
    return Motion(quat_to_matrix(qs), root, motion.fps, motion.skeleton_offsets.copy())


def planted_runs(joints: np.ndarray) -> np.ndarray:
    """``(F, 2)`` bool, left and right foot: on the floor (step 2), in runs of at least ``MIN_SPAN`` frames."""
    out = np.zeros((len(joints), 2), bool)
    for side, (_, _, _, toe) in enumerate(_LEGS):
        for a, b in _runs(joints[:, toe, 1] < PLANT_HEIGHT):
            if b - a >= MIN_SPAN:
                out[a:b, side] = True
    return out


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _hold_weight(planted: np.ndarray) -> np.ndarray:
    """``(F,)`` in [0, 1]: 1 over the runs on the floor, easing to 0 over ``EASE`` frames either side
    (smoothstep), so lift-off and touch-down blend between the unfiltered and the filtered leg."""
    weight = planted.astype(np.float64)
    for a, b in _runs(planted):
        for k in range(1, EASE + 1):
            x = 1.0 - k / (EASE + 1)
            for t in (a - k, b - 1 + k):
                if 0 <= t < len(weight):
                    weight[t] = max(weight[t], x * x * (3 - 2 * x))
    return weight


def clean_motion(motion: Motion, smooth: float = SMOOTH_SIGMA, foot_hold: bool = True) -> tuple[Motion, dict]:
    """The filtered motion whose feet on the floor keep their unfiltered placement (see the module
    docstring), and its report. ``smooth`` in frames, 0..5 (below 0.5: no filter); ``foot_hold``
    False filters the feet too. AnyActError names a bad argument."""
    if not isinstance(motion, Motion):
        raise AnyActError(f"clean_motion needs a Motion, got {type(motion).__name__}")
    if not isinstance(foot_hold, (bool, np.bool_)):
        raise AnyActError(f"cleanup foot_hold must be true or false, got {foot_hold!r}")
    sigma = check_sigma(smooth)
    off = motion.skeleton_offsets
    wr0, wp0 = motion.world()
    planted = planted_runs(wp0)
    out = smooth_motion(motion, sigma)
    report = {"smooth": sigma, "foot_hold": bool(foot_hold),
              "on_floor_share": [float(planted[:, 0].mean()), float(planted[:, 1].mean())],
              "jitter_before": _jerk(wp0, motion.fps)}
    if foot_hold and planted.any() and sigma >= 0.5:
        rot = out.rotations
        wr, wp = forward_kinematics(rot, out.root_positions, off)
        world = wr.copy()
        for side, (up, mid, end, toe) in enumerate(_LEGS):
            weight = _hold_weight(planted[:, side])
            held = weight > 0
            if not held.any():
                continue
            w = weight[held, None]
            goal = w * wp0[held, end] + (1 - w) * wp[held, end]
            # the knee stays on the side it bends to now; a straight leg stays straight
            knee, ankle, _ = two_bone_ik(wp[held, up], goal, float(np.linalg.norm(off[mid])),
                                         float(np.linalg.norm(off[end])), wp[held, mid] - wp[held, up],
                                         min_gap=1e-4, max_stretch=1 - 1e-9)
            world[held, up] = rotation_between(world[held, up] @ off[mid], knee - wp[held, up]) @ world[held, up]
            mid_world = world[held, up] @ rot[held, mid]
            world[held, mid] = rotation_between(mid_world @ off[end], ankle - knee) @ mid_world
            q0, q1 = matrix_to_quat(wr0[held, end]), matrix_to_quat(wr[held, end])
            q0 = q0 * np.where((q0 * q1).sum(-1, keepdims=True) < 0, -1.0, 1.0)
            q = w * q0 + (1 - w) * q1
            world[held, end] = quat_to_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True))
            world[held, toe] = world[held, end] @ rot[held, toe]  # the toes keep their local rotation
        out = Motion(local_rotations(world), out.root_positions, motion.fps, off.copy())
    report["jitter_after"] = _jerk(out.joints(), motion.fps)
    return out, report


def _jerk(joints: np.ndarray, fps: float) -> float:
    """:func:`~anyact_runtime.geometry.metrics.jitter` (m/s^3), 0 for fewer than 4 frames."""
    return jitter(joints, fps) if len(joints) >= 4 else 0.0
