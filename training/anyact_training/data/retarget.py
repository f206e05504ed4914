"""Retarget a :class:`~anyact_training.data.mocap_readers.SourceTake` (any rig) onto the 22-joint skeleton.

    motion = retarget(read_bvh_take("02_01.bvh"))          # the rig is recognised by its joint names
    motion = retarget(read_asf_amc("HDM_bd.asf", "HDM_bd_squat1Reps_001_120.amc"), rig="asf31")

Method (numpy, per frame, exact FK on our skeleton, so bone lengths are ours by construction):

1. **Joint map per rig** (:data:`RIGS`): each of our joints but ``joint_Root`` names one source
   joint (Reallusion CC_Base for the CMU BVHs, the 31-bone CMU/HDM05 ASF skeleton, and the
   identity for rigs with the Bandai-Namco names).
2. **Rest-pose frames**: for each mapped joint, the world rotation it has in a common T-pose
   (y up, facing +z, left towards +x; arms along +/-x, legs down, feet forward). A rig's table
   says which of the joint's *local* axes points where in that T-pose (e.g. the Bandai thigh's
   local x points down and its local y to the left; CC_Base's thigh local y points down and its
   local -x to the left), read off a standing frame of each rig's own data and exact up to a
   rotation of the arms about the forward axis (standing = T-pose with the arms lowered about
   the forward axis; below the shoulder our arm's forward axis is turned 31 degrees about the bone
   so that elbows hinge about the same local axis in all three rigs). For ASF rigs the zero pose
   already is that T-pose with world-aligned joint frames (see mocap_readers), so their rest
   frames are identity.
3. **Rotation transfer**: world rotation of our joint j = W_src(t) A_src^T A_ours, i.e. the
   source joint's rotation away from its T-pose applied to our joint's T-pose frame; then a
   shortest-arc **swing** turns our bone (joint -> its child) onto the source's actual direction
   between the mapped joints, so every bone points where the source's does even when the rigs'
   bones or intermediate joints differ. The Hips take the source's right -> left hip line exactly
   and the transferred spine direction bent as far as the source's spine base moved off its rigid
   rest place on the source hip joint (CC_Base bends at a Waist joint between them). End joints
   Head and Hands keep the transferred rotation. The **Toes keep only their hinge**: in the Bandai
   data the toe bends about its local y axis alone (17 ± 7 degrees; the axis varies by under 0.03),
   so from other rigs the transferred toe rotation is reduced to its part about that axis
   (swing-twist). The rest, abduction and twist the models never saw, had put HDM05's toe
   features 50 standard deviations off the training data. The Toes are leaves, so no joint
   position changes. Feet go flat to flat: rigs place the ankle
   and ball joints differently (the ankle -> ball bone of a planted foot points 39.6 degrees down
   in our skeleton, 13 in CC_Base, 30 in HDM05's ASF), so the foot and toe directions are pitched
   by the difference about the foot's left axis.
4. **Root**: our Hips follow the source's mapped hip joint scaled by the leg-length ratio
   (ours / the source's, thigh + shin, median over frames): the root track, its speed and its
   height scale with the legs. ``joint_Root`` is the point ``OFFSETS[Hips]`` below the Hips (as in
   ``Motion.from_bvh_data``).
5. **Ground** (:func:`ground`): the floor is y = 0 and, as in the Bandai data this skeleton comes
   from, a planted foot has its ankle (``Foot``) joint at 11.74 cm and its ``Toes`` joint at
   4.25 cm (medians over the Bandai takes' slow-foot frames). One vertical offset per take puts the
   take's foot contacts there; then per frame, feet that penetrate the floor are lifted and a slowly
   moving foot that floats a little (< 8 cm) is lowered to within 1 cm, both by moving the root.

A take with the Bandai names retargeted with the identity map reproduces the source (< 1 mm).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from anyact_runtime.errors import AnyActError
from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.motion import Motion, local_rotations
from anyact_runtime.motion.rotations import matrix_to_quat, quat_to_matrix, rotation_between

from .mocap_readers import SourceTake


class RetargetError(AnyActError):
    """A take that cannot be retargeted (unknown rig, missing joints); the message names the take."""


# ---- the common T-pose, by our joint --------------------------------------------------------
# T-pose world directions of the two axes named in each rig table.
_VEC = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def _vec(s) -> np.ndarray:
    """'x', '-y', '+Z', ... or an explicit 3-vector."""
    if not isinstance(s, str):
        v = np.asarray(s, dtype=np.float64)
        return v / np.linalg.norm(v)
    sign = -1.0 if s.startswith("-") else 1.0
    return sign * np.array(_VEC[s.lstrip("+-").lower()])


def _group(names, axes):
    return {n: axes for n in names}


_SPINE = ("Hips", "Spine", "Chest", "Neck", "Head")
_ARM_L = ("Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L")
_ARM_R = ("Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R")
_LEG_L, _LEG_R = ("UpperLeg_L", "LowerLeg_L"), ("UpperLeg_R", "LowerLeg_R")
_FOOT_L, _FOOT_R = ("Foot_L", "Toes_L"), ("Foot_R", "Toes_R")

_S31, _C31 = float(np.sin(np.radians(31.0))), float(np.cos(np.radians(31.0)))

# Per rig: our joint -> ((local axis, T-pose direction), (local axis, T-pose direction)) of the
# mapped source joint. The first pair is kept exactly, the second orthogonalised against it.
# Our skeleton's own joint frames (the Bandai-Namco rig's).
BANDAI_AXES: dict[str, tuple] = {
    "Hips": (("x", "+Y"), ("-y", "+X")),
    **_group(_SPINE[1:], (("x", "+Y"), ("z", "+X"))),
    "Shoulder_L": (("x", "+X"), ("z", "+Z")),
    "Shoulder_R": (("-x", "-X"), ("-z", "+Z")),
    # below the shoulder the arm's forward axis is local z turned 31 degrees about the bone: with it
    # the elbow hinges about local y in the CMU and HDM05 takes too, as in the Bandai data (measured)
    **_group(_ARM_L[1:], (("x", "+X"), ((0.0, -_S31, _C31), "+Z"))),
    **_group(_ARM_R[1:], (("-x", "-X"), ((0.0, _S31, -_C31), "+Z"))),
    **_group(_LEG_L, (("x", "-Y"), ("y", "+X"))),
    **_group(_LEG_R, (("-x", "-Y"), ("y", "+X"))),
    **_group(_FOOT_L, (("x", "+Z"), ("y", "+X"))),
    **_group(_FOOT_R, (("-x", "+Z"), ("y", "+X"))),
}
# Reallusion CC_Base (the CMU BVHs): every bone along its local +y.
CC_BASE_AXES = {
    **_group(_SPINE, (("y", "+Y"), ("x", "+X"))),
    **_group(_ARM_L, (("y", "+X"), ("z", "+Z"))),
    **_group(_ARM_R, (("y", "-X"), ("z", "+Z"))),
    **_group(_LEG_L + _LEG_R, (("y", "-Y"), ("-x", "+X"))),
    **_group(_FOOT_L + _FOOT_R, (("y", "+Z"), ("-x", "+X"))),
}


@dataclass(frozen=True)
class RigMap:
    """How one source rig maps onto our skeleton.

    joints: our joint name -> source joint name, for every joint but joint_Root.
    axes: per our joint, the mapped source joint's local axes in the T-pose (see BANDAI_AXES);
    None when the source's zero pose is the T-pose with world-aligned frames (ASF/AMC)."""

    name: str
    joints: dict[str, str]
    axes: dict[str, tuple] | None
    foot_pitch: float = 39.6   # degrees below horizontal of the ankle -> ball bone of a planted flat foot
    toes_pitch: float = 23.0   # ... and of the toe joint's forward axis

    def __post_init__(self) -> None:
        want = set(sk.JOINT_NAMES[1:])
        if set(self.joints) != want:
            raise ValueError(f"rig {self.name!r}: joint map must cover {sorted(want)}; "
                             f"missing {sorted(want - set(self.joints))}, extra {sorted(set(self.joints) - want)}")
        if self.axes is not None and set(self.axes) != want:
            raise ValueError(f"rig {self.name!r}: axes must cover every mapped joint; missing {sorted(want - set(self.axes))}")


