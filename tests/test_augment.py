"""Augmentation against the class shortcut, motion level (training/anyact_training/data/augment.py);
the cue level (augment_cue.py) is tested in test_augment_cue.py."""
from __future__ import annotations

import json

import numpy as np
import pytest

from anyact_runtime.geometry.metrics import dominant_frequency
from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.features import facing_angles, features_to_motion, motion_to_features
from anyact_runtime.motion.motion import Motion
from anyact_runtime.motion.rotations import axis_rotation, euler_to_matrix, yaw_matrix
from anyact_training.data import augment as A

pytestmark = pytest.mark.torch

FPS = 20.0
J = sk.JOINT_INDEX


# ---------------------------------------------------------------------------------------------
# synthetic motions on the skeleton
# ---------------------------------------------------------------------------------------------

def swing_motion(frames: int, hz: float, fps: float = FPS, turn: float = 0.0) -> Motion:
    """Standing on the skeleton (bones along local x; the Hips frame turned so the spine points
    up), the left arm swinging at ``hz`` about the shoulder, walking forward slowly, the body
    turning at ``turn`` rad/s."""
    t = np.arange(frames) / fps
    rot = np.broadcast_to(np.eye(3), (frames, 22, 3, 3)).copy()
    rot[:, J["Hips"]] = yaw_matrix(turn * t) @ axis_rotation("Z", np.full(frames, np.pi / 2))
    rot[:, J["UpperArm_L"]] = axis_rotation("Y", 0.8 * np.sin(2 * np.pi * hz * t))
    rot[:, J["LowerArm_L"]] = axis_rotation("Z", 0.3 + 0.2 * np.sin(2 * np.pi * hz * t + 0.5))
    root = np.stack([np.zeros(frames), np.zeros(frames), 0.5 * t], axis=1)
    return Motion(rot, root, fps)


def random_motion(frames: int, seed: int = 0, fps: float = FPS) -> Motion:
    """Smooth random local rotations on every joint and a wandering root."""
    r = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    amp = r.uniform(0.2, 1.0, (1, 22, 3))
    freq = r.uniform(0.2, 2.0, (1, 22, 3))
    phase = r.uniform(0, 2 * np.pi, (1, 22, 3))
    eul = amp * np.sin(2 * np.pi * freq * t[:, None, None] + phase)
    rot = euler_to_matrix(eul, "ZXY")
    rot[:, 0] = np.eye(3)
    root = np.cumsum(r.normal(0, 0.02, (frames, 3)), axis=0) + [0.0, 0.0, 0.0]
    return Motion(rot, root, fps)


def hand_signal(motion: Motion) -> np.ndarray:
    j = motion.joints()
    return (j[:, J["Hand_L"]] - j[:, J["Hips"]])


def rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return 2.0 * np.arcsin(np.clip(np.linalg.norm(a - b, axis=(-2, -1)) / (2.0 * np.sqrt(2.0)), 0, 1))


def binomial_ok(hits: int, n: int, p: float, sigmas: float = 4.5) -> bool:
    return abs(hits - n * p) <= sigmas * np.sqrt(n * p * (1 - p)) + 1


@pytest.fixture(scope="module")
def data_takes(processed):
    """The manifest, and the val + test takes (the train split is 230 MB to read) as 20 fps Motions."""
    manifest = json.loads((processed / "manifest.json").read_text())
    features, index = {}, {}
    for s in ("val", "test"):
        with np.load(processed / f"{s}.npz") as d:
            features[s] = d["features"]  # read once (an NpzFile re-reads on every access)
            for name, st, n in zip(d["names"], d["starts"], d["lengths"]):
                index[str(name)] = (s, int(st), int(n))

    def load(name):
        s, st, n = index[name]
        return features_to_motion(features[s][st:st + n].astype(np.float64), FPS)

    return manifest, index, load


# ---------------------------------------------------------------------------------------------
# time warps
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("frames,speed", [(100, 2.0), (101, 2.0), (57, 0.5), (80, 1.37), (33, 0.71), (5, 1.9)])
def test_time_warp_length_and_ends(frames, speed):
    m = random_motion(frames)
    w = A.time_warp(m, speed)
    assert w.num_frames == round(frames / speed)
    assert w.fps == m.fps
    np.testing.assert_allclose(w.rotations[0], m.rotations[0], atol=1e-12)
    np.testing.assert_allclose(w.rotations[-1], m.rotations[-1], atol=1e-12)
    np.testing.assert_allclose(w.root_positions[[0, -1]], m.root_positions[[0, -1]], atol=1e-12)


