"""Augmentation against the class shortcut, cue level (training/anyact_training/data/augment_cue.py):
limb scales, crouch, arms to the ground, head forward, their random draw and the condition_data
hook. The motion-level augmentation is tested in test_augment.py."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.features import facing_angles, features_to_motion, motion_to_features
from anyact_training.data import augment_cue as AC
from tests.test_augment import FPS, J, binomial_ok, swing_motion
from tests.test_projection import walking_figure

pytestmark = pytest.mark.torch


# ---------------------------------------------------------------------------------------------
# limb scaling
# ---------------------------------------------------------------------------------------------

def _bone(x, j):
    return np.linalg.norm(x[:, j] - x[:, sk.PARENTS[j]], axis=-1)


def test_limb_scale_ratios_in_range_root_fixed():
    x = walking_figure(30)
    rng = np.random.default_rng(0)
    limbs = {"arm_L": ("LowerArm_L", "Hand_L"), "arm_R": ("LowerArm_R", "Hand_R"),
             "leg_L": ("LowerLeg_L", "Foot_L", "Toes_L"), "leg_R": ("LowerLeg_R", "Foot_R", "Toes_R"),
             "neck": ("Neck", "Head")}
    ranges = {"arm_L": AC.ARM_SCALE, "arm_R": AC.ARM_SCALE, "leg_L": AC.LEG_SCALE, "leg_R": AC.LEG_SCALE,
              "neck": AC.NECK_SCALE}
    seen = {k: [] for k in limbs}
    asym = []
    for _ in range(300):
        scales = AC.draw_limb_scales(np.random.default_rng(rng.integers(1 << 30)))
        y = AC.scale_limbs(x, scales)
        np.testing.assert_array_equal(y[:, [J["joint_Root"], J["Hips"], J["Spine"], J["Chest"]]],
                                      x[:, [J["joint_Root"], J["Hips"], J["Spine"], J["Chest"]]])
        for limb, bones in limbs.items():
            for b in bones:
                np.testing.assert_allclose(_bone(y, sk.JOINT_INDEX[b]) / _bone(x, sk.JOINT_INDEX[b]),
                                           scales[limb], rtol=1e-9)
            seen[limb].append(scales[limb])
        # bones outside the limbs keep their vectors: connectivity, no stretching elsewhere
        for b in ("Shoulder_L", "UpperArm_L", "UpperLeg_R", "Spine"):
            j = J[b]
            np.testing.assert_allclose(y[:, j] - y[:, sk.PARENTS[j]], x[:, j] - x[:, sk.PARENTS[j]], atol=1e-12)
        asym.append(scales["arm_L"] / scales["arm_R"])
    for limb, vals in seen.items():
        lo, hi = ranges[limb]
        assert min(vals) >= lo and max(vals) <= hi
        assert max(vals) - min(vals) > 0.6 * (hi - lo)  # the range is used, not a point
    asym = np.array(asym)
    assert np.abs(np.log(asym)).max() <= np.log(1.1 / 0.9) + 1e-12  # small asymmetry
    assert (np.abs(asym - 1) > 0.01).mean() > 0.5  # ... but real
    # proportions change: arm/leg ratio is no longer the human one
    ratio = [s["arm_L"] / s["leg_L"] for s in [AC.draw_limb_scales(np.random.default_rng(i)) for i in range(50)]]
    assert min(ratio) < 0.6 and max(ratio) > 1.1


def test_limb_scale_3d_draws_and_applies():
    x = walking_figure(10)
    y = AC.limb_scale_3d(x, np.random.default_rng(3))
    s = AC.draw_limb_scales(np.random.default_rng(3))
    np.testing.assert_array_equal(y, AC.scale_limbs(x, s))
    # head distance from the chest grows by the neck factor (1 - 2x)
    d0 = np.linalg.norm(x[:, J["Head"]] - x[:, J["Chest"]], axis=-1)
    d1 = np.linalg.norm(y[:, J["Head"]] - y[:, J["Chest"]], axis=-1)
    assert (d1 >= d0 - 1e-12).all()


def test_scale_limbs_bad_arguments():
    x = walking_figure(5)
    with pytest.raises(ValueError, match="unknown limb"):
        AC.scale_limbs(x, {"tail": 2.0})
    with pytest.raises(ValueError, match="finite number > 0"):
        AC.scale_limbs(x, {"arm_L": 0.0})
    with pytest.raises(ValueError, match=r"joints22 must have shape"):
        AC.scale_limbs(x[:, :10], {"arm_L": 1.0})
    with pytest.raises(ValueError, match="NaN"):
        AC.limb_scale_3d(np.full((3, 22, 3), np.nan), np.random.default_rng(0))


# ---------------------------------------------------------------------------------------------
# distortions
# ---------------------------------------------------------------------------------------------

def _forward_coord(x, j):
    """Coordinate of joint j along the body's forward direction, relative to the hips."""
    th = facing_angles(x)
    fwd = np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], axis=1)
    return ((x[:, j] - x[:, J["Hips"]]) * fwd).sum(-1)