def _cc(side: str, part: str) -> str:
    return f"CC_Base_{side}_{part}"


# Flat-foot pitches (medians over planted frames of each rig's takes): ours / Bandai 39.6 and 23.0
# degrees, CC_Base 13 and -5, HDM05's ASF 30 and -8. Feet are transferred flat to flat.
BANDAI_RIG = RigMap("bandai", {n: n for n in sk.JOINT_NAMES[1:]}, BANDAI_AXES)
OUR_FOOT_PITCH, OUR_TOES_PITCH = BANDAI_RIG.foot_pitch, BANDAI_RIG.toes_pitch
CC_BASE_RIG = RigMap("cc_base", {
    "Hips": "CC_Base_Hip", "Spine": "CC_Base_Spine01", "Chest": "CC_Base_Spine02",
    "Neck": "CC_Base_NeckTwist01", "Head": "CC_Base_Head",
    **{f"{ours}_{s}": _cc(s, theirs) for s in "LR" for ours, theirs in (
        ("Shoulder", "Clavicle"), ("UpperArm", "Upperarm"), ("LowerArm", "Forearm"), ("Hand", "Hand"),
        ("UpperLeg", "Thigh"), ("LowerLeg", "Calf"), ("Foot", "Foot"), ("Toes", "ToeBase"))},
}, CC_BASE_AXES, foot_pitch=13.0, toes_pitch=-5.0)
# The 31-bone CMU / HDM05 ASF skeleton; joints sit at bone starts (mocap_readers), so "lfemur" is
# the hip joint, "ltibia" the knee, "lfoot" the ankle, "ltoes" the ball of the foot.
ASF31_RIG = RigMap("asf31", {
    "Hips": "root", "Spine": "upperback", "Chest": "thorax", "Neck": "lowerneck", "Head": "head",
    **{f"{ours}_{s}": f"{s.lower()}{theirs}" for s in "LR" for ours, theirs in (
        ("Shoulder", "clavicle"), ("UpperArm", "humerus"), ("LowerArm", "radius"), ("Hand", "wrist"),
        ("UpperLeg", "femur"), ("LowerLeg", "tibia"), ("Foot", "foot"), ("Toes", "toes"))},
}, None, foot_pitch=30.0, toes_pitch=-8.0)
RIGS: dict[str, RigMap] = {r.name: r for r in (BANDAI_RIG, CC_BASE_RIG, ASF31_RIG)}

