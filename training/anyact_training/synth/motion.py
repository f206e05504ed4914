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
from anyact_runtime.motion.motion import Motion

from .families_floor import crawl, lie, sit
from .families_standing import arm_circle, arm_flap, head_bob, hops, squat
from .rig import FPS, assemble, rand_u

__all__ = ["FAMILIES", "PARAMETER_RANGES", "TEMPO_HZ", "SynthTake", "make_take", "synthetic_takes"]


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
        seconds = rand_u(rng, *_SECONDS[family])
    f = frequency_hz if frequency_hz is not None else (rand_u(rng, *TEMPO_HZ[family]) if family in TEMPO_HZ else None)
    n = max(int(round(seconds * FPS)), 2)
    t = np.arange(n) / FPS
    params: dict = {"seconds": round(n / FPS, 3)}
    if f is not None:
        params["tempo_hz"] = round(f, 4)
    if family == "hop_in_place":
        spec = hops("in_place", rng, t, f, params)
    elif family == "hop_forward":
        spec = hops("forward", rng, t, f, params)
    elif family == "hop_one_foot":
        spec = hops("one_foot", rng, t, f, params)
    elif family == "jumping_jacks":
        spec = hops("jacks", rng, t, 2.0 * f, params)
    elif family == "squat":
        spec = squat(rng, t, f, params)
    elif family == "sit_down_stand_up":
        spec = sit(rng, t, params)
    elif family == "lie_down_get_up":
        spec = lie(rng, t, params)
    elif family == "crawl":
        spec = crawl(rng, t, f, params)
    elif family == "arm_flap":
        spec = arm_flap(rng, t, f, params)
    elif family == "arm_circle":
        spec = arm_circle(rng, t, f, params)
    else:
        spec = head_bob(rng, t, f, params)
    yaw = rand_u(rng, 0.0, 2 * np.pi)
    origin = np.array([rand_u(rng, -1.0, 1.0), 0.0, rand_u(rng, -1.0, 1.0)])
    params.update(facing_deg=round(math.degrees(yaw), 1), start_x=round(float(origin[0]), 3),
                  start_z=round(float(origin[2]), 3))
    motion = assemble(spec, yaw, origin)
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
