"""Procedural motion (:mod:`anyact_training.synth.motion`): the body (rest frames, bone lengths), small
rotation and easing helpers, the pose specification and its assembly into a Motion, and the building
blocks the families share (planted feet, standing, arms, head)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.ik import two_bone_ik
from anyact_runtime.motion.motion import Motion, forward_kinematics, local_rotations
from anyact_runtime.motion.rotations import axis_rotation, yaw_matrix

FPS = 20.0
GRAVITY = 9.81
_J = sk.JOINT_INDEX
HIPS, SPINE, CHEST, NECK, HEAD = _J["Hips"], _J["Spine"], _J["Chest"], _J["Neck"], _J["Head"]
LEGS = ((_J["UpperLeg_L"], _J["LowerLeg_L"], _J["Foot_L"], _J["Toes_L"]),
         (_J["UpperLeg_R"], _J["LowerLeg_R"], _J["Foot_R"], _J["Toes_R"]))
ARMS = ((_J["Shoulder_L"], _J["UpperArm_L"], _J["LowerArm_L"], _J["Hand_L"]),
         (_J["Shoulder_R"], _J["UpperArm_R"], _J["LowerArm_R"], _J["Hand_R"]))
SIDE = (1.0, -1.0)   # +1 left (+x at rest), -1 right

# Flat foot on the floor, as in the mocap (its lowest ankle / toe heights, metres).
ANKLE_HEIGHT = 0.1174
TOE_HEIGHT = 0.0425


# ----------------------------------------------------------------------------------------------
# Rest frames: each joint's world rotation in the rest pose (facing +z), from the data's axes
# ----------------------------------------------------------------------------------------------

def _rest_frames() -> np.ndarray:
    x, y, z = np.eye(3)
    foot_len = np.linalg.norm(sk.OFFSETS[_J["Toes_L"]])
    pitch = math.asin((ANKLE_HEIGHT - TOE_HEIGHT) / foot_len)  # foot bone below horizontal when flat
    toe_pitch = math.radians(28.7)                             # the toe's own axis, from the data
    fl = np.array([0.0, -math.sin(pitch), math.cos(pitch)])
    tl = np.array([0.0, -math.sin(toe_pitch), math.cos(toe_pitch)])
    cols = {
        "joint_Root": (x, y, z),
        "Hips": (y, -x, z),
        **{n: (y, z, x) for n in ("Spine", "Chest", "Neck", "Head")},
        "Shoulder_L": (x, y, z), "Shoulder_R": (x, -y, -z),
        **{n: (-y, x, z) for n in ("UpperArm_L", "LowerArm_L", "Hand_L", "UpperLeg_L", "LowerLeg_L")},
        **{n: (y, x, -z) for n in ("UpperArm_R", "LowerArm_R", "Hand_R", "UpperLeg_R", "LowerLeg_R")},
        "Foot_L": (fl, x, np.cross(fl, x)), "Foot_R": (-fl, x, np.cross(-fl, x)),
        "Toes_L": (tl, x, np.cross(tl, x)), "Toes_R": (-tl, x, np.cross(-tl, x)),
    }
    w0 = np.stack([np.stack(cols[n], axis=-1) for n in sk.JOINT_NAMES])
    assert np.allclose(np.linalg.det(w0), 1.0)
    return w0


W0 = _rest_frames()
W0.setflags(write=False)
# Each joint's offset from its parent in rest-pose body axes.
REST_VEC = np.stack([W0[p] @ sk.OFFSETS[j] if p >= 0 else sk.OFFSETS[j] for j, p in enumerate(sk.PARENTS)])
REST_VEC.setflags(write=False)
L_THIGH = float(np.linalg.norm(sk.OFFSETS[_J["LowerLeg_L"]]))
L_SHIN = float(np.linalg.norm(sk.OFFSETS[_J["Foot_L"]]))
L_UPPER = tuple(float(np.linalg.norm(sk.OFFSETS[a[2]])) for a in ARMS)
L_FORE = tuple(float(np.linalg.norm(sk.OFFSETS[a[3]])) for a in ARMS)
_LEG_LEN = L_THIGH + L_SHIN


def leg_reach(knee_deg: float) -> float:
    """Hip-to-ankle distance of a leg bent by ``knee_deg``."""
    k = math.radians(knee_deg)
    return math.sqrt(L_THIGH ** 2 + L_SHIN ** 2 + 2 * L_THIGH * L_SHIN * math.cos(k))


# ----------------------------------------------------------------------------------------------
# Small helpers: rotations in body axes, easing, keyframes
# ----------------------------------------------------------------------------------------------

def rx(a):
    return axis_rotation("X", a)


def ry(a):
    return axis_rotation("Y", a)


def _rz(a):
    return axis_rotation("Z", a)


_MIRROR_SIGNS = np.outer([-1.0, 1.0, 1.0], [-1.0, 1.0, 1.0])


def mirror(r: np.ndarray) -> np.ndarray:
    """A left-side rotation reflected through the sagittal plane (the right side's): M r M, M = diag(-1, 1, 1)."""
    return r * _MIRROR_SIGNS


def joint(flex, side, twist) -> np.ndarray:
    """Trunk-type joint: flexion (+ forward) about x, side bend (+ to the right) about z, twist about y."""
    return rx(flex) @ _rz(side) @ ry(twist)


def shoulder_rotation(elev, plane, rot) -> np.ndarray:
    """Left shoulder: elevation ``elev`` in the plane ``plane`` (0 = frontal / abduction, pi/2 =
    sagittal / forward flexion; a pure swing about a horizontal axis), after an axial rotation
    ``rot`` (negative = internal)."""
    return ry(-plane) @ _rz(elev) @ ry(plane + rot)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True).clip(1e-12)