def test_time_warp_interpolates_between_frames():
    """speed 1/2: odd output frames lie half-way (slerp / lerp) between two source frames."""
    m = random_motion(40, seed=3)
    w = A.time_warp(m, 0.5)  # 80 frames: output k at source k * 39 / 79
    src = np.arange(80) * 39 / 79
    i0 = np.floor(src).astype(int)
    frac = src - i0
    k = 11
    expect_root = (1 - frac[k]) * m.root_positions[i0[k]] + frac[k] * m.root_positions[i0[k] + 1]
    np.testing.assert_allclose(w.root_positions[k], expect_root, atol=1e-12)
    # the rotation lies on the geodesic: angles to the two neighbours add up to their distance
    a = rotation_angle(w.rotations[k], m.rotations[i0[k]])
    b = rotation_angle(w.rotations[k], m.rotations[i0[k] + 1])
    ab = rotation_angle(m.rotations[i0[k]], m.rotations[i0[k] + 1])
    np.testing.assert_allclose(a + b, ab, atol=1e-9)
    np.testing.assert_allclose(a, frac[k] * ab, atol=1e-9)


def test_time_warp_2x_halves_the_period_synthetic():
    m = swing_motion(400, hz=0.8)
    w = A.time_warp(m, 2.0)
    f0 = dominant_frequency(hand_signal(m), FPS, min_hz=0.3)
    f1 = dominant_frequency(hand_signal(w), FPS, min_hz=0.3)
    assert abs(f0 - 0.8) < 0.03
    realised = (m.num_frames - 1) / (w.num_frames - 1)
    assert abs(realised - 2.0) < 0.02
    # period halves: 1/f1 = (1/f0)/2, to the spectrum's bin (20/1024 Hz) and the realised speed
    assert abs(f1 / f0 - 2.0) < 0.05, (f0, f1)
    # 0.5x doubles it
    f2 = dominant_frequency(hand_signal(A.time_warp(m, 0.5)), FPS, min_hz=0.3)
    assert abs(f0 / f2 - 2.0) < 0.05, (f0, f2)


@pytest.mark.data
def test_time_warp_2x_halves_the_period_bandai_walk(data_takes):
    manifest, index, load = data_takes
    walks = sorted((t["frames"], t["file"]) for t in manifest["takes"]
                   if t["content"] == "walk" and t["file"] in index)
    frames, name = walks[-1]
    assert frames >= 200
    m = load(name)
    w = A.time_warp(m, 2.0)

    def feet(motion):
        j = motion.joints()
        return (j[:, [J["Foot_L"], J["Foot_R"]]] - j[:, J["Hips"]][:, None]).reshape(len(j), -1)

    f0 = dominant_frequency(feet(m), FPS, min_hz=0.5)
    f1 = dominant_frequency(feet(w), FPS, min_hz=0.5)
    assert 0.5 < f0 < 1.5  # a stride
    assert abs(f1 / f0 - 2.0) < 0.06, (f0, f1)


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, "fast", None])
def test_time_warp_bad_speed(bad):
    with pytest.raises(ValueError, match="speed must be a finite number > 0"):
        A.time_warp(random_motion(10), bad)


def test_time_warp_needs_a_motion():
    with pytest.raises(TypeError, match="Motion"):
        A.time_warp(np.zeros((10, 22, 3)), 2.0)


