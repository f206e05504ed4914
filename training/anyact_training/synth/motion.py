"""Procedural human motion on the canonical skeleton (issue 10 §1): the families our mocap lacks.

    from anyact_training.synth.motion import FAMILIES, make_take, synthetic_takes
    take = make_take("jumping_jacks", np.random.default_rng(0))     # -> SynthTake
    takes = synthetic_takes(seed=0, per_family=40)                  # deterministic for a seed

Families (:data:`FAMILIES`): ``hop_in_place`` (two-footed), ``hop_forward``, ``hop_one_foot``,
``jumping_jacks``, ``squat``, ``sit_down_stand_up`` (on an invisible chair), ``lie_down_get_up``,
``crawl`` (hands and knees), ``arm_flap`` (frontal plane), ``arm_circle`` (forward / backward),
``head_bob``. Every take is 20 fps, 4-10 s by default (lie_down_get_up 6.5-10 s), starts at a
random place on the floor and faces a random direction; :data:`PARAMETER_RANGES` lists what is
randomised per family, and each take records its own draw in ``SynthTake.params``.

How a take is made (numpy only):

* **Pose layer.** Every joint gets an *anatomical* rotation ``A`` relative to its parent, expressed
  in body axes (x = the character's left, y = up, z = forward at rest; the rest pose stands with
  arms hanging and legs straight). ``W0`` holds each joint's world rotation in that rest pose,
  derived from the mocap's own local-axis conventions (the bone along local x, the hinge axes of
  knees and elbows along local y, ...), so the local rotations written here look like the data's:
  ``R_local[j] = W0[parent]^T A[j] W0[j]``. Trunk, neck, head, clavicles and (most) arms are driven
  by joint angles: flexion about the lateral axis, side bend / abduction about the forward axis,
  twist about the long axis; the shoulder uses plane-of-elevation + elevation + axial rotation, so
  that arms can go overhead without gimbal flips. Right-side angles are the left-side ones mirrored.
* **Time.** Keyframed phases are joined by quintic smoothstep easing (zero velocity and
  acceleration at each key); rhythmic families use smooth periodic profiles of a cycle phase.
* **Hops and jacks.** Each cycle is stance then flight. Flight is ballistic: the root height is
  ``y0 + v0 tau - g tau^2 / 2`` with ``g = 9.81`` and ``v0 = g T_flight / 2``, so the flight time
  fixed by the tempo and flight share sets the jump height. Stance is a spring-mass half sine
  ``-v0 T_c / pi * sin(pi s / T_c)`` (same vertical speed at landing and take-off, upward
  acceleration throughout) plus an optional extra crouch with zero end slopes, small enough that
  the landing never decelerates downwards faster than g. Horizontal root speed is constant
  (ballistic in flight too). Feet land on the balls of the feet, the heel drops mid-stance and
  rises again for the push-off, and in flight the feet follow the body from their take-off to
  their landing offsets with a tuck.
* **Legs.** Two-bone IK from the hip to the ankle target, the knee pointing along the pelvis'
  front (turned out over the toes on request). A foot target is a *toe* position plus a foot
  orientation (yaw, pitch = heel raise); during contact the toe is pinned where it landed and
  lies at the mocap's floor height (toes 4.25 cm, ankle 11.7 cm above y = 0 with a flat foot),
  so planted feet do not move at all. The root height of standing phases is chosen so the
  planted legs can reach (a minimum knee bend), never by stretching a leg.
* **Arms.** Angles, or two-bone IK with the elbow pointing back (hands on hips; planted hands
  when crawling).

Contacts: ``SynthTake.contacts`` (F, 2) bool, left / right foot: the toe joint is pinned on the
floor. The feet's FK never goes below the floor by more than a few millimetres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from anyact_runtime.errors import AnyActError
from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.motion import Motion, forward_kinematics, local_rotations
from anyact_runtime.motion.rotations import axis_rotation, rotation_between, yaw_matrix

__all__ = ["FAMILIES", "FPS", "GRAVITY", "PARAMETER_RANGES", "TEMPO_HZ", "SynthTake", "make_take",
           "synthetic_takes"]

FPS = 20.0
GRAVITY = 9.81
FAMILIES: tuple[str, ...] = (
    "hop_in_place", "hop_forward", "hop_one_foot", "jumping_jacks", "squat", "sit_down_stand_up",
    "lie_down_get_up", "crawl", "arm_flap", "arm_circle", "head_bob",
)
# The tempo each family draws from (Hz) when ``frequency_hz`` is not given: hops per second for
# the hop families, jack cycles (out + in = two hops) for jumping_jacks, repetitions for squat,
# gait cycles for crawl, flaps / circles / nods per second. Families without one are not rhythmic.
TEMPO_HZ: dict[str, tuple[float, float]] = {
    "hop_in_place": (1.2, 2.5),
    "hop_forward": (1.2, 2.2),
    "hop_one_foot": (1.5, 2.5),
    "jumping_jacks": (0.7, 1.25),
    "squat": (0.25, 0.6),
    "crawl": (0.4, 1.0),
    "arm_flap": (0.8, 2.5),
    "arm_circle": (0.5, 2.0),
    "head_bob": (1.0, 2.5),
}
_SECONDS = {f: (4.0, 10.0) for f in FAMILIES}
_SECONDS["lie_down_get_up"] = (6.5, 10.0)
_SECONDS["sit_down_stand_up"] = (4.5, 10.0)
MIN_SECONDS, MAX_SECONDS = 2.0, 60.0

# What each family randomises (documentation; the draws happen in the family functions below).
PARAMETER_RANGES: dict[str, dict[str, str]] = {
    "all": {
        "duration_s": "4-10 (lie_down_get_up 6.5-10, sit_down_stand_up 4.5-10), or `seconds`",
        "facing": "0-360 deg", "start": "x, z in [-1, 1] m",
        "stance_half_width_m": "0.08-0.15 (standing families)", "toe_out_deg": "0-15",
        "standing_knee_bend_deg": "4-12",
    },
    "hop_in_place": {"tempo_hz": "1.2-2.5 hops/s", "flight_share": "max(0.4, 0.2 s x tempo)-0.6 of a cycle",
                     "jump_height_m": "g T_f^2 / 8: ~0.05-0.31", "extra_crouch": "0-0.8 g T_c^2 / (2 pi^2)",
                     "heel_drop": "flat or on the balls of the feet", "tuck_m": "0-0.12",
                     "arms": "swing, relaxed, bent, hands on hips, out for balance"},
    "hop_forward": {"tempo_hz": "1.2-2.2", "speed_m_s": "0.4-1.4 (stride = speed / tempo)",
                    "others": "as hop_in_place"},
    "hop_one_foot": {"tempo_hz": "1.5-2.5", "flight_share": "max(0.3, 0.2 s x tempo)-max(0.5, ...)",
                     "side": "left or right", "free_leg": "bent back or held forward, knee 60-110 deg",
                     "drift_m_s": "0-0.3 forward", "arms": "out for balance, relaxed, bent, hands on hips"},
    "jumping_jacks": {"tempo_hz": "0.7-1.25 jack cycles/s (hops at twice that)",
                      "wide_half_width_m": "0.22-0.38", "narrow_half_width_m": "0.06-0.12",
                      "arms_top_deg": "150-175 (full) or 80-100 (half jacks)", "arms_low_deg": "5-20"},
    "squat": {"tempo_hz": "0.25-0.6 reps/s", "hip_drop_m": "0.18-0.45", "hips_back": "0.55-0.85 x drop",
              "trunk_lean_deg": "35-55 x (drop / 0.45 m)^0.7", "stance_half_width_m": "0.10-0.22",
              "toe_out_deg": "5-25", "arms": "forward, clasped, hands on hips, at the sides"},
    "sit_down_stand_up": {"repetitions": "1-3 (as many as fit)", "descent_rise_s": "0.9-1.8",
                          "hold_s": "0.4-2.0", "seat_hips_height_m": "0.42-0.52", "hips_back_m": "0.28-0.38",
                          "transition_lean_deg": "20-35 extra", "seated_lean_deg": "0-15",
                          "arms": "forward, on the thighs, at the sides"},
    "lie_down_get_up": {"transitions_s": "0.7-1.3 each (scaled to fit)", "lying_hold_s": "0.5-2.5",
                        "legs": "knees bent (feet planted) or straight (feet slide)",
                        "arms_lying": "at the sides or overhead"},
    "crawl": {"tempo_hz": "0.4-1.0 gait cycles/s", "stride_m": "0.15-0.32", "duty_factor": "0.6-0.75",
              "gait": "diagonal pairs, hand-knee lag 0-0.1 cycle", "hand_half_width_m": "0.15-0.22",
              "knee_half_width_m": "0.08-0.12"},
    "arm_flap": {"tempo_hz": "0.8-2.5", "low_deg": "5-40", "high_deg": "70-140", "plane_deg": "0-25",
                 "symmetry": "both in phase, left/right offset 0.05-0.5 cycle, one arm only",
                 "knee_bounce_m": "0-0.02 (half of the takes)"},
    "arm_circle": {"tempo_hz": "0.5-2.0", "direction": "forward or backward", "cone_half_angle_deg": "12-45",
                   "arm_elevation_deg": "75-100", "plane_deg": "0-30",
                   "symmetry": "both in phase, alternating (half a cycle), one arm only"},
    "head_bob": {"tempo_hz": "1.0-2.5", "nod_deg": "6-20", "style": "nod or pigeon (head forward-back)",
                 "body_bounce_m": "0-0.03 (half of the takes)", "shoulder_bounce": "0-6 deg"},
}

_J = sk.JOINT_INDEX
HIPS, SPINE, CHEST, NECK, HEAD = _J["Hips"], _J["Spine"], _J["Chest"], _J["Neck"], _J["Head"]
_LEGS = ((_J["UpperLeg_L"], _J["LowerLeg_L"], _J["Foot_L"], _J["Toes_L"]),
         (_J["UpperLeg_R"], _J["LowerLeg_R"], _J["Foot_R"], _J["Toes_R"]))
_ARMS = ((_J["Shoulder_L"], _J["UpperArm_L"], _J["LowerArm_L"], _J["Hand_L"]),
         (_J["Shoulder_R"], _J["UpperArm_R"], _J["LowerArm_R"], _J["Hand_R"]))
_SIDE = (1.0, -1.0)   # +1 left (+x at rest), -1 right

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
_L_THIGH = float(np.linalg.norm(sk.OFFSETS[_J["LowerLeg_L"]]))
_L_SHIN = float(np.linalg.norm(sk.OFFSETS[_J["Foot_L"]]))
_L_UPPER = tuple(float(np.linalg.norm(sk.OFFSETS[a[2]])) for a in _ARMS)
_L_FORE = tuple(float(np.linalg.norm(sk.OFFSETS[a[3]])) for a in _ARMS)
_LEG_LEN = _L_THIGH + _L_SHIN


def _leg_reach(knee_deg: float) -> float:
    """Hip-to-ankle distance of a leg bent by ``knee_deg``."""
    k = math.radians(knee_deg)
    return math.sqrt(_L_THIGH ** 2 + _L_SHIN ** 2 + 2 * _L_THIGH * _L_SHIN * math.cos(k))


# ----------------------------------------------------------------------------------------------
# Small helpers: rotations in body axes, easing, keyframes
# ----------------------------------------------------------------------------------------------

def _rx(a):
    return axis_rotation("X", a)


def _ry(a):
    return axis_rotation("Y", a)


def _rz(a):
    return axis_rotation("Z", a)


_MIRROR_SIGNS = np.outer([-1.0, 1.0, 1.0], [-1.0, 1.0, 1.0])


def _mirror(r: np.ndarray) -> np.ndarray:
    """A left-side rotation reflected through the sagittal plane (the right side's): M r M, M = diag(-1, 1, 1)."""
    return r * _MIRROR_SIGNS


def _joint(flex, side, twist) -> np.ndarray:
    """Trunk-type joint: flexion (+ forward) about x, side bend (+ to the right) about z, twist about y."""
    return _rx(flex) @ _rz(side) @ _ry(twist)


def _shoulder(elev, plane, rot) -> np.ndarray:
    """Left shoulder: elevation ``elev`` in the plane ``plane`` (0 = frontal / abduction, pi/2 =
    sagittal / forward flexion; a pure swing about a horizontal axis), after an axial rotation
    ``rot`` (negative = internal)."""
    return _ry(-plane) @ _rz(elev) @ _ry(plane + rot)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True).clip(1e-12)