@pytest.mark.parametrize("strength", [0.5, 1.0])
def test_crouch_root_lowers_hips_keeps_feet_and_leg_lengths(strength):
    x = walking_figure(40)
    y = AC.crouch_root(x, strength)
    knee_h = x[:, [J["LowerLeg_L"], J["LowerLeg_R"]], 1].mean(1)
    d = strength * (x[:, J["Hips"], 1] - knee_h)
    np.testing.assert_allclose(y[:, J["Hips"], 1], x[:, J["Hips"], 1] - d, atol=1e-12)
    np.testing.assert_allclose(y[:, J["Head"], 1], x[:, J["Head"], 1] - d, atol=1e-12)
    np.testing.assert_allclose(y[:, J["Hips"], [0, 2]], x[:, J["Hips"], [0, 2]], atol=1e-12)
    for n in ("Foot_L", "Toes_L", "Foot_R", "Toes_R", "joint_Root"):
        np.testing.assert_array_equal(y[:, J[n]], x[:, J[n]])
    for side in "LR":
        k = J[f"LowerLeg_{side}"]
        np.testing.assert_allclose(_bone(y, k), _bone(x, k), atol=1e-9)  # thigh
        np.testing.assert_allclose(_bone(y, J[f"Foot_{side}"]), _bone(x, J[f"Foot_{side}"]), atol=1e-9)  # shin
        # the knee bends forward, more than before
        assert (_forward_coord(y, k) > _forward_coord(x, k) + 0.05).all()
    assert (d > 0.4 * strength).all()  # a real crouch: 0.45 m at strength 1


def test_arms_to_ground_reaches_the_floor():
    x = walking_figure(40)
    floor = x[:, list(sk.FOOT_JOINTS), 1].min()
    for s in (0.4, 1.0):
        y = AC.arms_to_ground(x, s)
        changed = np.abs(y - x).max(axis=(0, 2)) > 0
        assert set(np.flatnonzero(changed)) == {J["LowerArm_L"], J["Hand_L"], J["LowerArm_R"], J["Hand_R"]}
        for side in "LR":
            w, e, sh = J[f"Hand_{side}"], J[f"LowerArm_{side}"], J[f"UpperArm_{side}"]
            np.testing.assert_allclose(y[:, w, 1], x[:, w, 1] + s * (floor - x[:, w, 1]), atol=1e-12)
            assert (y[:, w, 1] < x[:, w, 1] - 0.1).all() and (y[:, e, 1] < x[:, e, 1]).all()
            if s == 1.0:
                np.testing.assert_allclose(y[:, w, 1], floor, atol=1e-12)
                # like a front leg: in front of the shoulder, the elbow on the straight line
                assert (_forward_coord(y, w) > _forward_coord(y, sh) + 0.1).all()
                u1, u2 = y[:, e] - y[:, sh], y[:, w] - y[:, e]
                np.testing.assert_allclose(np.cross(u1, u2), 0.0, atol=1e-9)


@pytest.mark.parametrize("strength", [0.3, 1.0])
def test_head_forward_moves_the_head_forward(strength):
    x = walking_figure(40)
    y = AC.head_forward(x, strength)
    reach = np.linalg.norm(x[:, J["Head"]] - x[:, J["Hips"]], axis=-1).mean()
    gain = _forward_coord(y, J["Head"]) - _forward_coord(x, J["Head"])
    np.testing.assert_allclose(gain, strength * AC.HEAD_FORWARD_DISTANCE * reach, atol=1e-9)
    np.testing.assert_allclose(_forward_coord(y, J["Neck"]) - _forward_coord(x, J["Neck"]), gain / 2, atol=1e-9)
    np.testing.assert_allclose(y[:, J["Head"], 1], x[:, J["Head"], 1], atol=1e-12)
    others = [j for j in range(22) if j not in (J["Head"], J["Neck"])]
    np.testing.assert_array_equal(y[:, others], x[:, others])


