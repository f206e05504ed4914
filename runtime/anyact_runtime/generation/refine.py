"""Cue-fit refinement: bend a generated motion's limbs towards the 2D cue after decoding.

    refined, report = refine_to_cue(motion, cue_joints, cue_mask, strength=1.0)

A geometric post-process on top of the learned result, never part of it: ``generate()`` applies
it by default when a cue is given (``generator.DEFAULT_REFINE``; ``refine=0`` turns it off), and
the benchmarks report it as its own method (``make eval`` rows ``(k)+refine``, ``make eval-ood``
runs with ``--refine``), beside the learned result.

Method (numpy, per frame, on the motion's rotations, so bone lengths are kept exactly):

1. **Best view.** The motion's 10 cue joints are compared with the cue in the 100 JD-Min views
   (:data:`anyact_runtime.geometry.views.JD_VIEWS`); the best view's image axes (right, down) and the
   motion's normalisation scale in that view turn the normalised cue back into metres.
2. **Targets.** Each valid cue joint's 2D error in that view, times ``strength``, smoothed over time
   (a Gaussian of ``smooth`` frames, weighted by the cue mask so missing joints pull nothing), moves
   the joint within the view's image plane; its depth along the view axis is the generated one
   (a monocular cue says nothing about depth).
3. **Head.** The Spine's world rotation turns (shortest arc, at most ``MAX_SPINE_DEG``) so that the
   Hips -> Head direction points at the head's target; everything above the spine follows.
4. **Limbs.** Two-bone IK per arm (UpperArm -> LowerArm -> Hand) and leg (UpperLeg -> LowerLeg ->
   Foot): the end joint goes to its target (clamped to the limb's reach), the middle joint to the
   point of the IK circle nearest its own target (``CIRCLE_SAMPLES`` candidates, a small pull
   towards the generated elbow/knee, and the path over frames chosen by Viterbi with a penalty
   on the middle joint's frame-to-frame motion, so it never flips round the circle); knees never
   bend backwards. The two bones turn by shortest arcs; hands keep their local rotation and feet
   their world rotation (planted feet stay flat).
5. **Feet and root.** A foot in contact in the generated motion (:func:`~anyact_runtime.motion.features.
   foot_contacts`, eased over a few frames) keeps its ankle where it was generated (its knee may
   still swivel towards the cue); a moving foot's ankle never goes below a planted ankle's height
   (``ANKLE_FLOOR``). From the second pass on, the root moves vertically only, so that each frame's
   lowest foot joint keeps its generated height (a cue that crouches lowers the hips instead of
   lifting the feet; smoothed over ``ROOT_SIGMA`` frames); its horizontal track is never changed.

Steps 1-5 run ``iterations`` times (the best view and the scale move as the motion does); then
each joint's rotation correction is low-passed over time (``CORRECTION_SIGMA`` frames), so the
refinement adds no jitter of its own.

``report`` holds JD-Min before and after, the best view and the mean joint displacement (m).
"""
from __future__ import annotations

import numbers

import numpy as np

from ..cue.cue import normalize_cue_array
from ..errors import AnyActError
from ..geometry.metrics import jd_per_view, view_axes
from ..geometry.views import JD_VIEWS
from ..motion import skeleton as sk
from ..motion.features import foot_contacts
from ..motion.motion import Motion, forward_kinematics, local_rotations
from ..motion.rotations import matrix_to_quat, quat_to_matrix, rotation_between

__all__ = ["refine_to_cue", "check_strength", "MAX_SPINE_DEG", "CIRCLE_SAMPLES"]

MAX_SPINE_DEG = 45.0   # the spine turns at most this far towards the head's target
CIRCLE_SAMPLES = 24    # middle-joint candidates on each limb's IK circle
MIDDLE_PULL = 0.25     # weight of the generated elbow/knee against the cue's
ROOT_SIGMA = 1.5        # frames: the Gaussian smoothing of the root's height correction
CORRECTION_SIGMA = 1.5  # frames: the Gaussian low-pass of the rotation corrections (see below)
ANKLE_FLOOR = 0.1174   # m: the ankle (Foot joint) height of a planted foot in the skeleton's data
SMOOTH_PULL = 4.0      # weight of the middle joint's frame-to-frame motion (against flips; Viterbi)

J = sk.JOINT_INDEX
_CUE = list(sk.CUE_JOINT_INDICES)
# (upper joint, middle joint, end joint, cue index of the middle, cue index of the end, is a leg)
_LIMBS = (
    (J["UpperArm_L"], J["LowerArm_L"], J["Hand_L"], 2, 3, False),
    (J["UpperArm_R"], J["LowerArm_R"], J["Hand_R"], 4, 5, False),
    (J["UpperLeg_L"], J["LowerLeg_L"], J["Foot_L"], 6, 7, True),
    (J["UpperLeg_R"], J["LowerLeg_R"], J["Foot_R"], 8, 9, True),
)
_FEET = [J["Foot_L"], J["Toes_L"], J["Foot_R"], J["Toes_R"]]