def _frame(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Rotation matrices with columns x, y, x cross y (x, y orthonormal)."""
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _apply(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", m, v)


def _ease(x):
    """Quintic smoothstep on [0, 1] (clipped outside): zero velocity and acceleration at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def _keys(t: np.ndarray, times, values) -> np.ndarray:
    """Pose-to-pose interpolation: ``values[k]`` (K, ...) at ``times[k]`` (increasing), eased between."""
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    span = times[i + 1] - times[i]
    u = np.where(span > 0, (t - times[i]) / np.where(span > 0, span, 1.0), 1.0)
    w = _ease(u).reshape(t.shape + (1,) * (values.ndim - 1))
    return values[i] + w * (values[i + 1] - values[i])


def _bump(u):
    """(1 - cos 2 pi u) / 2: 0 at both ends of [0, 1] with zero slope, 1 in the middle."""
    return 0.5 * (1.0 - np.cos(2 * np.pi * u))


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _deg(rng: np.random.Generator, lo: float, hi: float) -> float:
    return math.radians(rng.uniform(lo, hi))


# ----------------------------------------------------------------------------------------------
# The pose specification and its assembly into a Motion
# ----------------------------------------------------------------------------------------------

def _arm_channels(f: int) -> dict:
    z = np.zeros(f)
    return {k: z.copy() for k in ("clav_elev", "clav_fwd", "elev", "plane", "rot", "elbow", "wrist")}


@dataclass
class _Spec:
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
    def neutral(cls, t: np.ndarray) -> _Spec:
        f = len(t)
        z3 = np.zeros((f, 3))
        return cls(t=t, root=z3.copy(), pelvis=z3.copy(), spine=z3.copy(), chest=z3.copy(), neck=z3.copy(),
                   head=z3.copy(), arms=[_arm_channels(f), _arm_channels(f)],
                   toes=[z3.copy(), z3.copy()], foot_yaw=[np.zeros(f), np.zeros(f)],
                   foot_pitch=[np.zeros(f), np.zeros(f)], toe_bend=[np.zeros(f), np.zeros(f)],
                   knee_out=[np.zeros(f), np.zeros(f)], contact=np.zeros((f, 2), bool))

    def pelvis_matrix(self) -> np.ndarray:
        p = self.pelvis
        return _ry(p[:, 2]) @ _rx(p[:, 0]) @ _rz(p[:, 1])

    def foot_matrix(self, s: int) -> np.ndarray:
        return _ry(self.foot_yaw[s]) @ _rx(self.foot_pitch[s])

    def ankle_targets(self, s: int) -> np.ndarray:
        return self.toes[s] - _apply(self.foot_matrix(s), REST_VEC[_LEGS[s][3]])


def _hip_offsets(pelvis: np.ndarray) -> np.ndarray:
    """(F, 2, 3): hip joints relative to joint_Root for pelvis rotations (F, 3, 3)."""
    return np.stack([sk.OFFSETS[HIPS] + _apply(pelvis, REST_VEC[_LEGS[s][0]]) for s in (0, 1)], axis=1)


def _max_root_height(spec: _Spec, reach: float, sides=(0, 1), only_contact: bool = True) -> np.ndarray:
    """(F,) highest root height at which the listed legs reach their ankle targets with the
    hip-ankle distance ``reach`` (inf where no listed leg is in contact and only_contact)."""
    off = _hip_offsets(spec.pelvis_matrix())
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
    d = target - root
    dist = np.linalg.norm(d, axis=-1, keepdims=True)
    dh = d / dist.clip(1e-9)
    dc = dist.clip(abs(l1 - l2) + 1e-6, (l1 + l2) * (1 - 1e-7))
    x = (l1 ** 2 - l2 ** 2 + dc ** 2) / (2 * dc)
    r = np.sqrt(np.clip(l1 ** 2 - x ** 2, 0.0, None))
    u = pole - (pole * dh).sum(-1, keepdims=True) * dh
    n = np.linalg.norm(u, axis=-1, keepdims=True)
    alt = np.cross(dh, np.array([1.0, 0.0, 0.0]))  # only for a pole along the limb
    u = np.where(n > 1e-6, u / n.clip(1e-12), _unit(alt))
    mid = x * dh + r * u
    d1 = mid / l1
    d2 = _unit(dc * dh - mid)
    h = hinge_sign * _unit(np.cross(u, dh))
    return _frame(h, -d1), _frame(h, -d2)


def _to_local(g: np.ndarray) -> np.ndarray:
    """Body-axes world rotations (F, 22, 3, 3) -> local joint rotations: W = G W0, R_j = W_p^T W_j."""
    return local_rotations(g @ W0)


def _arm_matrices(ch: dict, s: int) -> tuple[np.ndarray, ...]:
    clav = _rz(ch["clav_elev"]) @ _ry(-ch["clav_fwd"])
    shoulder = ch["shoulder"] if "shoulder" in ch else _shoulder(ch["elev"], ch["plane"], ch["rot"])
    elbow = _rx(-ch["elbow"])
    wrist = _rx(-ch["wrist"])
    if s == 1:
        return tuple(_mirror(m) for m in (clav, shoulder, elbow, wrist))
    return clav, shoulder, elbow, wrist


def _upper_body(spec: _Spec) -> tuple[np.ndarray, np.ndarray]:
    """Body-axes world rotations (F, 22, 3, 3) of pelvis, trunk, head and angle-driven arms (legs
    at rest), and the world joint positions they give."""
    f = spec.frames
    g = np.tile(np.eye(3), (f, sk.NUM_JOINTS, 1, 1))
    g[:, HIPS] = spec.pelvis_matrix()
    for j, ang in ((SPINE, spec.spine), (CHEST, spec.chest), (NECK, spec.neck), (HEAD, spec.head)):
        g[:, j] = g[:, sk.PARENTS[j]] @ _joint(ang[:, 0], ang[:, 1], ang[:, 2])
    for s, (clav_j, up_j, lo_j, hand_j) in enumerate(_ARMS):
        mats = _arm_matrices(spec.arms[s], s)
        for j, m in zip((clav_j, up_j, lo_j, hand_j), mats):
            g[:, j] = g[:, sk.PARENTS[j]] @ m
    _, wp = forward_kinematics(_to_local(g), spec.root)
    return g, wp


def _assemble(spec: _Spec, yaw: float, origin: np.ndarray) -> Motion:
    f = spec.frames
    g, wp = _upper_body(spec)
    for s, (up_j, lo_j, foot_j, toe_j) in enumerate(_LEGS):
        foot = spec.foot_matrix(s)
        ko = spec.knee_out[s]
        pole = _apply(g[:, HIPS], np.stack([_SIDE[s] * np.sin(ko), np.zeros(f), np.cos(ko)], -1))
        g[:, up_j], g[:, lo_j] = _two_bone(wp[:, up_j], spec.ankle_targets(s), _L_THIGH, _L_SHIN, pole, 1.0)
        g[:, foot_j] = foot
        g[:, toe_j] = foot @ _rx(-spec.toe_bend[s])
    for s, (_, up_j, lo_j, hand_j) in enumerate(_ARMS):
        ik = spec.arms[s].get("ik")
        if ik is None:
            continue
        target, pole, hand = ik
        g[:, up_j], g[:, lo_j] = _two_bone(wp[:, up_j], target, _L_UPPER[s], _L_FORE[s], pole, -1.0)
        g[:, hand_j] = hand if hand is not None else g[:, lo_j]
    rot = _to_local(g)
    turn = yaw_matrix(yaw)
    rot[:, HIPS] = turn @ rot[:, HIPS]
    root = _apply(turn, spec.root) + origin
    return Motion(rot, root, FPS)


# ----------------------------------------------------------------------------------------------
# Shared building blocks
# ----------------------------------------------------------------------------------------------

def _plant(spec: _Spec, s: int, ankle_xz, yaw, frames=None) -> None:
    """Put foot ``s`` flat on the floor with its ankle over ``ankle_xz`` (x, z), toes turned by ``yaw``."""
    sel = slice(None) if frames is None else frames
    ankle = np.array([ankle_xz[0], ANKLE_HEIGHT, ankle_xz[1]])
    spec.toes[s][sel] = ankle + _ry(yaw) @ REST_VEC[_LEGS[s][3]]
    spec.foot_yaw[s][sel] = yaw
    spec.foot_pitch[s][sel] = 0.0
    spec.toe_bend[s][sel] = 0.0
    spec.contact[sel, s] = True


def _standing(rng: np.random.Generator, t: np.ndarray, params: dict, width=(0.08, 0.15),
              toe_out=(0.0, 15.0)) -> _Spec:
    """Feet planted flat at a random stance, slow postural sway of the hips; root height not set."""
    spec = _Spec.neutral(t)
    w = _u(rng, *width)
    out = _deg(rng, *toe_out)
    params.update(stance_half_width_m=round(w, 3), toe_out_deg=round(math.degrees(out), 1))
    for s in (0, 1):
        _plant(spec, s, (_SIDE[s] * w, _u(rng, -0.02, 0.02)), _SIDE[s] * (out + _deg(rng, -3, 3)))
    fs, ph = _u(rng, 0.15, 0.35), _u(rng, 0, 2 * np.pi)
    spec.root[:, 0] = _u(rng, 0.003, 0.012) * np.sin(2 * np.pi * fs * t + ph)
    spec.root[:, 2] = _u(rng, 0.002, 0.008) * np.sin(2 * np.pi * fs * 0.7 * t + 2 * ph)
    spec.pelvis[:, 1] = -1.0 * spec.root[:, 0]    # rad per metre: the pelvis tilts a little with the shift
    return spec


def _fit_standing_height(spec: _Spec, knee_deg: float, offset: np.ndarray | float = 0.0) -> float:
    """Set root height = H + offset with the largest H at which every planted leg still bends at
    least ``knee_deg``; then lower any frame that would still overstretch. Returns H."""
    spec.root[:, 1] = 0.0
    h_max = _max_root_height(spec, _leg_reach(knee_deg))
    offset = np.broadcast_to(np.asarray(offset, dtype=np.float64), h_max.shape)
    finite = np.isfinite(h_max)
    base = float(np.min(h_max[finite] - offset[finite])) if finite.any() else 0.0
    spec.root[:, 1] = base + offset
    _keep_reach(spec)
    return base


def _keep_reach(spec: _Spec, knee_deg: float = 2.0) -> None:
    """Safety net: frames whose planted legs could not reach are lowered just enough."""
    y = spec.root[:, 1].copy()
    spec.root[:, 1] = 0.0
    h = _max_root_height(spec, _leg_reach(knee_deg))
    spec.root[:, 1] = np.minimum(y, h)


def _relaxed_arms(rng: np.random.Generator, spec: _Spec, style: str = "relaxed") -> None:
    """Idle arm carriage: hanging ("relaxed"), elbows bent ("bent"), held out ("out")."""
    for s in (0, 1):
        ch = spec.arms[s]
        if style == "relaxed":
            ch["elev"][:] = _deg(rng, 6, 14)
            ch["plane"][:] = _deg(rng, 10, 45)
            ch["elbow"][:] = _deg(rng, 8, 25)
        elif style == "bent":
            ch["elev"][:] = _deg(rng, 10, 25)
            ch["plane"][:] = _deg(rng, 50, 80)
            ch["elbow"][:] = _deg(rng, 75, 100)
            ch["rot"][:] = _deg(rng, -25, -5)
        elif style == "out":
            ch["elev"][:] = _deg(rng, 35, 65)
            ch["plane"][:] = _deg(rng, 0, 25)
            ch["elbow"][:] = _deg(rng, 10, 35)
        else:
            raise ValueError(style)
        ch["wrist"][:] = _deg(rng, 0, 15)


def _hands_on_hips(spec: _Spec) -> None:
    """Both hands on the iliac crests (arm IK relative to the pelvis), elbows out and back."""
    pelvis = spec.pelvis_matrix()
    hips = spec.root + sk.OFFSETS[HIPS]
    for s in (0, 1):
        target = hips + _apply(pelvis, np.array([_SIDE[s] * 0.17, 0.05, 0.02]))
        pole = _apply(pelvis, np.array([_SIDE[s] * 0.8, 0.0, -1.0]))
        spec.arms[s]["ik"] = (target, pole, None)
        spec.arms[s]["elev"][:] = math.radians(40.0)   # used only until the IK overrides the arm


def _head_level(spec: _Spec, share: float = 0.8) -> None:
    """Neck and head counter most of the trunk's forward pitch so the gaze stays ahead."""
    total = spec.pelvis[:, 0] + spec.spine[:, 0] + spec.chest[:, 0]
    spec.neck[:, 0] += -0.55 * share * total
    spec.head[:, 0] += -0.45 * share * total


# ----------------------------------------------------------------------------------------------
# Families
# ----------------------------------------------------------------------------------------------

def _hops(kind: str, rng: np.random.Generator, t: np.ndarray, f: float, params: dict) -> _Spec:
    """Rhythmic hopping: kind in {"in_place", "forward", "one_foot", "jacks"}; ``f`` = hops / s."""
    spec = _Spec.neutral(t)
    n = len(t)
    period = 1.0 / f
    if kind == "one_foot":
        q = _u(rng, max(0.3, 0.2 * f), max(0.5, 0.2 * f + 0.05))
    elif kind == "jacks":
        q = _u(rng, max(0.35, 0.2 * f), max(0.55, 0.2 * f + 0.05))
    else:
        q = _u(rng, max(0.4, 0.2 * f), 0.6)
    t_flight = q * period
    t_contact = period - t_flight
    v0 = GRAVITY * t_flight / 2.0
    extra = _u(rng, 0.0, 1.0) * 0.8 * GRAVITY * t_contact ** 2 / (2 * np.pi ** 2)
    phase0 = _u(rng, 0.0, 1.0)
    if kind == "forward":
        speed = _u(rng, 0.4, 1.4)
    elif kind == "one_foot" and rng.random() < 0.4:   # some one-footed hops drift forward
        speed = _u(rng, 0.0, 0.3)
    else:
        speed = 0.0
    params.update(flight_share=q, flight_s=t_flight, jump_height_m=GRAVITY * t_flight ** 2 / 8, speed_m_s=speed)

    def cycle(tt):
        c = tt * f + phase0
        k = np.floor(c)
        return k.astype(int), (c - k) * period

    def rel_height(tt):
        _, s = cycle(tt)
        tau = s - t_contact
        stance = -(v0 * t_contact / np.pi) * np.sin(np.pi * s / t_contact) - extra * _bump(s / t_contact)
        return np.where(s < t_contact, stance, v0 * tau - 0.5 * GRAVITY * tau ** 2)

    k, s = cycle(t)
    stance = s < t_contact
    u_st = np.clip(s / t_contact, 0, 1)
    u_fl = np.clip((s - t_contact) / t_flight, 0, 1)
    rel = rel_height(t)
    dip = np.clip(-rel, 0, None)
    depth = max(float(dip.max()), 1e-3)

    # trunk: leans into the crouch, gaze kept ahead
    lean0 = _deg(rng, 0, 10)
    lean = _deg(rng, 10, 30) * dip / 0.25
    spec.pelvis[:, 0] = lean0 * 0.5 + 0.6 * lean
    spec.spine[:, 0] = lean0 * 0.25 + 0.2 * lean
    spec.chest[:, 0] = lean0 * 0.25 + 0.2 * lean
    _head_level(spec)

    # feet: one pin per cycle and foot; heel drops mid-stance, rises for the push-off
    k_lo, k_hi = int(k.min()), int(k.max()) + 1
    t_mid = (np.arange(k_lo, k_hi + 1) + 0.5 * t_contact / period - phase0) / f
    t_to = (np.arange(k_lo, k_hi + 1) + t_contact / period - phase0) / f
    t_ld = (np.arange(k_lo, k_hi + 1) - phase0) / f
    sway_x = 0.0
    stance_sides = (0, 1)
    if kind == "one_foot":
        stance_sides = (int(rng.integers(2)),)
        sway_x = _SIDE[stance_sides[0]] * _u(rng, 0.02, 0.05)
        params["side"] = "left" if stance_sides[0] == 0 else "right"
        spec.pelvis[:, 1] += -_SIDE[stance_sides[0]] * _deg(rng, 0, 4)   # hip drops a bit on the free side
        spec.spine[:, 1] += _SIDE[stance_sides[0]] * _deg(rng, 1, 5)     # trunk over the stance foot
    root_xz = lambda tt: np.stack([np.full_like(tt, sway_x), speed * tt], -1)  # noqa: E731

    w_in = _u(rng, 0.06, 0.12) if kind == "jacks" else _u(rng, 0.07, 0.14)
    w_out = _u(rng, 0.22, 0.38)
    out_in, out_out = _deg(rng, 0, 12), _deg(rng, 12, 30)
    parity = int(rng.integers(2))
    beta_air = _deg(rng, 20, 40)
    beta_min = 0.0 if rng.random() < 0.6 else beta_air * _u(rng, 0.3, 0.7)
    tuck = min(0.12, _u(rng, 0.0, 0.6) * params["jump_height_m"] + 0.01)
    params.update(on_toes=bool(beta_min > 0), tuck_m=round(tuck, 3))
    if kind == "jacks":
        params.update(wide_half_width_m=round(w_out, 3), narrow_half_width_m=round(w_in, 3))
    kk = np.arange(k_lo, k_hi + 1)
    wide = ((kk + parity) % 2 == 0) if kind == "jacks" else np.zeros(len(kk), bool)
    ks = k - k_lo
    for side in stance_sides:
        sgn = _SIDE[side]
        if kind == "one_foot":   # the stance foot goes under the body, which shifts over it
            half = np.full(len(kk), _u(rng, 0.0, 0.04))
        else:
            half = np.where(wide, w_out, w_in)
        yaw_k = sgn * np.where(wide, out_out, out_in) + np.deg2rad(rng.uniform(-2, 2, len(kk)))
        ankle_x = sgn * half
        ankle_z = root_xz(t_mid)[:, 1] + _u(rng, -0.02, 0.04) + rng.uniform(-0.01, 0.01, len(kk))
        pins = (np.stack([ankle_x, np.full(len(kk), ANKLE_HEIGHT), ankle_z], -1)
                + _apply(_ry(yaw_k), REST_VEC[_LEGS[side][3]]))
        beta_st = beta_air + (beta_min - beta_air) * _bump(u_st)
        rel_to = pins - np.concatenate([root_xz(t_to)[:, :1], np.zeros((len(kk), 1)), root_xz(t_to)[:, 1:]], -1)
        rel_ld = pins - np.concatenate([root_xz(t_ld)[:, :1], np.zeros((len(kk), 1)), root_xz(t_ld)[:, 1:]], -1)
        e = _ease(u_fl)[:, None]
        nxt = np.minimum(ks + 1, len(kk) - 1)
        here = np.concatenate([root_xz(t)[:, :1], rel[:, None], root_xz(t)[:, 1:]], -1)
        fly = here + (1 - e) * rel_to[ks] + e * rel_ld[nxt]
        fly[:, 1] += tuck * np.sin(np.pi * u_fl)
        spec.toes[side] = np.where(stance[:, None], pins[ks], fly)
        spec.foot_yaw[side] = np.where(stance, yaw_k[ks], (1 - e[:, 0]) * yaw_k[ks] + e[:, 0] * yaw_k[nxt])
        spec.foot_pitch[side] = np.where(stance, beta_st, beta_air)
        spec.toe_bend[side] = np.where(stance, beta_st, beta_air * (1 - np.sin(np.pi * u_fl)))
        spec.knee_out[side][:] = np.where(wide[ks], out_out, out_in) * 0.8
        spec.contact[:, side] = stance
    spec.root[:, 0], spec.root[:, 2] = root_xz(t)[:, 0], root_xz(t)[:, 1]

    # take-off / landing height: the highest at which the stance legs reach with a near-straight knee
    spec.root[:, 1] = 0.0
    h = _max_root_height(spec, _leg_reach(_u(rng, 4, 10)), sides=stance_sides)
    y0 = float(np.min((h - rel)[stance])) - 0.002
    spec.root[:, 1] = y0 + rel
    params["takeoff_height_m"] = y0       # root height at every take-off and landing (unrounded)

    if kind == "one_foot":
        free = 1 - stance_sides[0]
        sgn = _SIDE[free]
        hip = spec.root + _hip_offsets(spec.pelvis_matrix())[:, free]
        back = rng.random() < 0.6
        knee = _deg(rng, 60, 110)
        down = _u(rng, 0.45, 0.6) if back else _u(rng, 0.35, 0.55)
        fz = -math.sqrt(max(_leg_reach(math.degrees(knee)) ** 2 - down ** 2, 0.01)) * (0.9 if back else -0.7)
        c = t * f + phase0
        ankle = hip + np.stack([np.full(n, sgn * _u(rng, 0.0, 0.04)),
                                -down + 0.025 * np.sin(2 * np.pi * c - 1.0),
                                np.full(n, fz) + 0.03 * np.sin(2 * np.pi * c)], -1)
        pitch = _deg(rng, 25, 50)
        yaw_f = sgn * _deg(rng, 0, 10)
        spec.foot_yaw[free][:] = yaw_f
        spec.foot_pitch[free][:] = pitch
        spec.toe_bend[free][:] = 0.0
        spec.toes[free] = ankle + _apply(_ry(yaw_f) @ _rx(pitch), REST_VEC[_LEGS[free][3]])
        spec.knee_out[free][:] = _deg(rng, 0, 12)
        spec.contact[:, free] = False
        params.update(free_leg="back" if back else "forward", free_knee_deg=round(math.degrees(knee), 1))

    # arms
    c = t * f + phase0
    if kind == "jacks":
        top = _deg(rng, 150, 175) if rng.random() < 0.75 else _deg(rng, 80, 100)
        low = _deg(rng, 5, 20)
        c0 = (-parity) % 2 + 0.5 * t_contact / period - _u(rng, 0.0, 0.2)
        openness = 0.5 * (1 + np.cos(np.pi * (c - c0)))
        elbow = _deg(rng, 5, 25)
        plane = _deg(rng, 0, 15)
        for side in (0, 1):
            ch = spec.arms[side]
            ch["elev"] = low + (top - low) * openness
            ch["plane"][:] = plane
            ch["elbow"] = elbow * (0.6 + 0.4 * openness)
            ch["clav_elev"] = _deg(rng, 8, 18) * np.clip((ch["elev"] - np.pi / 2) / (np.pi / 2), 0, 1)
            ch["wrist"][:] = _deg(rng, 0, 15)
        params.update(arms="full" if top > np.pi * 0.7 else "half", arms_top_deg=round(math.degrees(top), 1))
    else:
        styles = ("out", "relaxed", "bent", "hips") if kind == "one_foot" else ("swing", "relaxed", "bent", "hips", "out")
        style = styles[int(rng.integers(len(styles)))]
        params["arms"] = style
        if style == "swing":
            amp, mean = _deg(rng, 20, 50), _deg(rng, 0, 20)
            peak = t_contact / period + _u(rng, -0.05, 0.1)
            wave = np.cos(2 * np.pi * (c - peak))
            for side in (0, 1):
                ch = spec.arms[side]
                ch["elev"] = mean + amp * wave
                ch["plane"][:] = _deg(rng, 75, 90)
                ch["elbow"] = _deg(rng, 15, 40) + _deg(rng, 0, 20) * (0.5 + 0.5 * wave)
                ch["wrist"][:] = _deg(rng, 0, 15)
        elif style == "hips":
            _hands_on_hips(spec)
        else:
            _relaxed_arms(rng, spec, style)
            lag = _u(rng, 0.1, 0.3)
            for side in (0, 1):   # the arms bounce a little behind the body
                spec.arms[side]["elev"] = spec.arms[side]["elev"] + _deg(rng, 2, 8) * np.cos(2 * np.pi * (c - lag))
                spec.arms[side]["elbow"] = spec.arms[side]["elbow"] + _deg(rng, 0, 10) * np.cos(2 * np.pi * (c - lag))
    params["crouch_m"] = round(depth, 3)
    return spec


def _squat(rng, t, f, params):
    spec = _standing(rng, t, params, width=(0.10, 0.22), toe_out=(5, 25))
    down, bottom, up = _u(rng, 0.3, 0.4), _u(rng, 0.0, 0.12), _u(rng, 0.3, 0.4)
    down, bottom, up = (x * min(1.0, 0.95 / (down + bottom + up)) for x in (down, bottom, up))
    phase = (t * f + _u(rng, 0, 1)) % 1.0
    p = _keys(phase, [0, down, down + bottom, down + bottom + up, 1.0], [0, 1, 1, 0, 0])
    drop = _u(rng, 0.18, 0.45)
    back = drop * _u(rng, 0.55, 0.85)
    lean = math.radians(rng.uniform(35, 55)) * (drop / 0.45) ** 0.7
    share = _u(rng, 0.5, 0.7)
    spec.pelvis[:, 0] = share * lean * p
    spec.spine[:, 0] = 0.5 * (1 - share) * lean * p
    spec.chest[:, 0] = 0.5 * (1 - share) * lean * p
    _head_level(spec, 0.7)
    spec.root[:, 2] += -back * p
    for s in (0, 1):
        spec.knee_out[s][:] = abs(spec.foot_yaw[s][0]) * 0.8 + _deg(rng, 0, 8)
    knee = _u(rng, 4, 12)
    _fit_standing_height(spec, knee, -drop * p)
    style = ("forward", "clasped", "hips", "sides")[int(rng.integers(4))]
    if style == "forward":
        top = _deg(rng, 75, 95)
        for s in (0, 1):
            ch = spec.arms[s]
            ch["elev"] = _deg(rng, 6, 12) + (top - math.radians(8)) * p
            ch["plane"][:] = _deg(rng, 80, 90)
            ch["elbow"][:] = _deg(rng, 3, 15)
    elif style == "clasped":
        for s in (0, 1):
            ch = spec.arms[s]
            ch["elev"] = _deg(rng, 25, 35) + _deg(rng, 10, 25) * p
            ch["plane"][:] = _deg(rng, 70, 85)
            ch["rot"][:] = _deg(rng, -45, -30)
            ch["elbow"][:] = _deg(rng, 100, 120)
    elif style == "hips":
        _hands_on_hips(spec)
    else:
        _relaxed_arms(rng, spec)
    params.update(hip_drop_m=round(drop, 3), hips_back_m=round(back, 3), trunk_lean_deg=round(math.degrees(lean), 1),
                  arms=style, standing_knee_bend_deg=round(knee, 1))
    return spec


def _sit(rng, t, params):
    spec = _standing(rng, t, params)
    seconds = t[-1] + 1.0 / FPS
    times, vals = [0.0], [0.0]
    now = _u(rng, 0.2, 1.0)
    reps = 0
    while True:
        dn, hold, upd, rest = _u(rng, 0.9, 1.8), _u(rng, 0.4, 2.0), _u(rng, 0.9, 1.8), _u(rng, 0.4, 1.5)
        if now + dn + hold + upd > seconds - 0.2 and reps > 0:
            break
        if reps == 0 and now + dn + hold + upd > seconds - 0.2:   # squeeze one repetition in
            scale = (seconds - 0.2 - now) / (dn + hold + upd)
            dn, hold, upd = dn * scale, hold * scale, upd * scale
        times += [now, now + dn, now + dn + hold, now + dn + hold + upd]
        vals += [0.0, 1.0, 1.0, 0.0]
        now += dn + hold + upd + rest
        reps += 1
        if reps == 3:
            break
    times.append(max(now, times[-1]) + 1.0)
    vals.append(0.0)
    p = _keys(t, times, vals)
    seat = _u(rng, 0.42, 0.52)                 # Hips joint height when seated
    back = _u(rng, 0.28, 0.38)
    extra = _deg(rng, 20, 35)
    seated = _deg(rng, 0, 15)
    lean = seated * p + extra * 4 * p * (1 - p)
    spec.pelvis[:, 0] = 0.5 * lean
    spec.spine[:, 0] = 0.25 * lean
    spec.chest[:, 0] = 0.25 * lean
    _head_level(spec, 0.7)
    spec.root[:, 2] += -back * (p + 0.25 * p * (1 - p))
    knee = _u(rng, 4, 12)
    spec.root[:, 1] = 0
    stand_h = float(np.min(_max_root_height(spec, _leg_reach(knee))[p < 1e-6])) if (p < 1e-6).any() else 0.0
    seat_root = seat - sk.OFFSETS[HIPS][1]
    spec.root[:, 1] = stand_h + (seat_root - stand_h) * (p - 0.1 * p * (1 - p))
    _keep_reach(spec)
    for s in (0, 1):
        spec.knee_out[s][:] = abs(spec.foot_yaw[s][0]) * 0.5 + _deg(rng, 0, 6)
    style = ("forward", "thighs", "sides")[int(rng.integers(3))]
    for s in (0, 1):
        ch = spec.arms[s]
        if style == "forward":
            ch["elev"] = _deg(rng, 6, 12) + _deg(rng, 60, 85) * np.clip(p * 1.4, 0, 1)
            ch["plane"][:] = _deg(rng, 80, 90)
            ch["elbow"][:] = _deg(rng, 5, 20)
        elif style == "thighs":
            ch["elev"] = _deg(rng, 6, 12) + _deg(rng, 20, 35) * p
            ch["plane"][:] = _deg(rng, 75, 90)
            ch["elbow"] = _deg(rng, 10, 20) + _deg(rng, 20, 40) * p
            ch["rot"][:] = _deg(rng, -30, -10)
        else:
            ch["elev"][:] = _deg(rng, 6, 18)
            ch["plane"][:] = _deg(rng, 10, 40)
            ch["elbow"] = _deg(rng, 8, 20) + _deg(rng, 0, 20) * p
    params.update(repetitions=reps, seat_hips_height_m=round(seat, 3), hips_back_m=round(back, 3),
                  arms=style, standing_knee_bend_deg=round(knee, 1))
    return spec


def _lie(rng, t, params):
    spec = _standing(rng, t, params)
    seconds = t[-1] + 1.0 / FPS
    legs = "bent" if rng.random() < 0.5 else "straight"
    arms_lying = "sides" if rng.random() < 0.7 else "overhead"
    lead, tail = _u(rng, 0.2, 0.8), _u(rng, 0.2, 0.8)
    trans = rng.uniform(0.7, 1.3, 6)
    hold = _u(rng, 0.5, 2.5)
    pause = rng.uniform(0.0, 0.3, 4)
    total = lead + trans.sum() + hold + pause.sum() + tail
    scale = (seconds - 0.05) / total if total > seconds - 0.05 else 1.0
    trans, hold, pause, lead = trans * scale, hold * scale, pause * scale, lead * scale
    steps = [lead, trans[0], pause[0], trans[1], pause[1], trans[2], hold, trans[3], pause[2], trans[4], pause[3], trans[5]]
    times = np.concatenate([[0.0], np.cumsum(steps)])
    # poses: stand S, crouch C, sit on the floor F, lie L
    hips_h = sk.OFFSETS[HIPS][1]
    spec.root[:, 1] = 0.0
    stand_h = float(np.min(_max_root_height(spec, _leg_reach(_u(rng, 4, 12)))))
    crouch_h, floor_h, lie_h = _u(rng, 0.48, 0.56), _u(rng, 0.11, 0.14), _u(rng, 0.095, 0.115)
    crouch_z, floor_z, lie_z = -_u(rng, 0.08, 0.15), -_u(rng, 0.42, 0.5), -_u(rng, 0.48, 0.56)
    # name:      S        C                 F                   L
    pose = {
        "y": [stand_h, crouch_h - hips_h, floor_h - hips_h, lie_h - hips_h],
        "z": [0.0, crouch_z, floor_z, lie_z],
        "pelvis": [0.0, _deg(rng, 30, 45), _deg(rng, -20, -5), math.radians(-88.0)],
        "spine": [0.0, _deg(rng, 10, 20), _deg(rng, 10, 20), _deg(rng, -4, 2)],
        "chest": [0.0, _deg(rng, 8, 15), _deg(rng, 8, 15), _deg(rng, -3, 2)],
        "neck": [0.0, _deg(rng, -25, -10), _deg(rng, -10, 5), _deg(rng, 5, 15)],
        "head": [0.0, _deg(rng, -20, -5), _deg(rng, -5, 5), _deg(rng, 0, 10)],
        "elev": [_deg(rng, 6, 14), _deg(rng, 40, 60), _deg(rng, 25, 45),     # seated: hands towards the knees
                 _deg(rng, 8, 20) if arms_lying == "sides" else _deg(rng, 160, 175)],
        "plane": [_deg(rng, 10, 40), _deg(rng, 75, 90), _deg(rng, 75, 90), _deg(rng, 0, 20)],
        "elbow": [_deg(rng, 8, 20), _deg(rng, 10, 30), _deg(rng, 15, 35), _deg(rng, 5, 20)],
    }
    order = [0, 0, 1, 1, 2, 2, 3, 3, 2, 2, 1, 1, 0]        # S->C->F->L, hold, L->F->C->S
    key_t = times
    val = {k: [v[i] for i in order] for k, v in pose.items()}
    spec.root[:, 1] = _keys(t, key_t, val["y"])
    spec.root[:, 2] = spec.root[:, 2] + _keys(t, key_t, val["z"])
    spec.pelvis[:, 0] = _keys(t, key_t, val["pelvis"])
    for arr, k in ((spec.spine, "spine"), (spec.chest, "chest"), (spec.neck, "neck"), (spec.head, "head")):
        arr[:, 0] = _keys(t, key_t, val[k])
    for s in (0, 1):
        ch = spec.arms[s]
        for k in ("elev", "plane", "elbow"):
            ch[k] = _keys(t, key_t, val[k])
        ch["wrist"][:] = _deg(rng, 0, 15)
        spec.knee_out[s][:] = _deg(rng, 0, 10)
    if legs == "straight":
        # legs slide out while lying back (F -> L) and back in while sitting up (L -> F)
        out = np.zeros(13)
        out[6:8] = 1.0
        w = _keys(t, key_t, out)
        foot_lie = math.radians(-90.0) + _deg(rng, -10, 10)    # toes up, resting on the heel
        for s in (0, 1):
            planted = spec.toes[s][0].copy()
            yaw0 = spec.foot_yaw[s][0]
            # the ankle a nearly straight leg away from the lying hip joint, resting on the heel
            hip = np.array([0.0, lie_h - hips_h, lie_z]) + sk.OFFSETS[HIPS] + _rx(pose["pelvis"][3]) @ REST_VEC[_LEGS[s][0]]
            ankle_lie = np.array([_SIDE[s] * _u(rng, 0.08, 0.15), 0.085, 0.0])
            gap = _leg_reach(_u(rng, 3, 12)) ** 2 - (hip[0] - ankle_lie[0]) ** 2 - (hip[1] - ankle_lie[1]) ** 2
            ankle_lie[2] = hip[2] + math.sqrt(gap)
            toe_lie = ankle_lie + _ry(yaw0 * 1.5) @ _rx(foot_lie) @ REST_VEC[_LEGS[s][3]]
            spec.toes[s] = (1 - w[:, None]) * planted + w[:, None] * toe_lie
            spec.foot_pitch[s] = w * foot_lie
            spec.foot_yaw[s] = yaw0 * (1 + 0.5 * w)
            spec.contact[:, s] = w < 1e-9
    _keep_reach(spec)
    params.update(legs=legs, arms_lying=arms_lying, lying_hold_s=round(hold, 2),
                  lying_hips_height_m=round(lie_h, 3))
    return spec


def _crawl(rng, t, f, params):
    spec = _Spec.neutral(t)
    n = len(t)
    stride = _u(rng, 0.15, 0.32)
    duty = _u(rng, 0.6, 0.75)
    lag = _u(rng, 0.0, 0.1)
    v = stride * f
    phase0 = _u(rng, 0, 1)
    hand_w, knee_w = _u(rng, 0.15, 0.22), _u(rng, 0.08, 0.12)
    knee_h = 0.065
    thigh_tilt = _deg(rng, -8, 10)                 # + : knees behind the hips
    hip_joint_h = knee_h + _L_THIGH * math.cos(thigh_tilt) + 0.01
    params.update(stride_m=round(stride, 3), duty_factor=round(duty, 3), speed_m_s=round(v, 3),
                  hand_half_width_m=round(hand_w, 3), knee_half_width_m=round(knee_w, 3))

    def limb(phase_off, anchor_z, lift):
        """Per-frame (z, lift, stance) of a limb that plants every cycle, centred on anchor_z + v t."""
        c = t * f + phase0 + phase_off
        k = np.floor(c)
        u = c - k
        stance = u < duty
        t_mid = (k + duty / 2 - phase0 - phase_off) / f
        z_k = anchor_z + v * t_mid
        us = np.clip((u - duty) / (1 - duty), 0, 1)
        z = np.where(stance, z_k, z_k + stride * _ease(us))
        y = np.where(stance, 0.0, lift * np.sin(np.pi * us))
        return z, y, stance

    # trunk: roughly horizontal, shoulders high enough for nearly straight arms on the floor
    spec.root[:, 2] = v * t
    spec.root[:, 0] = _u(rng, 0.005, 0.02) * np.sin(2 * np.pi * (t * f + phase0))
    spec.root[:, 1] = hip_joint_h - sk.OFFSETS[HIPS][1] + 0.006 * np.cos(4 * np.pi * (t * f + phase0))
    pelvis_share = _u(rng, 0.75, 0.9)
    # shoulders as high as lets a planted hand reach at the ends of its stance (98.5% of the arm)
    hand_ahead = _u(rng, 0.0, 0.04)
    dx = hand_w - abs(REST_VEC[_ARMS[0][0]][0] + REST_VEC[_ARMS[0][1]][0])
    dz = stride * duty / 2 + hand_ahead
    shoulder_h = 0.04 + math.sqrt((0.985 * (_L_UPPER[0] + _L_FORE[0])) ** 2 - dx ** 2 - dz ** 2)
    pitch_total = _shoulders_over_hands(hip_joint_h, shoulder_h, pelvis_share)   # Hips at hip_joint_h (root y)
    spec.pelvis[:, 0] = pelvis_share * pitch_total
    spec.spine[:, 0] = 0.5 * (1 - pelvis_share) * pitch_total
    spec.chest[:, 0] = 0.5 * (1 - pelvis_share) * pitch_total
    spec.pelvis[:, 1] = _deg(rng, 1, 4) * np.sin(2 * np.pi * (t * f + phase0))
    spec.spine[:, 2] = _deg(rng, 1, 4) * np.sin(2 * np.pi * (t * f + phase0) + 0.5)
    spec.neck[:, 0] = -(pitch_total - _deg(rng, 20, 45)) * 0.6
    spec.head[:, 0] = -(pitch_total - math.radians(30)) * 0.4 + _deg(rng, 1, 4) * np.sin(4 * np.pi * (t * f + phase0))

    # positions of the hips and shoulders at rest pitch (for anchoring the limbs)
    pelvis_m = spec.pelvis_matrix()
    off = _hip_offsets(pelvis_m)
    shoulders_z = _shoulder_forward(spec)
    # knees: diagonal with the opposite hand; the foot rests on its top, sole up, toes behind
    foot_pitch = math.radians(180.0 - 12.0) - _rest_foot_pitch()
    knee_phase = (0.5 + lag, lag)              # left knee with the right hand, right knee with the left
    hand_phase = (0.0, 0.5)
    for s in (0, 1):
        hip_z = off[0, s, 2] + _L_THIGH * math.sin(-thigh_tilt)
        z, y, st = limb(knee_phase[s], hip_z - _L_SHIN * 0.98, _u(rng, 0.04, 0.07))
        ankle = np.stack([np.full(n, _SIDE[s] * knee_w), 0.055 + y, z], -1)
        yaw = _SIDE[s] * _deg(rng, 0, 12)
        spec.foot_yaw[s][:] = yaw
        spec.foot_pitch[s][:] = foot_pitch
        spec.toe_bend[s][:] = _deg(rng, -20, 0)
        spec.toes[s] = ankle + _apply(_ry(yaw) @ _rx(foot_pitch), REST_VEC[_LEGS[s][3]])
        spec.contact[:, s] = st
        spec.knee_out[s][:] = 0.0
    # hands: planted flat, fingers forward, elbows back
    for s in (0, 1):
        z, y, st = limb(hand_phase[s], shoulders_z + hand_ahead, _u(rng, 0.05, 0.09))
        target = np.stack([np.full(n, _SIDE[s] * hand_w), 0.04 + y, z], -1)
        pole = np.tile(np.array([_SIDE[s] * 0.4, 0.0, -1.0]), (n, 1))
        hand = _rx(-np.pi / 2) @ _ry(-np.pi / 2) @ _ry(_deg(rng, 0, 20))
        if s == 1:
            hand = _mirror(hand)
        spec.arms[s]["ik"] = (target, pole, np.broadcast_to(hand, (n, 3, 3)))
        spec.arms[s]["clav_fwd"][:] = _deg(rng, 0, 10)
        spec.arms[s]["elev"][:] = math.radians(80)
        spec.arms[s]["plane"][:] = math.radians(90)
    # sway and roll lift a shoulder a little: lower the body where a planted hand would be out of reach
    _, wp = _upper_body(spec)
    drop = np.zeros(n)
    for s in (0, 1):
        d = spec.arms[s]["ik"][0] - wp[:, _ARMS[s][1]]
        flat = np.sqrt(d[:, 0] ** 2 + d[:, 2] ** 2)
        limit = 0.985 * (_L_UPPER[s] + _L_FORE[s])
        need = -d[:, 1] - np.sqrt(np.clip(limit ** 2 - flat ** 2, 0.0, None))
        drop = np.maximum(drop, need)     # continuous in time: the lifted hand of a swing needs less
    smooth = np.convolve(np.pad(drop, 2, mode="edge"), np.ones(5) / 5, mode="valid")
    spec.root[:, 1] -= np.maximum(drop, smooth)
    params["body_lowered_m"] = round(float(drop.max()), 4)
    return spec


def _rest_foot_pitch() -> float:
    return math.asin((ANKLE_HEIGHT - TOE_HEIGHT) / np.linalg.norm(sk.OFFSETS[_J["Toes_L"]]))


def _shoulder_heights(pitch: np.ndarray, pelvis_share: float) -> np.ndarray:
    """Height of the shoulder (UpperArm) joints above Hips for trunks pitched forward by ``pitch`` (K,)."""
    k = len(pitch)
    g = np.tile(np.eye(3), (k, sk.NUM_JOINTS, 1, 1))
    g[:, HIPS] = _rx(pelvis_share * pitch)
    g[:, SPINE] = g[:, HIPS] @ _rx(0.5 * (1 - pelvis_share) * pitch)
    g[:, CHEST] = g[:, SPINE] @ _rx(0.5 * (1 - pelvis_share) * pitch)
    for j in (NECK, HEAD, _ARMS[0][0], _ARMS[0][1]):
        g[:, j] = g[:, sk.PARENTS[j]]
    _, wp = forward_kinematics(_to_local(g), np.zeros((k, 3)))
    return wp[:, _ARMS[0][1], 1] - wp[:, HIPS, 1]


def _shoulders_over_hands(hips_h: float, reach: float, pelvis_share: float) -> float:
    """Trunk pitch (rad, 50-100 deg) that puts the shoulder joints ``reach`` above the floor when
    the Hips joint is ``hips_h`` above it."""
    pitch = np.radians(np.linspace(50.0, 100.0, 201))
    height = hips_h + _shoulder_heights(pitch, pelvis_share)   # decreasing in pitch
    return float(np.interp(reach, height[::-1], pitch[::-1]))


def _shoulder_forward(spec: _Spec) -> float:
    """Mean forward position of the shoulder joints relative to the root at t = 0 (root z = 0)."""
    g = np.tile(np.eye(3), (1, sk.NUM_JOINTS, 1, 1))
    g[0, HIPS] = spec.pelvis_matrix()[0]
    for j, ang in ((SPINE, spec.spine), (CHEST, spec.chest)):
        g[0, j] = g[0, sk.PARENTS[j]] @ _joint(ang[0, 0], ang[0, 1], ang[0, 2])
    for j in (NECK, HEAD, _ARMS[0][0], _ARMS[0][1], _ARMS[1][0], _ARMS[1][1]):
        g[0, j] = g[0, sk.PARENTS[j]]
    _, wp = forward_kinematics(_to_local(g), np.zeros((1, 3)))
    return float(0.5 * (wp[0, _ARMS[0][1], 2] + wp[0, _ARMS[1][1], 2]))


def _arm_flap(rng, t, f, params):
    spec = _standing(rng, t, params)
    bounce = _u(rng, 0.0, 0.02) if rng.random() < 0.5 else 0.0
    phase0 = _u(rng, 0, 1)
    c = t * f + phase0
    low, high = _deg(rng, 5, 40), _deg(rng, 70, 140)
    plane = _deg(rng, 0, 25)
    mode = ("both", "offset", "one")[int(rng.choice(3, p=[0.5, 0.25, 0.25]))]
    offset = _u(rng, 0.05, 0.5) if mode == "offset" else 0.0
    active = (0, 1) if mode != "one" else (int(rng.integers(2)),)
    _relaxed_arms(rng, spec)
    for s in active:
        ch = spec.arms[s]
        ph = c - (offset if s == 1 else 0.0)
        wave = 0.5 * (1 - np.cos(2 * np.pi * ph))
        ch["elev"] = low + (high - low) * wave
        ch["plane"][:] = plane
        ch["elbow"] = _deg(rng, 5, 25) + _deg(rng, 0, 20) * np.sin(2 * np.pi * ph)   # lags the upper arm
        ch["wrist"] = _deg(rng, 0, 30) * np.sin(2 * np.pi * (ph - 0.2))
        ch["clav_elev"] = _deg(rng, 5, 15) * np.clip((ch["elev"] - np.pi / 3) / (np.pi / 2), 0, 1)
    _fit_standing_height(spec, _u(rng, 4, 12), -bounce * 0.5 * (1 - np.cos(2 * np.pi * c)))
    params.update(low_deg=round(math.degrees(low), 1), high_deg=round(math.degrees(high), 1), symmetry=mode,
                  phase_offset=round(offset, 3), knee_bounce_m=round(bounce, 3))
    if mode == "one":
        params["side"] = "left" if active[0] == 0 else "right"
    return spec


def _arm_circle(rng, t, f, params):
    spec = _standing(rng, t, params)
    phase0 = _u(rng, 0, 1)
    direction = "forward" if rng.random() < 0.5 else "backward"
    cone = _deg(rng, 12, 45)
    elev, plane = _deg(rng, 75, 100), _deg(rng, 0, 30)
    mode = ("both", "alternating", "one")[int(rng.choice(3, p=[0.55, 0.2, 0.25]))]
    active = (0, 1) if mode != "one" else (int(rng.integers(2)),)
    _relaxed_arms(rng, spec)
    sign = 1.0 if direction == "forward" else -1.0
    centre = _shoulder(elev, plane, 0.0)
    axis = centre @ np.array([0.0, -1.0, 0.0])           # left arm direction at the cone's centre
    e2 = _unit(np.array([0.0, 1.0, 0.0]) - axis[1] * axis)
    e3 = np.cross(axis, e2)                                # forward-ish for the left arm
    if e3[2] < 0:
        e3 = -e3
    for s in active:
        ph = 2 * np.pi * (sign * (t * f + phase0 + (0.5 if (mode == "alternating" and s == 1) else 0.0)))
        d = np.cos(cone) * axis + np.sin(cone) * (np.cos(ph)[:, None] * e2 + np.sin(ph)[:, None] * e3)
        ch = spec.arms[s]
        ch["shoulder"] = rotation_between(axis, d) @ centre
        ch["elbow"][:] = _deg(rng, 0, 15)
        ch["wrist"][:] = _deg(rng, 0, 15)
        ch["clav_elev"][:] = _deg(rng, 0, 8)
    _fit_standing_height(spec, _u(rng, 4, 12))
    params.update(direction=direction, cone_half_angle_deg=round(math.degrees(cone), 1),
                  arm_elevation_deg=round(math.degrees(elev), 1), symmetry=mode)
    if mode == "one":
        params["side"] = "left" if active[0] == 0 else "right"
    return spec


def _head_bob(rng, t, f, params):
    spec = _standing(rng, t, params)
    phase0 = _u(rng, 0, 1)
    c = 2 * np.pi * (t * f + phase0)
    nod = _deg(rng, 6, 20)
    style = "nod" if rng.random() < 0.65 else "pigeon"
    if style == "nod":
        spec.neck[:, 0] = 0.4 * nod * (0.5 + 0.5 * np.sin(c))
        spec.head[:, 0] = 0.6 * nod * (0.5 + 0.5 * np.sin(c - 0.3))
    else:   # the head slides forward and back, staying level
        spec.neck[:, 0] = nod * (0.5 + 0.5 * np.sin(c))
        spec.head[:, 0] = -0.9 * nod * (0.5 + 0.5 * np.sin(c - 0.1))
    bounce = _u(rng, 0.0, 0.03) if rng.random() < 0.5 else 0.0
    shrug = _deg(rng, 0, 6)
    _relaxed_arms(rng, spec, "relaxed" if rng.random() < 0.7 else "bent")
    for s in (0, 1):
        spec.arms[s]["clav_elev"] = shrug * (0.5 + 0.5 * np.sin(c + 0.5))
    spec.chest[:, 0] = _deg(rng, 0, 3) * np.sin(c)
    _fit_standing_height(spec, _u(rng, 4, 12), -bounce * (0.5 + 0.5 * np.sin(c - 0.6)))
    params.update(nod_deg=round(math.degrees(nod), 1), style=style, body_bounce_m=round(bounce, 3),
                  shoulder_bounce_deg=round(math.degrees(shrug), 1))
    return spec


# ----------------------------------------------------------------------------------------------
# Captions
# ----------------------------------------------------------------------------------------------

def _captions(family: str, params: dict) -> list[str]:
    side = params.get("side", "")
    c: list[str]
    if family == "hop_in_place":
        c = ["a person hops in place", "a person jumps up and down on the spot",
             "someone does small two-footed jumps in place"]
    elif family == "hop_forward":
        c = ["a person hops forward", "a person jumps forward with both feet",
             "someone does a series of forward jumps"]
    elif family == "hop_one_foot":
        c = ["a person hops on one foot", f"a person hops on their {side} leg",
             f"someone jumps up and down on the {side} foot"]
    elif family == "jumping_jacks":
        c = ["a person does jumping jacks", "a person does star jumps",
             "someone jumps spreading arms and legs out and back in"]
    elif family == "squat":
        c = ["a person does squats", "a person squats down and stands back up",
             "someone performs bodyweight squats"]
    elif family == "sit_down_stand_up":
        c = ["a person sits down and stands up", "a person sits on an invisible chair and gets up",
             "someone lowers into a seated position and rises again"]
    elif family == "lie_down_get_up":
        c = ["a person lies down on the floor and gets up", "a person lies down on their back and stands back up",
             "someone gets down to lie on the ground, then gets up again"]
    elif family == "crawl":
        c = ["a person crawls on hands and knees", "a person crawls forward on all fours",
             "someone crawls along the floor"]
    elif family == "arm_flap":
        if params.get("symmetry") == "one":
            c = ["a person flaps one arm", f"a person flaps their {side} arm up and down",
                 f"someone raises and lowers the {side} arm repeatedly"]
        else:
            c = ["a person flaps their arms", "a person flaps both arms like a bird",
                 "someone moves both arms up and down at the sides"]
    elif family == "arm_circle":
        d = params["direction"]
        if params.get("symmetry") == "one":
            c = [f"a person circles their {side} arm", f"a person makes {d} circles with the {side} arm",
                 "someone rotates one arm in circles"]
        else:
            c = ["a person does arm circles", f"a person circles their arms {d}",
                 f"someone rotates both arms in {d} circles"]
    elif family == "head_bob":
        c = ["a person bobs their head", "a person nods their head to a beat",
             "someone bobs their head up and down"]
    else:   # pragma: no cover - make_take checks the family first
        raise AnyActError(family)
    return c


# ----------------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------------

@dataclass
class SynthTake:
    """One procedural take. ``frequency_hz``: the tempo of its rhythm (hops / s for hops, jack
    cycles / s for jumping_jacks, reps, gait cycles, flaps, circles, nods / s), None for
    sit_down_stand_up and lie_down_get_up. ``contacts``: (F, 2) bool, the left / right toe
    pinned on the floor. ``params``: the randomised parameters of this take."""

    name: str
    family: str
    motion: Motion
    captions: list[str]
    frequency_hz: float | None
    contacts: np.ndarray | None = None
    params: dict = field(default_factory=dict)


def _check_family(family) -> str:
    if not isinstance(family, str) or family not in FAMILIES:
        raise AnyActError(f"unknown synthetic motion family {family!r}; expected one of {', '.join(FAMILIES)}")
    return family


def make_take(family: str, rng: np.random.Generator, seconds: float | None = None,
              frequency_hz: float | None = None) -> SynthTake:
    """One random take of ``family`` drawn with ``rng``; ``seconds`` (2-60) overrides the random
    duration, ``frequency_hz`` the random tempo (within the family's :data:`TEMPO_HZ` range)."""
    family = _check_family(family)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if seconds is not None:
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float, np.integer, np.floating)) \
                or not math.isfinite(seconds) or not MIN_SECONDS <= seconds <= MAX_SECONDS:
            raise ValueError(f"seconds must be a number in [{MIN_SECONDS}, {MAX_SECONDS}], got {seconds!r}")
        seconds = float(seconds)
    if frequency_hz is not None:
        if family not in TEMPO_HZ:
            raise ValueError(f"frequency_hz: family {family!r} has no tempo")
        lo, hi = TEMPO_HZ[family]
        if isinstance(frequency_hz, bool) or not isinstance(frequency_hz, (int, float, np.integer, np.floating)) \
                or not math.isfinite(frequency_hz) or not lo <= frequency_hz <= hi:
            raise ValueError(f"frequency_hz for {family} must be in [{lo}, {hi}], got {frequency_hz!r}")
        frequency_hz = float(frequency_hz)

    if seconds is None:
        seconds = _u(rng, *_SECONDS[family])
    f = frequency_hz if frequency_hz is not None else (_u(rng, *TEMPO_HZ[family]) if family in TEMPO_HZ else None)
    n = max(int(round(seconds * FPS)), 2)
    t = np.arange(n) / FPS
    params: dict = {"seconds": round(n / FPS, 3)}
    if f is not None:
        params["tempo_hz"] = round(f, 4)
    if family == "hop_in_place":
        spec = _hops("in_place", rng, t, f, params)
    elif family == "hop_forward":
        spec = _hops("forward", rng, t, f, params)
    elif family == "hop_one_foot":
        spec = _hops("one_foot", rng, t, f, params)
    elif family == "jumping_jacks":
        spec = _hops("jacks", rng, t, 2.0 * f, params)
    elif family == "squat":
        spec = _squat(rng, t, f, params)
    elif family == "sit_down_stand_up":
        spec = _sit(rng, t, params)
    elif family == "lie_down_get_up":
        spec = _lie(rng, t, params)
    elif family == "crawl":
        spec = _crawl(rng, t, f, params)
    elif family == "arm_flap":
        spec = _arm_flap(rng, t, f, params)
    elif family == "arm_circle":
        spec = _arm_circle(rng, t, f, params)
    else:
        spec = _head_bob(rng, t, f, params)
    yaw = _u(rng, 0.0, 2 * np.pi)
    origin = np.array([_u(rng, -1.0, 1.0), 0.0, _u(rng, -1.0, 1.0)])
    params.update(facing_deg=round(math.degrees(yaw), 1), start_x=round(float(origin[0]), 3),
                  start_z=round(float(origin[2]), 3))
    motion = _assemble(spec, yaw, origin)
    captions = _captions(family, params)
    name = f"synth_{family}_{int(rng.integers(1 << 32)):08x}"
    return SynthTake(name=name, family=family, motion=motion, captions=captions, frequency_hz=f,
                     contacts=spec.contact.copy(), params=params)


def synthetic_takes(seed: int, per_family: int) -> list[SynthTake]:
    """``per_family`` takes of every family, deterministic for ``seed`` (take i of family k draws
    from ``default_rng([seed, k, i])``, so a larger per_family extends the same list)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(per_family, bool) or not isinstance(per_family, (int, np.integer)) or per_family < 0:
        raise ValueError(f"per_family must be a non-negative integer, got {per_family!r}")
    out = []
    for k, family in enumerate(FAMILIES):
        for i in range(int(per_family)):
            take = make_take(family, np.random.default_rng([int(seed), k, i]))
            take.name = f"synth_{family}_{int(seed)}_{i:03d}"
            out.append(take)
    return out
