"""Procedural human motion (training/anyact_training/synth/motion.py): every family on our skeleton,
feet on (never through) the floor and still while planted, ballistic hops at the requested tempo,
arms flapping at theirs, the poses each family promises (seated hips, lying on the floor, hands on
the floor), determinism, and clear errors for bad arguments."""
from __future__ import annotations

import math

import numpy as np
import pytest

from anyact_runtime.errors import AnyActError
from anyact_runtime.geometry.metrics import dominant_frequency
from anyact_runtime.motion import skeleton as sk
from anyact_training.synth import motion as sm
from anyact_training.synth import rig

pytestmark = pytest.mark.torch

J = sk.JOINT_INDEX
TOES = (J["Toes_L"], J["Toes_R"])
FEET = list(sk.FOOT_JOINTS)
HOPS = ("hop_in_place", "hop_forward", "hop_one_foot", "jumping_jacks")
BONE = np.linalg.norm(sk.OFFSETS, axis=1)


def _take(family, seed, **kw):
    return sm.make_take(family, np.random.default_rng([2024, seed]), **kw)


@pytest.fixture(scope="module")
def takes():
    """Three random takes per family (one of them 4 s, the shortest default duration)."""
    out = {}
    for k, fam in enumerate(sm.FAMILIES):
        out[fam] = [_take(fam, 10 * k + i, seconds=4.0 if i == 0 else None) for i in range(3)]
    return out