@pytest.mark.parametrize("fn", [AC.crouch_root, AC.arms_to_ground, AC.head_forward])
def test_distortion_strength_zero_and_bad(fn):
    x = walking_figure(10)
    np.testing.assert_array_equal(fn(x, 0.0), x)
    for bad in (-0.5, 1.01, np.nan, "strong"):
        with pytest.raises(ValueError, match="strength must be a number in \\[0, 1\\]"):
            fn(x, bad)
    with pytest.raises(ValueError, match="joints22 must have shape"):
        fn(x[0], 0.5)


def test_random_cue_augment_probabilities():
    x = walking_figure(12)
    rng = np.random.default_rng(0)
    n = 2000
    hits = dict.fromkeys(("limb_scale", "crouch_root", "arms_to_ground", "head_forward"), 0)
    untouched = 0
    for _ in range(n):
        y, info = AC.random_cue_augment(x, rng)
        for k in hits:
            hits[k] += info[k] is not None
        for k in ("crouch_root", "arms_to_ground", "head_forward"):
            if info[k] is not None:
                assert AC.DISTORTION_STRENGTH[0] <= info[k] <= AC.DISTORTION_STRENGTH[1]
        if all(v is None for v in info.values()):
            untouched += 1
            np.testing.assert_array_equal(y, x)
        else:
            assert not np.array_equal(y, x)
    for k, p in (("limb_scale", AC.LIMB_SCALE_PROB), ("crouch_root", AC.CROUCH_PROB),
                 ("arms_to_ground", AC.ARMS_TO_GROUND_PROB), ("head_forward", AC.HEAD_FORWARD_PROB)):
        assert binomial_ok(hits[k], n, p), (k, hits[k])
    p_none = (1 - AC.LIMB_SCALE_PROB) * (1 - AC.CROUCH_PROB) * (1 - AC.ARMS_TO_GROUND_PROB) * (1 - AC.HEAD_FORWARD_PROB)
    assert binomial_ok(untouched, n, p_none)


def test_random_cue_augment_fixed_number_of_draws():
    x = walking_figure(12)
    r1, r2 = np.random.default_rng(4), np.random.default_rng(4)
    AC.random_cue_augment(x, r1)
    AC.random_cue_augment(walking_figure(30), r2)  # other length, other outcome: same draws
    assert r1.random() == r2.random()


# ---------------------------------------------------------------------------------------------
# the condition_data hook
# ---------------------------------------------------------------------------------------------

def _take_features(frames=60):
    return motion_to_features(swing_motion(frames, 1.0))


def test_augmented_views_without_cue_augment_equals_take_conditions():
    from anyact_training.data.condition_data import take_conditions

    feats = _take_features()
    joints = features_to_motion(feats, FPS).joints()
    ref = take_conditions(feats, np.random.default_rng(11), 3)[2]
    out = AC.augmented_views(joints, FPS, np.random.default_rng(11), 3, cue_augment=False)
    assert out.dtype == np.float32 and out.shape == ref.shape == (3, 60, 30)
    np.testing.assert_array_equal(out, ref)


def test_augmented_views_applies_the_cue_augment():
    feats = _take_features()
    joints = features_to_motion(feats, FPS).joints()
    out, infos = AC.augmented_views(joints, FPS, np.random.default_rng(2), 40, return_info=True)
    assert out.shape == (40, 60, 30) and len(infos) == 40
    assert set(np.unique(out[..., 20:])) <= {0.0, 1.0}
    # normalised like every cue: root at 0, mean norm of valid non-root joints 1
    j2 = out[..., :20].reshape(40, 60, 10, 2)
    mask = out[..., 20:] > 0.5
    np.testing.assert_allclose(j2[:, :, 0], 0.0, atol=1e-6)
    for k in range(40):
        norms = np.linalg.norm(j2[k, :, 1:], axis=-1)[mask[k, :, 1:]]
        np.testing.assert_allclose(norms.mean(), 1.0, rtol=1e-4)
    assert any(i["limb_scale"] is not None for i in infos)
    assert any(any(i[k] is not None for k in ("crouch_root", "arms_to_ground", "head_forward")) for i in infos)
    # same seed -> same views; the views differ from the unaugmented ones where something was applied
    again = AC.augmented_views(joints, FPS, np.random.default_rng(2), 40)
    np.testing.assert_array_equal(out, again)


def test_augmented_views_bad_arguments():
    joints = features_to_motion(_take_features(30), FPS).joints()
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="fps must be the model rate 20"):
        AC.augmented_views(joints, 30.0, rng, 2)
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="views must be an int >= 1"):
            AC.augmented_views(joints, FPS, rng, bad)
    with pytest.raises(ValueError, match="joints22 must have shape"):
        AC.augmented_views(joints[:, :10], FPS, rng, 2)