def check_strength(value: object, name: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not np.isfinite(value) \
            or not 0.0 <= float(value) <= 1.0:
        raise AnyActError(f"{name} must be a number in [0, 1], got {value!r}")
    return float(value)


def _check_count(value: object, name: str, lo: int, hi: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise AnyActError(f"{name} must be an integer in {lo}..{hi}, got {value!r}")
    return int(value)


def _smooth_weighted(x: np.ndarray, w: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing over axis 0 of x (F, ...) with weights w (F, ...) broadcastable to x:
    a normalised convolution (entries with weight 0 contribute nothing; where no weight is near, 0)."""
    if sigma <= 0:
        return x * w
    r = max(1, int(np.ceil(3 * sigma)))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    f = x.shape[0]
    num = np.zeros_like(x)
    den = np.zeros(np.broadcast_shapes(w.shape, x.shape))
    xw = x * w
    wb = np.broadcast_to(w, den.shape)
    for i, kv in enumerate(k):
        s = i - r
        lo, hi = max(0, -s), min(f, f - s)
        num[lo:hi] += kv * xw[lo + s:hi + s]
        den[lo:hi] += kv * wb[lo + s:hi + s]
    # only where the joint itself is valid or a valid neighbour is close (den ~ one frame's weight)
    return np.where(den > 0.25, num / np.maximum(den, 1e-12), 0.0) * np.minimum(den / 0.5, 1.0)


def _limit_angle(r: np.ndarray, max_deg: float) -> np.ndarray:
    """Rotations (..., 3, 3) with their angle clamped to max_deg (same axis)."""
    q = matrix_to_quat(r)
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    ang = 2 * np.arccos(np.clip(q[..., 0], -1.0, 1.0))
    lim = np.radians(max_deg)
    over = ang > lim
    if np.any(over):
        axis = q[..., 1:] / np.maximum(np.linalg.norm(q[..., 1:], axis=-1, keepdims=True), 1e-12)
        half = np.where(over, lim, ang) / 2
        q = np.where(over[..., None], np.concatenate([np.cos(half)[..., None], np.sin(half)[..., None] * axis], -1), q)
    return quat_to_matrix(q)


def _best_view(joints: np.ndarray, cue: np.ndarray, valid: np.ndarray, views: np.ndarray):
    sparse = joints[:, _CUE]
    per_view = jd_per_view(sparse, cue, valid, views)
    best = int(np.argmin(per_view))
    right, down = view_axes(float(views[best, 0]), float(views[best, 1]))
    local = sparse - sparse[:, :1]
    proj = np.stack([local @ right, local @ down], axis=-1)
    w = valid[:, 1:]
    scale = float((np.linalg.norm(proj[:, 1:], axis=-1) * w).sum() / w.sum())
    return best, float(per_view[best]), right, down, proj, scale


def _two_bone(s, e_target, w_target, e_now, l1, l2, left, leg: bool):
    """Two-bone IK, vectorised over frames: (S, E*, W*, E_now) (F, 3) -> (E, W) (F, 3)."""
    d = w_target - s
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    dhat = d / np.maximum(dist, 1e-9)
    reach = np.clip(dist, abs(l1 - l2) + 1e-4, (l1 + l2) * 0.999)
    w = s + dhat * reach
    a = (l1 ** 2 - l2 ** 2 + reach ** 2) / (2 * reach)
    rad = np.sqrt(np.maximum(l1 ** 2 - a ** 2, 0.0))
    c = s + dhat * a
    # an orthonormal basis (u, v) of the plane perpendicular to the limb axis
    helper = np.where(np.abs(dhat[:, 1:2]) < 0.9, np.array([[0.0, 1.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    u = np.cross(dhat, helper)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    v = np.cross(dhat, u)
    ang = np.linspace(0, 2 * np.pi, CIRCLE_SAMPLES, endpoint=False)
    cand = c[:, None] + rad[:, None] * (np.cos(ang)[None, :, None] * u[:, None] + np.sin(ang)[None, :, None] * v[:, None])
    cost = ((cand - e_target[:, None]) ** 2).sum(-1) + MIDDLE_PULL * ((cand - e_now[:, None]) ** 2).sum(-1)
    if leg:  # the knee bends forwards: (thigh x shin) . left > 0
        thigh = cand - s[:, None]
        shin = w[:, None] - cand
        bend = (np.cross(thigh, shin) * left[:, None]).sum(-1)
        cost = cost + np.where(bend < 0, 1e3, 0.0)
    e = cand[np.arange(len(s)), _viterbi(cost, cand - s[:, None])]
    return e, w


def _viterbi(unary: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """The candidate path (F,) minimising unary (F, C) plus SMOOTH_PULL times the squared frame-to-
    frame motion of the middle joint relative to the limb's upper joint (rel (F, C, 3))."""
    f, c = unary.shape
    acc = unary[0].copy()
    back = np.zeros((f, c), np.int64)
    for t in range(1, f):
        step = SMOOTH_PULL * ((rel[t][:, None] - rel[t - 1][None]) ** 2).sum(-1)  # (C now, C before)
        tot = acc[None, :] + step
        back[t] = np.argmin(tot, axis=1)
        acc = unary[t] + tot[np.arange(c), back[t]]
    path = np.empty(f, np.int64)
    path[-1] = int(np.argmin(acc))
    for t in range(f - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path


def refine_to_cue(motion: Motion, cue_joints: np.ndarray, cue_mask: np.ndarray, strength: float = 1.0,
                  iterations: int = 3, smooth: float = 1.0, views: np.ndarray = JD_VIEWS) -> tuple[Motion, dict]:
    """Bend `motion`'s head and limbs towards the normalised cue (see the module docstring).

    cue_joints (F, 10, 2) and cue_mask (F, 10) as :func:`anyact_runtime.cue.cue.normalized` gives them,
    F = the motion's frames; strength in [0, 1] (0 returns the motion unchanged); iterations 1..5;
    smooth: the Gaussian sigma in frames (0..5) of the 2D corrections. AnyActError names a bad
    argument."""
    if not isinstance(motion, Motion):
        raise AnyActError(f"refine_to_cue needs a Motion, got {type(motion).__name__}")
    strength = check_strength(strength, "refine strength")
    iterations = _check_count(iterations, "refine iterations", 1, 5)
    if isinstance(smooth, bool) or not isinstance(smooth, numbers.Real) or not 0.0 <= float(smooth) <= 5.0:
        raise AnyActError(f"refine smooth must be a number of frames in [0, 5], got {smooth!r}")
    cue = np.asarray(cue_joints, dtype=np.float64)
    valid = np.asarray(cue_mask)
    if cue.shape != (motion.num_frames, 10, 2) or valid.shape != (motion.num_frames, 10) or valid.dtype != bool:
        raise AnyActError(f"refine_to_cue: the cue must be ({motion.num_frames}, 10, 2) with a boolean mask "
                          f"({motion.num_frames}, 10) (the motion's frames); got {cue.shape} and {valid.shape} {valid.dtype}")
    if not np.isfinite(cue[valid]).all():
        raise AnyActError("refine_to_cue: the cue has non-finite values at valid joints")
    if not (valid & valid[:, :1])[:, 1:].any():
        raise AnyActError("refine_to_cue: the cue has no valid joint besides the root (in a frame with its "
                          "root): there is nothing to fit")
    try:  # a no-op on a normalised cue; makes pixel cues usable too
        cue, valid = normalize_cue_array(np.where(valid[..., None], cue, 0.0).astype(np.float32), valid)
    except ValueError as e:
        raise AnyActError(f"refine_to_cue: {e}") from None
    cue = cue.astype(np.float64)
    views = np.asarray(views, dtype=np.float64)
    off = motion.skeleton_offsets
    rot = motion.rotations.copy()
    root = motion.root_positions.copy()
    wr, wp = forward_kinematics(rot, root, off)
    before = _best_view(wp, cue, valid, views)
    report = {"strength": strength, "jd_min_before": before[1], "view_before": before[0]}
    if strength == 0.0:
        report.update(jd_min_after=before[1], view_after=before[0], mean_shift_m=0.0)
        return Motion(rot, root, motion.fps, off.copy()), report
    p0 = wp.copy()
    # a foot in contact (ankle or toe, features.foot_contacts) keeps its ankle where it is; the weight
    # eases in and out over a few frames so that lift-off and touch-down do not pop
    con = foot_contacts(wp, motion.fps).reshape(-1, 2, 2).max(axis=2)  # (F, 2): left, right foot
    planted = np.clip(_smooth_weighted(con, np.ones_like(con), 2.5) * 1.5, 0.0, 1.0)
    wvalid = valid[..., None].astype(np.float64)
    foot_min0 = p0[:, _FEET, 1].min(axis=1)
    ones = np.ones((len(root), 1))
    for it in range(iterations):
        wr, wp = forward_kinematics(rot, root, off)
        if it:  # the root goes down (or up) so that the lowest foot keeps its generated height
            root[:, 1] += _smooth_weighted((foot_min0 - wp[:, _FEET, 1].min(axis=1))[:, None], ones, ROOT_SIGMA)[:, 0]
            wr, wp = forward_kinematics(rot, root, off)
        _, _, right, down, proj, scale = _best_view(wp, cue, valid, views)
        delta2d = _smooth_weighted(cue * scale - proj, wvalid, float(smooth)) * strength
        delta2d[:, 0] = 0.0
        sparse = wp[:, _CUE]
        target = sparse + delta2d[..., :1] * right + delta2d[..., 1:] * down  # (F, 10, 3)
        # head: turn the spine so that hips -> head points at the head's target
        hips, head = wp[:, J["Hips"]], wp[:, J["Head"]]
        turn = _limit_angle(rotation_between(head - hips, target[:, 1] - hips), MAX_SPINE_DEG)
        has_head = (np.abs(delta2d[:, 1]).sum(-1) > 0)[:, None, None]
        world = wr.copy()
        turn = np.where(has_head, turn, np.eye(3))
        for k in range(J["Spine"], sk.NUM_JOINTS):  # the spine and everything it carries
            if k in (J["Spine"],) or _descends_from(k, J["Spine"]):
                world[:, k] = turn @ world[:, k]
        rot = local_rotations(world)
        wr, wp = forward_kinematics(rot, root, off)
        left = wp[:, J["UpperLeg_L"]] - wp[:, J["UpperLeg_R"]]
        left /= np.maximum(np.linalg.norm(left, axis=-1, keepdims=True), 1e-9)
        world = wr.copy()
        for up, mid, end, cm, ce, leg in _LIMBS:
            if not (np.abs(delta2d[:, [cm, ce]]).sum() > 0):
                continue
            l1, l2 = np.linalg.norm(off[mid]), np.linalg.norm(off[end])
            s, e_now, w_now = wp[:, up], wp[:, mid], wp[:, end]
            e_t = np.where(valid[:, cm, None], target[:, cm], e_now)
            w_t = np.where(valid[:, ce, None], target[:, ce], w_now)
            if leg:  # planted feet stay put; a moving one never goes below a planted ankle's height
                k = planted[:, 0 if up == J["UpperLeg_L"] else 1, None]
                w_t = k * p0[:, end] + (1 - k) * w_t
                w_t[:, 1] = np.maximum(w_t[:, 1], np.minimum(p0[:, end, 1], ANKLE_FLOOR))
            e, w = _two_bone(s, e_t, w_t, e_now, l1, l2, left, leg)
            r_up = rotation_between(world[:, up] @ off[mid], e - s)
            world[:, up] = r_up @ world[:, up]
            mid_world = world[:, up] @ rot[:, mid]
            r_mid = rotation_between(mid_world @ off[end], w - e)
            world[:, mid] = r_mid @ mid_world
            if not leg:  # the hand keeps its local rotation
                world[:, end] = world[:, mid] @ rot[:, end]
                for k in range(end + 1, sk.NUM_JOINTS):
                    if _descends_from(k, end):
                        world[:, k] = world[:, sk.PARENTS[k]] @ rot[:, k]
            # feet keep their world rotation (planted feet stay flat): world[:, end] unchanged
        rot = local_rotations(world)
    rot = _low_pass_corrections(motion.rotations, rot, CORRECTION_SIGMA)
    root_shift = root[:, 1] - motion.root_positions[:, 1]
    out = Motion(rot, root, motion.fps, off.copy())
    wp = out.joints()
    after = _best_view(wp, cue, valid, views)
    report.update(jd_min_after=after[1], view_after=after[0],
                  mean_shift_m=float(np.linalg.norm(wp - p0, axis=-1).mean()),
                  planted_share=float(con.mean()), max_root_shift_m=float(np.abs(root_shift).max()))
    return out, report


def _low_pass_corrections(before: np.ndarray, after: np.ndarray, sigma: float) -> np.ndarray:
    """Local rotations whose correction ``after @ before^T`` (per joint, in the parent's frame) is
    Gaussian-smoothed over time (quaternions, signs aligned to the identity): the refinement only
    adds slow changes and never its own jitter."""
    if sigma <= 0:
        return after
    q = matrix_to_quat(after @ np.swapaxes(before, -1, -2))
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    q = _smooth_weighted(q, np.ones(q.shape[:-1] + (1,)), sigma)
    q /= np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)
    return quat_to_matrix(q) @ before


def _descends_from(k: int, a: int) -> bool:
    p = sk.PARENTS[k]
    while p >= 0:
        if p == a:
            return True
        p = sk.PARENTS[p]
    return False