# The direction each of our joints is swung onto: (from, to) joints, our names; "from" = the joint
# itself for a bone to its child. End joints (not listed) keep the transferred rotation; the Hips
# have their own rule (`_hips`).
SWING: dict[str, tuple[str, str]] = {
    "Spine": ("Spine", "Chest"), "Chest": ("Chest", "Neck"), "Neck": ("Neck", "Head"),
    **{f"{a}_{s}": (f"{a}_{s}", f"{b}_{s}") for s in "LR" for a, b in (
        ("Shoulder", "UpperArm"), ("UpperArm", "LowerArm"), ("LowerArm", "Hand"),
        ("UpperLeg", "LowerLeg"), ("LowerLeg", "Foot"), ("Foot", "Toes"))},
}

# Ground contact heights of this skeleton (metres): a planted foot's Foot and Toes joints, medians
# over the Bandai-Namco takes' slow-foot frames (the joints sit inside the foot, above the sole).
FOOT_CONTACT_HEIGHT = 0.1174
TOES_CONTACT_HEIGHT = 0.0425
CONTACT_SPEED = 0.3    # m/s: a foot joint slower than this may be standing on the floor
FLOAT_TOL = 0.01       # a slow foot up to this high above its contact height is left alone
FLOAT_MAX = 0.08       # ... higher than this it is deliberately lifted (a step, a kick) and left alone
PENETRATION_TOL = 0.005