def _frame(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Rotation matrices with columns x, y, x cross y (x, y orthonormal)."""
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def apply(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", m, v)


def ease(x):
    """Quintic smoothstep on [0, 1] (clipped outside): zero velocity and acceleration at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def keys(t: np.ndarray, times, values) -> np.ndarray:
    """Pose-to-pose interpolation: ``values[k]`` (K, ...) at ``times[k]`` (increasing), eased between."""
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    span = times[i + 1] - times[i]
    u = np.where(span > 0, (t - times[i]) / np.where(span > 0, span, 1.0), 1.0)
    w = ease(u).reshape(t.shape + (1,) * (values.ndim - 1))
    return values[i] + w * (values[i + 1] - values[i])


def bump(u):
    """(1 - cos 2 pi u) / 2: 0 at both ends of [0, 1] with zero slope, 1 in the middle."""
    return 0.5 * (1.0 - np.cos(2 * np.pi * u))


def rand_u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def deg(rng: np.random.Generator, lo: float, hi: float) -> float:
    return math.radians(rng.uniform(lo, hi))


# ----------------------------------------------------------------------------------------------
# The pose specification and its assembly into a Motion
# ----------------------------------------------------------------------------------------------

def _arm_channels(f: int) -> dict:
    z = np.zeros(f)
    return {k: z.copy() for k in ("clav_elev", "clav_fwd", "elev", "plane", "rot", "elbow", "wrist")}


@dataclass
class Spec:
    """Everything a take is made of, in the take's own facing frame (x left, z forward)."""

    t: np.ndarray
    root: np.ndarray                  # (F, 3) joint_Root
    pelvis: np.ndarray                # (F, 3) pitch (+ forward), roll (+ to the right), yaw
    spine: np.ndarray                 # (F, 3) flex, side, twist: Spine joint
    chest: np.ndarray
    neck: np.ndarray
    head: np.ndarray
    arms: list                        # per side: _arm_channels (left-side convention) + options
    toes: list                        # per side (F, 3) toe target
    foot_yaw: list                    # per side (F,) signed yaw of the foot
    foot_pitch: list                  # per side (F,) heel raise / plantar flexion (+ toes down)
    toe_bend: list                    # per side (F,) toe extension at the ball of the foot
    knee_out: list                    # per side (F,) knee direction turned outwards
    contact: np.ndarray               # (F, 2) bool

    @property
    def frames(self) -> int:
        return len(self.t)

    @classmethod
    def neutral(cls, t: np.ndarray) -> Spec:
        f = len(t)
        z3 = np.zeros((f, 3))
        return cls(t=t, root=z3.copy(), pelvis=z3.copy(), spine=z3.copy(), chest=z3.copy(), neck=z3.copy(),
                   head=z3.copy(), arms=[_arm_channels(f), _arm_channels(f)],
                   toes=[z3.copy(), z3.copy()], foot_yaw=[np.zeros(f), np.zeros(f)],
                   foot_pitch=[np.zeros(f), np.zeros(f)], toe_bend=[np.zeros(f), np.zeros(f)],
                   knee_out=[np.zeros(f), np.zeros(f)], contact=np.zeros((f, 2), bool))

    def pelvis_matrix(self) -> np.ndarray:
        p = self.pelvis
        return ry(p[:, 2]) @ rx(p[:, 0]) @ _rz(p[:, 1])

    def foot_matrix(self, s: int) -> np.ndarray:
        return ry(self.foot_yaw[s]) @ rx(self.foot_pitch[s])

    def ankle_targets(self, s: int) -> np.ndarray:
        return self.toes[s] - apply(self.foot_matrix(s), REST_VEC[LEGS[s][3]])


def hip_offsets(pelvis: np.ndarray) -> np.ndarray:
    """(F, 2, 3): hip joints relative to joint_Root for pelvis rotations (F, 3, 3)."""
    return np.stack([sk.OFFSETS[HIPS] + apply(pelvis, REST_VEC[LEGS[s][0]]) for s in (0, 1)], axis=1)


def max_root_height(spec: Spec, reach: float, sides=(0, 1), only_contact: bool = True) -> np.ndarray:
    """(F,) highest root height at which the listed legs reach their ankle targets with the
    hip-ankle distance ``reach`` (inf where no listed leg is in contact and only_contact)."""
    off = hip_offsets(spec.pelvis_matrix())
    out = np.full(spec.frames, np.inf)
    for s in sides:
        a = spec.ankle_targets(s)
        dx = spec.root[:, 0] + off[:, s, 0] - a[:, 0]
        dz = spec.root[:, 2] + off[:, s, 2] - a[:, 2]
        h = a[:, 1] - off[:, s, 1] + np.sqrt(np.clip(reach ** 2 - dx ** 2 - dz ** 2, 0.0, None))
        if only_contact:
            h = np.where(spec.contact[:, s], h, np.inf)
        out = np.minimum(out, h)
    return out


def _two_bone(root: np.ndarray, target: np.ndarray, l1: float, l2: float, pole: np.ndarray,
              hinge_sign: float) -> tuple[np.ndarray, np.ndarray]:
    """Two-bone IK. Returns the body-axes world rotations of the upper and lower bone, whose rest
    direction is -y and whose hinge is the rest x axis; the middle joint bends towards ``pole``
    (knees: hinge_sign +1, pole forward; elbows: -1, pole backwards). Out-of-reach targets get a
    straight limb pointing at them."""
    mid, end, u = two_bone_ik(root, target, l1, l2, pole)
    dh = unit(target - root)
    d1 = (mid - root) / l1
    d2 = unit(end - mid)
    h = hinge_sign * unit(np.cross(u, dh))
    return _frame(h, -d1), _frame(h, -d2)


def to_local(g: np.ndarray) -> np.ndarray:
    """Body-axes world rotations (F, 22, 3, 3) -> local joint rotations: W = G W0, R_j = W_p^T W_j."""
    return local_rotations(g @ W0)


def _arm_matrices(ch: dict, s: int) -> tuple[np.ndarray, ...]:
    clav = _rz(ch["clav_elev"]) @ ry(-ch["clav_fwd"])
    shoulder = ch["shoulder"] if "shoulder" in ch else shoulder_rotation(ch["elev"], ch["plane"], ch["rot"])
    elbow = rx(-ch["elbow"])
    wrist = rx(-ch["wrist"])
    if s == 1:
        return tuple(mirror(m) for m in (clav, shoulder, elbow, wrist))
    return clav, shoulder, elbow, wrist


def upper_body(spec: Spec) -> tuple[np.ndarray, np.ndarray]:
    """Body-axes world rotations (F, 22, 3, 3) of pelvis, trunk, head and angle-driven arms (legs
    at rest), and the world joint positions they give."""
    f = spec.frames
    g = np.tile(np.eye(3), (f, sk.NUM_JOINTS, 1, 1))
    g[:, HIPS] = spec.pelvis_matrix()
    for j, ang in ((SPINE, spec.spine), (CHEST, spec.chest), (NECK, spec.neck), (HEAD, spec.head)):
        g[:, j] = g[:, sk.PARENTS[j]] @ joint(ang[:, 0], ang[:, 1], ang[:, 2])
    for s, (clav_j, up_j, lo_j, hand_j) in enumerate(ARMS):
        mats = _arm_matrices(spec.arms[s], s)
        for j, m in zip((clav_j, up_j, lo_j, hand_j), mats):
            g[:, j] = g[:, sk.PARENTS[j]] @ m
    _, wp = forward_kinematics(to_local(g), spec.root)
    return g, wp


def assemble(spec: Spec, yaw: float, origin: np.ndarray) -> Motion:
    f = spec.frames
    g, wp = upper_body(spec)
    for s, (up_j, lo_j, foot_j, toe_j) in enumerate(LEGS):
        foot = spec.foot_matrix(s)
        ko = spec.knee_out[s]
        pole = apply(g[:, HIPS], np.stack([SIDE[s] * np.sin(ko), np.zeros(f), np.cos(ko)], -1))
        g[:, up_j], g[:, lo_j] = _two_bone(wp[:, up_j], spec.ankle_targets(s), L_THIGH, L_SHIN, pole, 1.0)
        g[:, foot_j] = foot
        g[:, toe_j] = foot @ rx(-spec.toe_bend[s])
    for s, (_, up_j, lo_j, hand_j) in enumerate(ARMS):
        ik = spec.arms[s].get("ik")
        if ik is None:
            continue
        target, pole, hand = ik
        g[:, up_j], g[:, lo_j] = _two_bone(wp[:, up_j], target, L_UPPER[s], L_FORE[s], pole, -1.0)
        g[:, hand_j] = hand if hand is not None else g[:, lo_j]
    rot = to_local(g)
    turn = yaw_matrix(yaw)
    rot[:, HIPS] = turn @ rot[:, HIPS]
    root = apply(turn, spec.root) + origin
    return Motion(rot, root, FPS)


# ----------------------------------------------------------------------------------------------
# Shared building blocks
# ----------------------------------------------------------------------------------------------

def _plant(spec: Spec, s: int, ankle_xz, yaw, frames=None) -> None:
    """Put foot ``s`` flat on the floor with its ankle over ``ankle_xz`` (x, z), toes turned by ``yaw``."""
    sel = slice(None) if frames is None else frames
    ankle = np.array([ankle_xz[0], ANKLE_HEIGHT, ankle_xz[1]])
    spec.toes[s][sel] = ankle + ry(yaw) @ REST_VEC[LEGS[s][3]]
    spec.foot_yaw[s][sel] = yaw
    spec.foot_pitch[s][sel] = 0.0
    spec.toe_bend[s][sel] = 0.0
    spec.contact[sel, s] = True


def standing(rng: np.random.Generator, t: np.ndarray, params: dict, width=(0.08, 0.15),
              toe_out=(0.0, 15.0)) -> Spec:
    """Feet planted flat at a random stance, slow postural sway of the hips; root height not set."""
    spec = Spec.neutral(t)
    w = rand_u(rng, *width)
    out = deg(rng, *toe_out)
    params.update(stance_half_width_m=round(w, 3), toe_out_deg=round(math.degrees(out), 1))
    for s in (0, 1):
        _plant(spec, s, (SIDE[s] * w, rand_u(rng, -0.02, 0.02)), SIDE[s] * (out + deg(rng, -3, 3)))
    fs, ph = rand_u(rng, 0.15, 0.35), rand_u(rng, 0, 2 * np.pi)
    spec.root[:, 0] = rand_u(rng, 0.003, 0.012) * np.sin(2 * np.pi * fs * t + ph)
    spec.root[:, 2] = rand_u(rng, 0.002, 0.008) * np.sin(2 * np.pi * fs * 0.7 * t + 2 * ph)
    spec.pelvis[:, 1] = -1.0 * spec.root[:, 0]    # rad per metre: the pelvis tilts a little with the shift
    return spec


def fit_standing_height(spec: Spec, knee_deg: float, offset: np.ndarray | float = 0.0) -> float:
    """Set root height = H + offset with the largest H at which every planted leg still bends at
    least ``knee_deg``; then lower any frame that would still overstretch. Returns H."""
    spec.root[:, 1] = 0.0
    h_max = max_root_height(spec, leg_reach(knee_deg))
    offset = np.broadcast_to(np.asarray(offset, dtype=np.float64), h_max.shape)
    finite = np.isfinite(h_max)
    base = float(np.min(h_max[finite] - offset[finite])) if finite.any() else 0.0
    spec.root[:, 1] = base + offset
    keep_reach(spec)
    return base


def keep_reach(spec: Spec, knee_deg: float = 2.0) -> None:
    """Safety net: frames whose planted legs could not reach are lowered just enough."""
    y = spec.root[:, 1].copy()
    spec.root[:, 1] = 0.0
    h = max_root_height(spec, leg_reach(knee_deg))
    spec.root[:, 1] = np.minimum(y, h)


def relaxed_arms(rng: np.random.Generator, spec: Spec, style: str = "relaxed") -> None:
    """Idle arm carriage: hanging ("relaxed"), elbows bent ("bent"), held out ("out")."""
    for s in (0, 1):
        ch = spec.arms[s]
        if style == "relaxed":
            ch["elev"][:] = deg(rng, 6, 14)
            ch["plane"][:] = deg(rng, 10, 45)
            ch["elbow"][:] = deg(rng, 8, 25)
        elif style == "bent":
            ch["elev"][:] = deg(rng, 10, 25)
            ch["plane"][:] = deg(rng, 50, 80)
            ch["elbow"][:] = deg(rng, 75, 100)
            ch["rot"][:] = deg(rng, -25, -5)
        elif style == "out":
            ch["elev"][:] = deg(rng, 35, 65)
            ch["plane"][:] = deg(rng, 0, 25)
            ch["elbow"][:] = deg(rng, 10, 35)
        else:
            raise ValueError(style)
        ch["wrist"][:] = deg(rng, 0, 15)


def hands_on_hips(spec: Spec) -> None:
    """Both hands on the iliac crests (arm IK relative to the pelvis), elbows out and back."""
    pelvis = spec.pelvis_matrix()
    hips = spec.root + sk.OFFSETS[HIPS]
    for s in (0, 1):
        target = hips + apply(pelvis, np.array([SIDE[s] * 0.17, 0.05, 0.02]))
        pole = apply(pelvis, np.array([SIDE[s] * 0.8, 0.0, -1.0]))
        spec.arms[s]["ik"] = (target, pole, None)
        spec.arms[s]["elev"][:] = math.radians(40.0)   # used only until the IK overrides the arm


def head_level(spec: Spec, share: float = 0.8) -> None:
    """Neck and head counter most of the trunk's forward pitch so the gaze stays ahead."""
    total = spec.pelvis[:, 0] + spec.spine[:, 0] + spec.chest[:, 0]
    spec.neck[:, 0] += -0.55 * share * total
    spec.head[:, 0] += -0.45 * share * total