def test_smooth_warp_monotone_bounded_keeps_ends():
    m = random_motion(120, seed=1)
    for seed in range(20):
        src = A.smooth_warp_times(120, FPS, np.random.default_rng(seed), 1.0)
        rate = np.diff(src)
        assert src[0] == 0.0 and src[-1] == 119.0
        assert (rate > 0).all()
        lo, hi = A.SMOOTH_WARP_RATE
        assert rate.min() >= lo - 1e-9 and rate.max() <= hi + 1e-9
        # at strength 1 the rate touches a bound: clearly non-uniform
        assert np.isclose(rate.min(), lo, atol=1e-9) or np.isclose(rate.max(), hi, atol=1e-9)
        np.testing.assert_allclose(rate.mean(), 1.0, atol=1e-12)
        # smooth: the rate changes by at most 0.15 per frame (sigma 0.4 s = 8 frames)
        assert np.abs(np.diff(rate)).max() < 0.15
    w = A.smooth_warp(m, np.random.default_rng(0), 1.0)
    assert w.num_frames == m.num_frames
    np.testing.assert_allclose(w.rotations[[0, -1]], m.rotations[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(w.root_positions[[0, -1]], m.root_positions[[0, -1]], atol=1e-12)
    assert not np.allclose(w.root_positions, m.root_positions, atol=1e-3)


def test_smooth_warp_strength_scales_the_deviation():
    d = []
    for s in (0.0, 0.5, 1.0):
        src = A.smooth_warp_times(100, FPS, np.random.default_rng(7), s)
        d.append(np.abs(np.diff(src) - 1).max())
    assert d[0] == 0.0
    np.testing.assert_allclose(d[1], 0.5 * d[2], rtol=1e-9)
    m = random_motion(50)
    w = A.smooth_warp(m, np.random.default_rng(0), 0.0)
    np.testing.assert_allclose(w.rotations, m.rotations, atol=1e-12)


@pytest.mark.parametrize("bad", [-0.1, 1.5, np.nan, "x"])
def test_smooth_warp_bad_strength(bad):
    with pytest.raises(ValueError, match="strength must be a number in \\[0, 1\\]"):
        A.smooth_warp(random_motion(20), np.random.default_rng(0), bad)


def test_smooth_warp_needs_a_generator():
    with pytest.raises(TypeError, match="Generator"):
        A.smooth_warp(random_motion(20), 0, 0.5)


# ---------------------------------------------------------------------------------------------
# mirror
# ---------------------------------------------------------------------------------------------

def test_mirror_twice_is_identity():
    m = random_motion(60, seed=2)
    mm = A.mirror(A.mirror(m))
    assert np.array_equal(mm.rotations, m.rotations)
    assert np.array_equal(mm.root_positions, m.root_positions)
    np.testing.assert_allclose(mm.joints(), m.joints(), atol=1e-9)


def _chain_asymmetry() -> np.ndarray:
    """Per joint: the sum over its chain of |offset_k - P_parent(k) offset_mirror(k)|, i.e. the
    most the skeleton's own left/right asymmetry can move a mirrored joint from the exact mirror."""
    off = sk.OFFSETS
    perm = A.MIRROR_PERMUTATION
    out = np.zeros(22)
    for k, p in enumerate(sk.PARENTS):
        ps = A.MIRROR_SIGNS[p] if p >= 0 else np.array([-1.0, 1.0, 1.0])
        own = np.linalg.norm(off[k] - ps * off[perm[k]])
        out[k] = own + (out[p] if p >= 0 else 0.0)
    return out


def test_mirror_signs_match_the_skeleton_offsets():
    # every joint's reflection maps each child's offset onto the mirror child's offset
    bound = _chain_asymmetry()
    assert bound.max() < 1e-5  # the asymmetry of the median offsets: 7.4 micrometres at the wrists
    assert bound[J["Hand_L"]] > 0  # ... and not zero: the wrist test below needs the tolerance
    # and a wrong reflection would not: flipping x instead of y at the hips moves the legs by cm
    assert np.linalg.norm(sk.OFFSETS[J["UpperLeg_L"]] - np.array([-1, 1, 1]) * sk.OFFSETS[J["UpperLeg_R"]]) > 0.1


@pytest.mark.parametrize("seed", [0, 1])
def test_mirrored_left_wrist_is_the_right_wrist_with_x_negated(seed):
    m = random_motion(80, seed=seed)
    j, jm = m.joints(), A.mirror(m).joints()
    bound = _chain_asymmetry()
    err_l = np.linalg.norm(jm[:, J["Hand_L"]] - j[:, J["Hand_R"]] * [-1, 1, 1], axis=-1).max()
    err_r = np.linalg.norm(jm[:, J["Hand_R"]] - j[:, J["Hand_L"]] * [-1, 1, 1], axis=-1).max()
    # measured 3-5 micrometres; the bound from the offsets is 7.4 micrometres for the wrist
    assert err_l <= bound[J["Hand_L"]] + 1e-12 and err_r <= bound[J["Hand_R"]] + 1e-12
    assert err_l < 1e-5
    # every joint, each within its own chain's bound
    err = np.linalg.norm(jm - j[:, list(A.MIRROR_PERMUTATION)] * [-1, 1, 1], axis=-1).max(0)
    assert (err <= bound + 1e-12).all(), err - bound
    # a real mirror: the wrist does move (x changes sign), the motion is not just relabelled
    assert np.abs(jm[:, J["Hand_L"]] - j[:, J["Hand_L"]]).max() > 0.1


def test_mirror_keeps_a_valid_root_and_swaps_facing():
    m = random_motion(40, seed=4)
    mm = A.mirror(m)
    assert np.array_equal(mm.rotations[:, 0], np.broadcast_to(np.eye(3), (40, 3, 3)))
    np.testing.assert_array_equal(mm.root_positions[:, 0], -m.root_positions[:, 0])
    np.testing.assert_allclose(np.linalg.det(mm.rotations), 1.0, atol=1e-9)
    # the facing yaw of a turning upright body is mirrored (theta -> -theta)
    u = swing_motion(60, 1.0, turn=1.5)
    th, thm = facing_angles(u.joints()), facing_angles(A.mirror(u).joints())
    assert np.ptp(th) > 1.0
    np.testing.assert_allclose(np.angle(np.exp(1j * (th + thm))), 0.0, atol=1e-4)


@pytest.mark.data
def test_mirror_frames_match_the_data(data_takes):
    """The leaf joints' reflections are not fixed by the offsets: on real takes the yaw-aligned
    mean of W_mirror(j)^T diag(-1,1,1) W_j has the signs of MIRROR_SIGNS on its diagonal."""
    manifest, index, load = data_takes
    names = [t["file"] for t in manifest["takes"] if t["file"] in index][::10]
    acc = np.zeros((22, 3, 3))
    n = 0
    for name in names:
        wr, wp = load(name).world()
        wr = np.swapaxes(yaw_matrix(facing_angles(wp)), -1, -2)[:, None] @ wr
        acc += np.einsum("fjba,bc,fjcd->jad", wr[:, list(A.MIRROR_PERMUTATION)], np.diag([-1.0, 1, 1]), wr)
        n += len(wr)
    diag = np.diagonal(acc / n, axis1=1, axis2=2)
    assert (np.sign(diag[1:]) == A.MIRROR_SIGNS[1:]).all(), np.round(diag, 2)
    assert np.abs(diag[1:]).min() > 0.15


def test_mirror_caption():
    assert A.mirror_caption("a feminine person waves the left hand") == "a feminine person waves the right hand"
    assert A.mirror_caption("Right then left, LEFT") == "Left then right, RIGHT"
    assert A.mirror_caption("walks, turning to the right") == "walks, turning to the left"
    assert A.mirror_caption("a person bows; leftover brightness") == "a person bows; leftover brightness"
    with pytest.raises(TypeError):
        A.mirror_caption(None)


# ---------------------------------------------------------------------------------------------
# recombine
# ---------------------------------------------------------------------------------------------

def test_recombine_lower_fk_of_a_upper_rotations_of_b():
    a, b = random_motion(50, seed=5), random_motion(70, seed=6)
    r = A.recombine(a, b)
    assert r.num_frames == 50
    lower, upper = list(A.LOWER_BODY_JOINTS), list(A.UPPER_BODY_JOINTS)
    assert sorted(lower + upper) == list(range(22))
    assert {sk.JOINT_NAMES[j] for j in upper} >= {"Spine", "Chest", "Neck", "Head", "Hand_L", "Shoulder_R"}
    np.testing.assert_array_equal(r.root_positions, a.root_positions)
    np.testing.assert_allclose(r.joints()[:, lower], a.joints()[:, lower], atol=1e-12)
    np.testing.assert_array_equal(r.rotations[:, upper], b.rotations[:50, upper])
    # the arms move relative to a's pelvis, so their world positions are neither a's nor b's
    assert np.abs(r.joints()[:, J["Hand_L"]] - b.joints()[:50, J["Hand_L"]]).max() > 0.05
    r2 = A.recombine(b, a)
    assert r2.num_frames == 50
    np.testing.assert_allclose(r2.joints()[:, lower], b.joints()[:50, lower], atol=1e-12)


def test_recombine_mismatched_fps():
    with pytest.raises(ValueError, match="same fps"):
        A.recombine(random_motion(20, fps=20.0), random_motion(20, fps=30.0))


def test_recombined_motion_encodes_to_features():
    """The caller re-encodes tokens: the features of a recombined, mirrored, warped motion round-trip."""
    m = A.time_warp(A.mirror(A.recombine(random_motion(60, 1), random_motion(60, 2))), 1.3)
    feats = motion_to_features(m)
    assert feats.shape == (round(60 / 1.3), 257) and np.isfinite(feats).all()
    np.testing.assert_allclose(motion_to_features(features_to_motion(feats, FPS)), feats, atol=1e-6)


# ---------------------------------------------------------------------------------------------
# random_motion_augment
# ---------------------------------------------------------------------------------------------

def test_random_motion_augment_probabilities_and_records():
    m = random_motion(24, seed=8)
    pool = [random_motion(30, seed=9), random_motion(20, seed=10)]
    rng = np.random.default_rng(0)
    n = 1500
    hits = {"recombine": 0, "mirror": 0, "time_warp": 0, "smooth_warp": 0}
    speeds, kept_lower, partners = [], 0, set()
    for _ in range(n):
        out, info = A.random_motion_augment(m, rng, pool)
        base = m.num_frames
        if info["recombine"] is not None:
            hits["recombine"] += 1
            partners.add(info["recombine"]["partner"])
            kept_lower += info["recombine"]["kept"] == "lower"
            base = min(m.num_frames, pool[info["recombine"]["partner"]].num_frames)
        hits["mirror"] += info["mirror"]
        if info["time_warp"] is not None:
            hits["time_warp"] += 1
            speeds.append(info["time_warp"])
            base = round(base / info["time_warp"])
        if info["smooth_warp"] is not None:
            hits["smooth_warp"] += 1
            assert A.SMOOTH_WARP_STRENGTH[0] <= info["smooth_warp"] <= A.SMOOTH_WARP_STRENGTH[1]
        assert out.num_frames == base
        assert out is not m
    for key, p in (("recombine", A.RECOMBINE_PROB), ("mirror", A.MIRROR_PROB),
                   ("time_warp", A.TIME_WARP_PROB), ("smooth_warp", A.SMOOTH_WARP_PROB)):
        assert binomial_ok(hits[key], n, p), (key, hits[key])
    assert binomial_ok(kept_lower, hits["recombine"], A.RECOMBINE_LOWER_PROB)
    assert partners == {0, 1}
    ls = np.log(speeds)
    assert ls.min() >= np.log(0.5) and ls.max() <= np.log(2.0)
    # log-uniform: the log speed's mean is 0 and half the speeds are below 1
    assert abs(ls.mean()) < 4.5 * (np.log(4) / np.sqrt(12)) / np.sqrt(len(ls))
    assert binomial_ok(int((ls < 0).sum()), len(ls), 0.5)


def test_random_motion_augment_no_pool_never_recombines_and_is_deterministic():
    m = random_motion(24, seed=8)
    rng = np.random.default_rng(1)
    assert all(A.random_motion_augment(m, rng)[1]["recombine"] is None for _ in range(200))
    a, ia = A.random_motion_augment(m, np.random.default_rng(5))
    b, ib = A.random_motion_augment(m, np.random.default_rng(5))
    assert ia == ib and np.array_equal(a.rotations, b.rotations)


def test_random_motion_augment_pool_fps_mismatch():
    m = random_motion(24)
    pool = [random_motion(24, fps=30.0)]
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="same fps"):
        for _ in range(200):  # recombine is drawn with p = 0.2
            A.random_motion_augment(m, rng, pool)
    with pytest.raises(TypeError, match=r"pool\[0\]"):
        A.random_motion_augment(m, rng, [np.zeros(3)])


# ---------------------------------------------------------------------------------------------
# text dropout
# ---------------------------------------------------------------------------------------------

def test_text_for_cue_row_probabilities():
    caps = ["a person walks forward", "someone walking forward"]
    rng = np.random.default_rng(0)
    n = 4000
    out = [A.text_for_cue_row(caps, rng) for _ in range(n)]
    neutral = sum(o == A.NEUTRAL_PROMPT for o in out)
    empty = sum(o == "" for o in out)
    caption = sum(o in caps for o in out)
    assert A.NEUTRAL_PROMPT == "a person moves"
    assert neutral + empty + caption == n
    assert binomial_ok(neutral, n, A.TEXT_NEUTRAL_PROB)
    assert binomial_ok(empty, n, A.TEXT_EMPTY_PROB)
    assert binomial_ok(caption, n, A.TEXT_CAPTION_PROB)
    assert np.isclose(A.TEXT_CAPTION_PROB, 0.5)
    assert binomial_ok(sum(o == caps[1] for o in out), caption, 0.5)
    assert A.text_for_cue_row("a person runs", np.random.default_rng(3)) in ("a person runs", "", A.NEUTRAL_PROMPT)


def test_text_for_cue_row_bad_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="non-empty"):
        A.text_for_cue_row([], rng)
    with pytest.raises(TypeError, match="str"):
        A.text_for_cue_row(["ok", 3], rng)
    with pytest.raises(TypeError, match="Generator"):
        A.text_for_cue_row("ok", 7)
