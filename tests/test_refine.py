"""Cue-fit refinement (anyact_runtime.generation.refine): known answers on constructed motions, invariants
(bone lengths, root, planted feet, knee direction), the low-pass, bad inputs, and generate(refine=)."""
import numpy as np
import pytest

from anyact_runtime.cue.cue import Cue, normalize_cue_array
from anyact_runtime.errors import AnyActError
from anyact_runtime.generation.refine import refine_to_cue
from anyact_runtime.geometry.metrics import jd_min, jitter
from anyact_runtime.geometry.views import JD_VIEWS, orthographic_view_project
from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.motion import Motion
from anyact_runtime.motion.rotations import axis_rotation

J = sk.JOINT_INDEX
F = 40


def _motion(arm_angle: np.ndarray, knee: np.ndarray | float = 0.0) -> Motion:
    """T-pose standing on the floor; both upper arms turned by arm_angle (F,) radians about the
    forward axis (0: T-pose, +pi/2: arms down), knees flexed by `knee` radians."""
    rot = np.tile(np.eye(3), (F, sk.NUM_JOINTS, 1, 1))
    rot[:, J["UpperArm_L"]] = axis_rotation("Z", -np.asarray(arm_angle))
    rot[:, J["UpperArm_R"]] = axis_rotation("Z", np.asarray(arm_angle))
    knee = np.broadcast_to(np.asarray(knee, float), (F,))
    rot[:, J["LowerLeg_L"]] = axis_rotation("Y", knee)
    rot[:, J["LowerLeg_R"]] = axis_rotation("Y", -knee)
    m = Motion(rot, np.zeros((F, 3)), 20.0)
    lift = -m.joints()[:, list(sk.FOOT_JOINTS), 1].min() + 0.0425
    return Motion(rot, np.tile([0.0, lift, 0.0], (F, 1)), 20.0)


def _cue(m: Motion, view: int = 0):
    yaw, pitch = JD_VIEWS[view]
    uv = orthographic_view_project(m.joints()[:, list(sk.CUE_JOINT_INDICES)], float(yaw), float(pitch))
    return normalize_cue_array(uv.astype(np.float32), np.ones((m.num_frames, 10), bool))


def _bones(m: Motion) -> np.ndarray:
    p = m.joints()
    return np.stack([np.linalg.norm(p[:, k] - p[:, sk.PARENTS[k]], axis=-1) for k in range(1, sk.NUM_JOINTS)], 1)


def test_strength_zero_is_the_identity():
    m = _motion(np.full(F, 0.3))
    cj, cm = _cue(_motion(np.full(F, 1.2)))
    out, rep = refine_to_cue(m, cj, cm, 0.0)
    np.testing.assert_array_equal(out.rotations, m.rotations)
    np.testing.assert_array_equal(out.root_positions, m.root_positions)
    assert rep["jd_min_after"] == rep["jd_min_before"]


def test_arms_follow_the_cue_and_bones_root_and_feet_are_kept():
    target = _motion(np.linspace(0.2, 1.3, F))       # arms lowering over the clip
    start = _motion(np.full(F, -0.4))                 # arms raised above the T-pose throughout
    cj, cm = _cue(target, view=0)
    out, rep = refine_to_cue(start, cj, cm, 1.0)
    before = jd_min(start.joints(), cj, cm)[0]
    after = jd_min(out.joints(), cj, cm)[0]
    assert rep["jd_min_before"] == pytest.approx(before)
    assert rep["jd_min_after"] == pytest.approx(after)
    assert after < 0.35 * before, (before, after)
    # in the best view, the wrists (cue joints 3, 5) now lie on the cue's (a monocular cue fixes no depth)
    yaw, pitch = JD_VIEWS[rep["view_after"]]
    uv = orthographic_view_project(out.joints()[:, list(sk.CUE_JOINT_INDICES)], float(yaw), float(pitch))
    gen, _ = normalize_cue_array(uv.astype(np.float32), cm)
    assert np.linalg.norm(gen[:, [3, 5]] - cj[:, [3, 5]], axis=-1).mean() < 0.1
    np.testing.assert_allclose(_bones(out), _bones(start), atol=1e-9)   # bone lengths exactly
    np.testing.assert_array_equal(out.root_positions, start.root_positions)  # the root never moves
    feet = list(sk.FOOT_JOINTS)  # standing still: planted feet stay where they were
    assert np.abs(out.joints()[:, feet] - start.joints()[:, feet]).max() < 0.01


def test_own_cue_changes_little():
    m = _motion(np.linspace(0.0, 1.0, F))
    cj, cm = _cue(m, view=0)
    out, rep = refine_to_cue(m, cj, cm, 1.0)
    assert rep["jd_min_before"] < 1e-6
    assert rep["mean_shift_m"] < 0.005