@pytest.fixture(scope="module")
def joints(takes):
    return {fam: [t.motion.joints() for t in ts] for fam, ts in takes.items()}


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of the runs of True in a 1-D bool array."""
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


# ---- every family -------------------------------------------------------------------------

def test_families_listed():
    assert sm.FAMILIES == ("hop_in_place", "hop_forward", "hop_one_foot", "jumping_jacks", "squat",
                           "sit_down_stand_up", "lie_down_get_up", "crawl", "arm_flap", "arm_circle", "head_bob")


@pytest.mark.parametrize("family", sm.FAMILIES)
def test_finite_motion_on_our_skeleton(takes, joints, family):
    for i, (take, p) in enumerate(zip(takes[family], joints[family])):
        m = take.motion
        assert take.family == family and take.name.startswith(f"synth_{family}")
        assert m.fps == 20.0 and np.isfinite(m.rotations).all() and np.isfinite(p).all()
        assert np.allclose(m.skeleton_offsets, sk.OFFSETS)
        lo, hi = (6.5, 10.0) if family == "lie_down_get_up" else (4.0, 10.0)
        if i == 0:
            assert m.num_frames == 80       # seconds=4.0 asked
        else:
            assert lo - 0.05 <= m.seconds <= hi + 0.05
        # proper rotations, the root carries no rotation, and the bones keep our lengths
        eye = np.swapaxes(m.rotations, -1, -2) @ m.rotations
        assert np.abs(eye - np.eye(3)).max() < 1e-9
        assert np.allclose(np.linalg.det(m.rotations), 1.0)
        assert np.allclose(m.rotations[:, 0], np.eye(3))
        for j, par in enumerate(sk.PARENTS):
            if par >= 0:
                length = np.linalg.norm(p[:, j] - p[:, par], axis=-1)
                assert np.allclose(length, BONE[j], atol=1e-9), sk.JOINT_NAMES[j]
        # no teleporting joints at 20 fps
        assert np.linalg.norm(np.diff(p, axis=0), axis=-1).max() < 0.35
        assert take.contacts.shape == (m.num_frames, 2) and take.contacts.dtype == bool


@pytest.mark.parametrize("family", sm.FAMILIES)
def test_captions(takes, family):
    for take in takes[family]:
        assert 2 <= len(take.captions) <= 3
        for c in take.captions:
            assert c == c.lower().strip() and c.startswith(("a person ", "someone ")) and len(c.split()) >= 3
    words = {"hop_in_place": "hops in place", "hop_forward": "hops forward", "hop_one_foot": "one foot",
             "jumping_jacks": "jumping jacks", "squat": "squats", "sit_down_stand_up": "sits down and stands up",
             "lie_down_get_up": "lies down", "crawl": "crawls", "arm_flap": "flaps", "arm_circle": "circle",
             "head_bob": "bobs their head"}
    assert any(words[family] in c for t in takes[family] for c in t.captions)


@pytest.mark.parametrize("family", sm.FAMILIES)
def test_feet_on_the_floor_and_still_while_planted(takes, joints, family):
    for take, p in zip(takes[family], joints[family]):
        assert p[:, FEET, 1].min() > -0.02
        assert p[:, 1:, 1].min() > 0.0      # no body joint (joint_Root is no body part) under the floor
        for s, toe in enumerate(TOES):
            c = take.contacts[:, s]
            if c.any():   # a planted toe lies at the mocap's floor height (crawl: the foot on its top) ...
                assert np.abs(p[c, toe, 1] - rig.TOE_HEIGHT).max() < (0.015 if family == "crawl" else 0.001)
            both = c[1:] & c[:-1]
            if both.any():   # ... and does not slide
                step = np.linalg.norm(np.diff(p[:, toe], axis=0), axis=-1)[both]
                assert step.max() < 0.01, f"{take.name}: planted toe moves {step.max():.3f} m in a frame"


@pytest.mark.parametrize("family", sm.FAMILIES)
def test_knees_never_bend_backwards(takes, joints, family):
    for p in joints[family]:
        left = p[:, J["UpperLeg_L"]] - p[:, J["UpperLeg_R"]]   # the pelvis' left axis
        for side in "LR":
            thigh = p[:, J["LowerLeg_" + side]] - p[:, J["UpperLeg_" + side]]
            shin = p[:, J["Foot_" + side]] - p[:, J["LowerLeg_" + side]]
            # a flexing knee turns the shin backwards: cross(thigh, shin) points to the left
            hinge = (np.cross(thigh, shin) * left).sum(-1) / (np.linalg.norm(left, axis=-1) * rig.L_THIGH * rig.L_SHIN)
            assert hinge.min() > -0.02


# ---- hops ---------------------------------------------------------------------------------

@pytest.mark.parametrize("family", HOPS)
@pytest.mark.parametrize("tempo", ["low", "high"])
def test_hops_are_ballistic_at_the_requested_tempo(family, tempo):
    lo, hi = sm.TEMPO_HZ[family]
    f = lo + 0.05 * (hi - lo) if tempo == "low" else hi - 0.05 * (hi - lo)
    take = _take(family, 7 if tempo == "low" else 8, seconds=6.0, frequency_hz=f)
    assert take.frequency_hz == pytest.approx(f)
    hop_rate = 2 * f if family == "jumping_jacks" else f
    p = take.motion.joints()
    y = take.motion.root_positions[:, 1]
    # flight, found from the geometry alone: every foot joint above where it stands
    airborne = p[:, FEET, 1].min(axis=1) > rig.TOE_HEIGHT + 0.004
    assert not (airborne & take.contacts.any(axis=1)).any()     # the contacts agree with the geometry
    runs = [(a, b) for a, b in _runs(airborne) if b - a >= 3 and a > 0 and b < len(y)]
    assert len(runs) >= int(6.0 * hop_rate) - 2
    flight_s = take.params["flight_s"]
    assert flight_s == pytest.approx(take.params["flight_share"] / hop_rate, abs=2e-3)
    y0 = take.params["takeoff_height_m"]
    assert y[take.contacts.any(axis=1)].max() <= y0 + 1e-9      # stance never above take-off height
    for a, b in runs:
        tt = np.arange(a, b) / 20.0
        coef = np.polyfit(tt, y[a:b], 2)
        assert abs(2 * coef[0] + rig.GRAVITY) < 0.05, f"flight acceleration {2 * coef[0]:.3f} m/s^2"
        assert (b - a - 1) / 20.0 <= flight_s + 1e-9
        # the fitted parabola leaves and meets the take-off height flight_s apart (apex g T^2 / 8)
        roots = np.roots(coef - np.array([0.0, 0.0, y0]))
        assert np.isreal(roots).all() and abs(np.ptp(roots.real) - flight_s) < 2e-3
        assert y[a:b].max() - y0 <= rig.GRAVITY * flight_s ** 2 / 8 + 1e-6
    got = dominant_frequency(y, 20.0, min_hz=0.5)
    assert got == pytest.approx(hop_rate, rel=0.1), f"root height at {got:.2f} Hz, asked {hop_rate:.2f}"


def test_hop_forward_travels_and_hop_in_place_stays(takes):
    for take in takes["hop_forward"]:
        r = take.motion.root_positions
        speed = np.linalg.norm(r[-1, [0, 2]] - r[0, [0, 2]]) / take.motion.seconds
        assert speed == pytest.approx(take.params["speed_m_s"], rel=0.1) and speed > 0.3
    for take in takes["hop_in_place"]:
        r = take.motion.root_positions
        assert np.ptp(r[:, 0]) < 0.05 and np.ptp(r[:, 2]) < 0.05


def test_hop_one_foot_uses_one_foot(takes, joints):
    for take, p in zip(takes["hop_one_foot"], joints["hop_one_foot"]):
        stance = 0 if take.params["side"] == "left" else 1
        assert take.contacts[:, stance].any() and not take.contacts[:, 1 - stance].any()
        free_toe = p[:, TOES[1 - stance], 1]
        assert free_toe.min() > 0.12      # the free foot never comes down
        assert any(take.params["side"] in c for c in take.captions)


def test_jumping_jacks_spread_and_close(takes, joints):
    for take, p in zip(takes["jumping_jacks"], joints["jumping_jacks"]):
        gap = np.linalg.norm(p[:, J["Foot_L"]] - p[:, J["Foot_R"]], axis=-1)
        assert gap.max() > 0.4 and gap.min() < 0.3
        wrist = p[:, [J["Hand_L"], J["Hand_R"]], 1].mean(1)
        assert dominant_frequency(wrist, 20.0, min_hz=0.5) == pytest.approx(take.frequency_hz, rel=0.1)
        assert wrist.max() - p[:, J["Head"], 1].max() > 0.0   # hands above the head at the top


# ---- arms and head ----------------------------------------------------------------------------

@pytest.mark.parametrize("f", [0.8, 1.5, 2.5])
def test_arm_flap_wrists_at_the_requested_frequency(f):
    for seed in range(3):
        take = _take("arm_flap", 100 + seed, seconds=5.0, frequency_hz=f)
        p = take.motion.joints()
        side = take.params.get("side")                      # one-armed takes: the flapping arm
        names = {"left": ["_L"], "right": ["_R"]}.get(side, ["_L", "_R"])
        sides = [J["Hand" + n] for n in names]
        wrist = p[:, sides, 1]
        assert np.ptp(wrist, axis=0).min() > 0.2
        assert dominant_frequency(wrist, 20.0, min_hz=0.5) == pytest.approx(f, rel=0.1)
        # flapping happens in the frontal plane: the wrist stays near the shoulder's plane
        arm = [J["UpperArm" + n] for n in names]
        yaw = math.radians(take.params["facing_deg"])
        fwd = np.array([math.sin(yaw), 0.0, math.cos(yaw)])
        assert np.abs((p[:, sides] - p[:, arm]) @ fwd).max() < 0.3


@pytest.mark.parametrize("direction", ["forward", "backward"])
def test_arm_circles(direction):
    seen = 0
    for seed in range(40):
        take = _take("arm_circle", 200 + seed, seconds=5.0, frequency_hz=1.2)
        if take.params["direction"] != direction or take.params["symmetry"] == "one":
            continue
        seen += 1
        p = take.motion.joints()
        yaw = math.radians(take.params["facing_deg"])
        fwd = np.array([math.sin(yaw), 0.0, math.cos(yaw)])
        rel = p[:, J["Hand_L"]] - p[:, J["UpperArm_L"]]
        height, ahead = rel[:, 1], rel @ fwd
        assert dominant_frequency(height, 20.0, min_hz=0.5) == pytest.approx(1.2, rel=0.1)
        # forward circles: the hand moves forward while it is high, backward circles the reverse
        v_ahead = np.gradient(ahead)
        high = height > np.median(height)
        assert np.sign(v_ahead[high].mean()) == (1 if direction == "forward" else -1)
        if seen == 3:
            break
    assert seen >= 2


def test_head_bob_nods_at_the_tempo():
    take = _take("head_bob", 300, seconds=5.0, frequency_hz=2.0)
    p = take.motion.joints()
    rel = p[:, J["Head"]] - p[:, J["Neck"]]
    assert dominant_frequency(rel, 20.0, min_hz=0.5) == pytest.approx(2.0, rel=0.1)
    assert np.ptp(p[:, J["Hips"], 1]) < 0.05    # the body stays put


# ---- poses ----------------------------------------------------------------------------------

def test_squat_goes_down_and_up(takes, joints):
    for take, p in zip(takes["squat"], joints["squat"]):
        hips = p[:, J["Hips"], 1]
        assert hips.max() > 0.85 and hips.min() < hips.max() - 0.15
        assert take.contacts.all()


def test_sit_reaches_a_seated_hip_height(takes, joints):
    for take, p in zip(takes["sit_down_stand_up"], joints["sit_down_stand_up"]):
        hips = p[:, J["Hips"], 1]
        assert hips.min() < 0.6 and hips[0] > 0.85 and hips[-1] > 0.85
        low = hips.argmin()   # seated: hips behind the feet, knees in front of the hips
        feet_z = p[low, [J["Foot_L"], J["Foot_R"]]].mean(0)
        yaw = math.radians(take.params["facing_deg"])
        fwd = np.array([math.sin(yaw), 0.0, math.cos(yaw)])
        assert (feet_z - p[low, J["Hips"]]) @ fwd > 0.2
        assert take.contacts.all()


def test_lie_down_reaches_the_floor(takes, joints):
    for _take, p in zip(takes["lie_down_get_up"], joints["lie_down_get_up"]):
        hips, head = p[:, J["Hips"], 1], p[:, J["Head"], 1]
        assert hips.min() < 0.3 and head.min() < 0.25
        lying = (hips < 0.3) & (head < 0.3)
        assert lying.sum() >= 5          # lies there for a while, with hips and head both down
        assert hips[0] > 0.85 and hips[-1] > 0.85   # and gets up again


def test_crawl_on_hands_and_knees(takes, joints):
    for take, p in zip(takes["crawl"], joints["crawl"]):
        hands = p[:, [J["Hand_L"], J["Hand_R"]], 1]
        knees = p[:, [J["LowerLeg_L"], J["LowerLeg_R"]], 1]
        assert np.median(hands.min(axis=1)) < 0.06 and hands.max() < 0.2
        for h in (J["Hand_L"], J["Hand_R"]):          # a hand on the floor stays where it was put
            down = p[:, h, 1] < 0.042
            assert down.mean() > 0.4
            both = down[1:] & down[:-1]
            assert np.linalg.norm(np.diff(p[:, h], axis=0), axis=-1)[both].max() < 0.01
        assert np.median(knees.min(axis=1)) < 0.1 and knees.max() < 0.2
        hips, shoulders = p[:, J["Hips"], 1], p[:, [J["UpperArm_L"], J["UpperArm_R"]], 1].mean(1)
        assert 0.35 < hips.min() and hips.max() < 0.6 and np.abs(shoulders - hips).max() < 0.2   # trunk level
        r = take.motion.root_positions
        yaw = math.radians(take.params["facing_deg"])
        travel = (r[-1] - r[0]) @ np.array([math.sin(yaw), 0.0, math.cos(yaw)])
        assert travel > 0.1 * take.motion.seconds * take.frequency_hz   # forward, >= 0.15 m per cycle minus slack


# ---- randomisation, determinism, errors ----------------------------------------------------

def test_takes_are_randomised(takes):
    for fam, ts in takes.items():
        assert len({round(t.params["facing_deg"]) for t in ts}) == len(ts)
        if fam in sm.TEMPO_HZ:
            lo, hi = sm.TEMPO_HZ[fam]
            assert all(lo <= t.frequency_hz <= hi for t in ts)
            assert len({t.frequency_hz for t in ts}) == len(ts)
        else:
            assert all(t.frequency_hz is None for t in ts)


def test_synthetic_takes_deterministic_for_a_seed():
    a, b, c = sm.synthetic_takes(3, 1), sm.synthetic_takes(3, 1), sm.synthetic_takes(4, 1)
    assert len(a) == len(sm.FAMILIES) and [t.family for t in a] == list(sm.FAMILIES)
    assert len({t.name for t in a}) == len(a)
    for x, y, z in zip(a, b, c):
        assert x.name == y.name and x.captions == y.captions and x.frequency_hz == y.frequency_hz
        assert np.array_equal(x.motion.rotations, y.motion.rotations)
        assert np.array_equal(x.motion.root_positions, y.motion.root_positions)
        assert not np.array_equal(x.motion.root_positions[0], z.motion.root_positions[0])
    longer = sm.synthetic_takes(3, 2)
    assert [t.name for t in longer[::2]] == [t.name for t in a]   # more per family extends the same list
    assert sm.synthetic_takes(3, 0) == []


def test_bad_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(AnyActError, match="family 'moonwalk'.*hop_in_place"):
        sm.make_take("moonwalk", rng)
    with pytest.raises(AnyActError, match="family"):
        sm.make_take(None, rng)
    with pytest.raises(ValueError, match="rng"):
        sm.make_take("squat", 0)
    for bad in (-1.0, 0.5, 1000.0, float("nan"), "5", True):
        with pytest.raises(ValueError, match="seconds"):
            sm.make_take("squat", rng, seconds=bad)
    for bad in (0.1, 10.0, float("inf")):
        with pytest.raises(ValueError, match="frequency_hz"):
            sm.make_take("arm_flap", rng, frequency_hz=bad)
    with pytest.raises(ValueError, match="frequency_hz"):
        sm.make_take("sit_down_stand_up", rng, frequency_hz=1.0)
    for seed, per in ((-1, 1), (1.5, 1), ("0", 1), (0, -2), (0, 1.5)):
        with pytest.raises(ValueError, match="seed|per_family"):
            sm.synthetic_takes(seed, per)