def _basis(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Orthonormal frames (..., 3, 3) with columns (a, b orthogonalised, a x b)."""
    e1 = a / np.linalg.norm(a, axis=-1, keepdims=True).clip(1e-12)
    b = b - (b * e1).sum(-1, keepdims=True) * e1
    e2 = b / np.linalg.norm(b, axis=-1, keepdims=True).clip(1e-12)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=-1)


def tpose_frame(axes: tuple) -> np.ndarray:
    """World rotation of a joint in the T-pose, from its ((local axis, direction), (local, direction))."""
    (la, wa), (lb, wb) = axes
    return _basis(_vec(wa), _vec(wb)) @ _basis(_vec(la), _vec(lb)).T


def rest_frames(rig: RigMap) -> dict[str, np.ndarray]:
    """Our joint name -> the mapped source joint's world rotation in the T-pose (its rest frame)."""
    if rig.axes is None:
        return {n: np.eye(3) for n in rig.joints}
    return {n: tpose_frame(rig.axes[n]) for n in rig.joints}


TARGET_REST = {n: tpose_frame(BANDAI_AXES[n]) for n in sk.JOINT_NAMES[1:]}


def detect_rig(take: SourceTake) -> RigMap:
    """The rig whose mapped joint names all occur in the take."""
    names = set(take.names)
    for rig in RIGS.values():
        if set(rig.joints.values()) <= names:
            return rig
    raise RetargetError(f"{take.path}: no known rig has all its joints in this take ({len(take.names)} joints, "
                        f"e.g. {take.names[:6]}); known rigs: {sorted(RIGS)}")


def _resolve(take: SourceTake, rig: RigMap | str | None) -> RigMap:
    if rig is None:
        return detect_rig(take)
    if isinstance(rig, str):
        if rig not in RIGS:
            raise RetargetError(f"{take.path}: unknown rig {rig!r}; known rigs: {sorted(RIGS)}")
        return RIGS[rig]
    return rig


def _target_local_vector(name: str) -> np.ndarray:
    """Our skeleton's SWING vector of joint `name` in that joint's frame."""
    a, b = SWING[name]
    j = sk.JOINT_INDEX[name]
    pa = np.zeros(3) if a == name else sk.OFFSETS[sk.JOINT_INDEX[a]]
    pb = np.zeros(3) if b == name else sk.OFFSETS[sk.JOINT_INDEX[b]]
    for k in (a, b):
        if k != name and sk.PARENTS[sk.JOINT_INDEX[k]] != j:
            raise ValueError(f"SWING[{name!r}] must name the joint or its children, got {k!r}")
    return pb - pa


_TARGET_SWING = {n: _target_local_vector(n) for n in SWING}


def leg_length(positions: np.ndarray, idx: dict[str, int]) -> float:
    """Median (over frames) thigh + shin length, averaged over both legs. positions (F, J, 3)."""
    total = 0.0
    for s in "LR":
        hip, knee, ankle = (positions[:, idx[f"{n}_{s}"]] for n in ("UpperLeg", "LowerLeg", "Foot"))
        total += float(np.median(np.linalg.norm(knee - hip, axis=-1) + np.linalg.norm(ankle - knee, axis=-1)))
    return total / 2.0


# thigh + shin of our skeleton, averaged over both legs
TARGET_LEG = float(np.mean([np.linalg.norm(sk.OFFSETS[sk.JOINT_INDEX[f"LowerLeg_{s}"]])
                            + np.linalg.norm(sk.OFFSETS[sk.JOINT_INDEX[f"Foot_{s}"]]) for s in "LR"]))


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0 or len(x) < 3:
        return x
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.pad(x, r, mode="edge")
    return np.convolve(pad, k, mode="valid")


def ground_offsets(joints: np.ndarray, fps: float) -> np.ndarray:
    """Vertical root corrections (F,) that put a motion's feet on the floor (see the module doc).

    joints: (F, 22, 3) world positions on our skeleton."""
    feet = joints[:, list(sk.FOOT_JOINTS)]  # Foot_L, Toes_L, Foot_R, Toes_R
    heights = np.array([FOOT_CONTACT_HEIGHT, TOES_CONTACT_HEIGHT] * 2)
    clear = feet[..., 1] - heights                               # (F, 4) above each joint's contact height
    f = len(joints)
    speed = np.linalg.norm(np.gradient(feet, axis=0), axis=-1) * fps if f > 1 else np.zeros((f, 4))
    k = np.argmin(clear, axis=1)
    rows = np.arange(f)
    g = clear[rows, k]                                           # the lowest foot joint's clearance
    contact = speed[rows, k] < CONTACT_SPEED
    if contact.sum() >= max(3, 0.05 * f):
        offset = float(np.quantile(g[contact], 0.1))
    else:                                                        # hardly any contact (a jump cut)
        offset = float(np.quantile(g, 0.05))
    r = g - offset
    lower = np.where(contact & (r > FLOAT_TOL) & (r < FLOAT_MAX), r - FLOAT_TOL, 0.0)
    lower = _smooth(lower, 0.03 * fps)
    after = r - lower
    lift = np.maximum(0.0, -after - PENETRATION_TOL)
    return -offset - lower + lift


def ground(motion: Motion) -> Motion:
    """The same motion with its root moved vertically so its feet are on the floor."""
    dy = ground_offsets(motion.joints(), motion.fps)
    root = motion.root_positions.copy()
    root[:, 1] += dy
    return Motion(motion.rotations, root, motion.fps, motion.skeleton_offsets)


def _chain_vector(take: SourceTake, anc: int, desc: int) -> np.ndarray | None:
    """(F, 3): joint `desc` relative to its ancestor `anc` in `anc`'s frame with every joint between
    them unrotated (the source's rigid rest relation); None if `desc` does not descend from `anc`."""
    trans = take.local_translations()
    vec = np.zeros((take.num_frames, 3))
    k = desc
    while k != anc:
        if k < 0:
            return None
        vec += trans[:, k]
        k = take.parents[k]
    return vec


_HIPS_LAT = sk.OFFSETS[sk.JOINT_INDEX["UpperLeg_L"]] - sk.OFFSETS[sk.JOINT_INDEX["UpperLeg_R"]]
_HIPS_UP = sk.OFFSETS[sk.JOINT_INDEX["Spine"]]


def _hips(w: np.ndarray, w_src: np.ndarray, wp: np.ndarray, src: dict[str, int],
          spine_rest: np.ndarray | None) -> np.ndarray:
    """Our Hips' world rotation: the right -> left hip line exactly as the source's; the spine
    direction as transferred (w) and then bent as far as the source's spine base moved away from
    where it would sit rigidly on the source's hip joint (a bend in joints between them), so that
    neither rig's rest tilt of its lowest spine bone is imposed on the other."""
    lateral = wp[:, src["UpperLeg_L"]] - wp[:, src["UpperLeg_R"]]
    up = w @ _HIPS_UP
    if spine_rest is not None:
        actual = wp[:, src["Spine"]] - wp[:, src["Hips"]]
        rigid = np.einsum("fab,fb->fa", w_src, spine_rest)
        ok = (np.linalg.norm(actual, axis=-1) > 1e-6) & (np.linalg.norm(rigid, axis=-1) > 1e-6)
        bend = rotation_between(np.where(ok[:, None], rigid, 1.0), np.where(ok[:, None], actual, 1.0))
        up = np.einsum("fab,fb->fa", bend, up)
    ok = np.linalg.norm(np.cross(lateral, up), axis=-1) > 1e-9
    lateral = np.where(ok[:, None], lateral, w @ _HIPS_LAT)
    return _basis(lateral, up) @ _basis(_HIPS_LAT, _HIPS_UP).T


def _about_left(world: np.ndarray, name: str, angle: float) -> np.ndarray:
    """(F, 3, 3) rotations by `angle` about joint `name`'s T-pose left axis (+X) as it lies now;
    a positive angle pitches a forward-pointing foot down."""
    axis = world @ (TARGET_REST[name].T @ np.array([1.0, 0.0, 0.0]))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    q = np.concatenate([np.full(axis.shape[:-1] + (1,), np.cos(angle / 2)), np.sin(angle / 2) * axis], axis=-1)
    return quat_to_matrix(q)


def toe_hinge(rot: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) reduced to their twist about the local y axis (the Bandai toe hinge):
    the quaternion (w, x, y, z) -> (w, 0, y, 0) normalised (the identity where both are 0)."""
    q = matrix_to_quat(rot)
    h = np.zeros_like(q)
    h[..., 0], h[..., 2] = q[..., 0], q[..., 2]
    n = np.linalg.norm(h, axis=-1, keepdims=True)
    h = np.where(n > 1e-12, h / np.maximum(n, 1e-12), np.array([1.0, 0.0, 0.0, 0.0]))
    return quat_to_matrix(h)


def retarget(take: SourceTake, rig: RigMap | str | None = None, *, grounded: bool = True) -> Motion:
    """A SourceTake -> a Motion on our 22-joint skeleton at the take's fps (see the module doc)."""
    rig = _resolve(take, rig)
    missing = [s for s in rig.joints.values() if s not in take.names]
    if missing:
        raise RetargetError(f"{take.path}: rig {rig.name!r} needs joint(s) {missing}, not in the take")
    src = {n: take.names.index(s) for n, s in rig.joints.items()}
    wr, wp = take.world()
    f = take.num_frames
    rest_src = rest_frames(rig)
    world = np.empty((f, sk.NUM_JOINTS, 3, 3))
    world[:, 0] = np.eye(3)
    pitch = {"Foot": np.deg2rad(OUR_FOOT_PITCH - rig.foot_pitch), "Toes": np.deg2rad(OUR_TOES_PITCH - rig.toes_pitch)}
    spine_rest = _chain_vector(take, src["Hips"], src["Spine"])
    for j, name in enumerate(sk.JOINT_NAMES[1:], 1):
        w = wr[:, src[name]] @ (rest_src[name].T @ TARGET_REST[name])
        if name == "Hips":
            world[:, j] = _hips(w, wr[:, src["Hips"]], wp, src, spine_rest)
            continue
        extra = pitch.get(name[:-2], 0.0) if name[-2:] in ("_L", "_R") else 0.0
        turn = _about_left(w, name, extra) if extra else None
        if turn is not None and name not in SWING:
            w = turn @ w
        if name in SWING:
            a, b = SWING[name]
            d_src = wp[:, src[b]] - wp[:, src[a]]
            if turn is not None:
                d_src = np.einsum("fab,fb->fa", turn, d_src)
            d_ours = w @ _TARGET_SWING[name]
            ok = np.linalg.norm(d_src, axis=-1) > 1e-6
            d_src = np.where(ok[:, None], d_src, d_ours)
            w = rotation_between(d_ours, d_src) @ w
        world[:, j] = w
    local = local_rotations(world)
    if rig is not BANDAI_RIG:  # see step 3: the toes bend about their local y axis only
        toes = [sk.JOINT_INDEX["Toes_L"], sk.JOINT_INDEX["Toes_R"]]
        local[:, toes] = toe_hinge(local[:, toes])
    src_leg = leg_length(wp, src)
    if not src_leg > 1e-6:
        raise RetargetError(f"{take.path}: the source's legs have zero length")
    scale = TARGET_LEG / src_leg
    hips = sk.JOINT_INDEX["Hips"]
    root = wp[:, src["Hips"]] * scale - sk.OFFSETS[hips]
    motion = Motion(local, root, take.fps)
    return ground(motion) if grounded else motion