def test_knees_never_bend_backwards():
    bent = _motion(np.full(F, 1.2), knee=0.0)
    bent_cue_src = _motion(np.full(F, 1.2), knee=0.9)  # a crouch seen from the side
    # lift the source's feet so that they are not planted: the refinement must move them
    side = int(np.argmin(np.abs(JD_VIEWS[:, 0] - np.pi / 2) + np.abs(JD_VIEWS[:, 1] - np.radians(5))))
    cj, cm = _cue(bent_cue_src, view=side)
    free = Motion(bent.rotations, bent.root_positions + np.linspace(0, 0.3, F)[:, None] * [0, 1, 0], 20.0)
    out, _ = refine_to_cue(free, cj, cm, 1.0)
    p = out.joints()
    for hip, knee, ankle in (("UpperLeg_L", "LowerLeg_L", "Foot_L"), ("UpperLeg_R", "LowerLeg_R", "Foot_R")):
        thigh = p[:, J[knee]] - p[:, J[hip]]
        shin = p[:, J[ankle]] - p[:, J[knee]]
        left = p[:, J["UpperLeg_L"]] - p[:, J["UpperLeg_R"]]
        bend = (np.cross(thigh, shin) * left).sum(-1)
        assert (bend > -1e-6).all(), hip


def test_refinement_adds_no_jitter_of_its_own():
    target = _motion(0.6 + 0.5 * np.sin(np.linspace(0, 4 * np.pi, F)))  # a 2-cycle flap
    start = _motion(np.full(F, 0.2))
    cj, cm = _cue(target, view=3)
    out, _ = refine_to_cue(start, cj, cm, 1.0)
    assert jitter(out.joints(), 20.0) < 1.5 * jitter(target.joints(), 20.0) + 1.0


def test_masked_joints_pull_nothing():
    target = _motion(np.full(F, 1.3))
    start = _motion(np.full(F, -0.4))
    cj, cm = _cue(target)
    cm = cm.copy()
    cm[:, [4, 5]] = False  # the right arm is missing from the cue
    out, rep = refine_to_cue(start, cj, cm, 1.0)
    r = [J["LowerArm_R"], J["Hand_R"]]
    assert np.abs(out.joints()[:, r] - start.joints()[:, r]).max() < 0.02  # only the spine moves it
    yaw, pitch = JD_VIEWS[rep["view_after"]]

    def wrist_error(m):
        uv = orthographic_view_project(m.joints()[:, list(sk.CUE_JOINT_INDICES)], float(yaw), float(pitch))
        gen, _ = normalize_cue_array(uv.astype(np.float32), cm)
        return np.linalg.norm(gen[:, 3] - cj[:, 3], axis=-1).mean()
    assert wrist_error(out) < 0.25 * wrist_error(start)  # the left wrist follows


@pytest.mark.parametrize("kw, msg", [
    ({"strength": 1.5}, "strength must be a number in \\[0, 1\\]"),
    ({"strength": float("nan")}, "strength"),
    ({"strength": True}, "strength"),
    ({"iterations": 0}, "iterations must be an integer in 1..5"),
    ({"smooth": -1.0}, "smooth must be a number of frames"),
])
def test_bad_arguments_are_named(kw, msg):
    m = _motion(np.zeros(F))
    cj, cm = _cue(m)
    with pytest.raises(AnyActError, match=msg):
        refine_to_cue(m, cj, cm, **kw)


def test_bad_cues_are_named():
    m = _motion(np.zeros(F))
    cj, cm = _cue(m)
    with pytest.raises(AnyActError, match="the cue must be \\(40, 10, 2\\)"):
        refine_to_cue(m, cj[:-1], cm[:-1])
    with pytest.raises(AnyActError, match="boolean mask"):
        refine_to_cue(m, cj, cm.astype(np.float32))
    with pytest.raises(AnyActError, match="nothing to fit"):
        refine_to_cue(m, cj, np.zeros_like(cm))
    bad = cj.copy()
    bad[3, 2] = np.nan
    with pytest.raises(AnyActError, match="non-finite"):
        refine_to_cue(m, bad, cm)
    with pytest.raises(AnyActError, match="needs a Motion"):
        refine_to_cue(m.joints(), cj, cm)


def test_generate_refine_needs_a_cue_and_reports():
    from anyact_runtime import generate
    with pytest.raises(AnyActError, match="refine=0.5 bends the motion towards a cue"):
        generate("a person waves", seconds=2.0, refine=0.5)
    with pytest.raises(AnyActError, match="refine must be a number in \\[0, 1\\]"):
        generate("a person waves", seconds=2.0, refine=2.0)
    src = _motion(0.6 + 0.5 * np.sin(np.linspace(0, 4 * np.pi, F)))
    cj, cm = _cue(src, view=3)
    cue = Cue(cj * 150.0 + np.array([320.0, 240.0], np.float32), cm, 20.0, (640, 480))  # in pixels
    info: dict = {}
    plain = generate("a person moves", cue=cue, seed=1, refine=0, cleanup=0)  # the learned result alone
    refined = generate("a person moves", cue=cue, seed=1, refine=1.0, info=info, cleanup=0)
    before = jd_min(plain.joints(), cj[:plain.num_frames], cm[:plain.num_frames])[0]
    assert info["refine"]["jd_min_before"] == pytest.approx(before)
    assert info["refine"]["jd_min_after"] < info["refine"]["jd_min_before"]
    assert refined.num_frames == plain.num_frames
    default: dict = {}  # a cue without refine= gets DEFAULT_REFINE (1.0); text alone gets none
    np.testing.assert_array_equal(generate("a person moves", cue=cue, seed=1, info=default, cleanup=0).joints(),
                                  refined.joints())
    assert default["refine"] == info["refine"]
    text_only: dict = {}
    generate("a person moves", seconds=2.0, seed=1, info=text_only)
    assert "refine" not in text_only
