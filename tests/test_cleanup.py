"""The clean-up filter (anyact_runtime.generation.cleanup): known answers on constructed motions
(a still pose and a linear drift pass unchanged, white-noise wobble loses most of its jerk, a
planted foot stays where it was), invariants (bone lengths), bad inputs, and generate(cleanup=)."""
import numpy as np
import pytest

from anyact_runtime.errors import AnyActError
from anyact_runtime.generation.cleanup import SMOOTH_SIGMA, clean_motion, planted_runs, smooth_motion
from anyact_runtime.geometry.metrics import jitter
from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.motion import Motion
from anyact_runtime.motion.rotations import axis_rotation

J = sk.JOINT_INDEX
F = 60
FPS = 20.0


def _standing(rot: np.ndarray, drift: np.ndarray | None = None) -> Motion:
    """``rot`` local rotations; the root lifted so that the lowest foot joint sits 4 cm up, plus ``drift`` (F, 3)."""
    m = Motion(rot, np.zeros((len(rot), 3)), FPS)
    lift = -m.joints()[:, list(sk.FOOT_JOINTS), 1].min() + 0.04
    root = np.tile([0.0, lift, 0.0], (len(rot), 1)) + (0 if drift is None else drift)
    return Motion(rot, root, FPS)


def _identity(n: int = F) -> np.ndarray:
    return np.tile(np.eye(3), (n, sk.NUM_JOINTS, 1, 1))


def _bones(m: Motion) -> np.ndarray:
    p = m.joints()
    return np.stack([np.linalg.norm(p[:, k] - p[:, sk.PARENTS[k]], axis=-1) for k in range(1, sk.NUM_JOINTS)], 1)


def test_still_pose_and_linear_drift_are_unchanged():
    drift = np.zeros((F, 3))
    drift[:, 0] = np.linspace(0.0, 0.6, F)  # 0.2 m/s sideways: a steady drift, followed to the ends
    m = _standing(_identity(), drift)
    out, rep = clean_motion(m)
    np.testing.assert_allclose(out.rotations, m.rotations, atol=1e-12)
    np.testing.assert_allclose(out.root_positions, m.root_positions, atol=1e-12)
    assert rep["smooth"] == SMOOTH_SIGMA and rep["jitter_after"] == pytest.approx(0.0, abs=1e-9)


def test_wobble_loses_most_of_its_jerk_and_bones_are_kept():
    rng = np.random.default_rng(0)
    rot = _identity()
    slow = np.sin(np.linspace(0, 2 * np.pi, F))  # one slow arm swing ...
    for j in ("UpperArm_L", "UpperArm_R", "LowerArm_L", "Spine", "Neck"):
        rot[:, J[j]] = axis_rotation("Z", 0.6 * slow + rng.normal(0, 0.05, F))  # ... with frame-to-frame wobble
    m = _standing(rot)
    out, rep = clean_motion(m)
    assert rep["jitter_before"] == pytest.approx(jitter(m.joints(), FPS))
    assert rep["jitter_after"] == pytest.approx(jitter(out.joints(), FPS))
    assert rep["jitter_after"] < 0.5 * rep["jitter_before"]
    np.testing.assert_allclose(_bones(out), _bones(m), atol=1e-9)
    # the slow swing survives: the left hand's path moves by far less than the swing's size
    hand = out.joints()[:, J["Hand_L"]]
    assert np.abs(hand - m.joints()[:, J["Hand_L"]]).max() < 0.1 < np.ptp(hand[:, 1])


def test_planted_foot_keeps_its_unfiltered_placement():
    rng = np.random.default_rng(1)
    rot = _identity()
    # the left leg wobbles a little on the floor (planted: slow and low), the upper body a lot
    for j in ("UpperLeg_L", "LowerLeg_L"):
        rot[:, J[j]] = axis_rotation("Y", rng.normal(0, 0.01, F))
    for j in ("Spine", "UpperArm_L"):
        rot[:, J[j]] = axis_rotation("Z", rng.normal(0, 0.05, F))
    m = _standing(rot)
    planted = planted_runs(m.joints())
    assert planted[:, 0].mean() > 0.9  # the left foot is on the floor nearly throughout
    held = clean_motion(m)[0].joints()
    free = clean_motion(m, foot_hold=False)[0].joints()
    src = m.joints()
    for k in ("Foot_L", "Toes_L"):
        np.testing.assert_allclose(held[planted[:, 0], J[k]], src[planted[:, 0], J[k]], atol=1e-6)
    # without the hold, the filter moves the planted foot
    assert np.abs(free[planted[:, 0], J["Foot_L"]] - src[planted[:, 0], J["Foot_L"]]).max() > 1e-3
    np.testing.assert_allclose(_bones(clean_motion(m)[0]), _bones(m), atol=1e-9)


def test_zero_sigma_is_the_identity_and_smooth_motion_alone():
    rot = _identity()
    rot[:, J["Neck"]] = axis_rotation("Y", np.random.default_rng(2).normal(0, 0.1, F))
    m = _standing(rot)
    out, _ = clean_motion(m, 0.0)
    np.testing.assert_array_equal(out.rotations, m.rotations)
    np.testing.assert_array_equal(out.root_positions, m.root_positions)
    assert jitter(smooth_motion(m, 1.0).joints(), FPS) < jitter(m.joints(), FPS)


@pytest.mark.parametrize("bad", [-0.1, 5.5, float("nan"), True, "1"])
def test_bad_sigma_is_named(bad):
    with pytest.raises(AnyActError, match="cleanup smooth"):
        clean_motion(_standing(_identity()), bad)


def test_bad_inputs_are_named():
    with pytest.raises(AnyActError, match="needs a Motion"):
        clean_motion(np.zeros((F, 22, 3)))
    with pytest.raises(AnyActError, match="foot_hold"):
        clean_motion(_standing(_identity()), 0.75, foot_hold="yes")


def test_generate_applies_it_by_default_and_cleanup_zero_turns_it_off():
    from anyact_runtime.generation.generator import generate
    info: dict = {}
    on = generate("a person walks forward", seconds=2.0, seed=3, info=info)
    off = generate("a person walks forward", seconds=2.0, seed=3, cleanup=0)
    rep = info["cleanup"]
    assert rep["smooth"] == SMOOTH_SIGMA
    assert rep["jitter_after"] < rep["jitter_before"]
    assert rep["jitter_before"] == pytest.approx(jitter(off.joints(), off.fps))
    assert rep["jitter_after"] == pytest.approx(jitter(on.joints(), on.fps))
    with pytest.raises(AnyActError, match="cleanup smooth"):
        generate("a person walks forward", seconds=2.0, cleanup=9)
