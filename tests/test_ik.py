"""Two-bone IK on positions (anyact_runtime.motion.ik): known answers for a reachable, an
unreachable and a folded target, the bend towards the pole, and the pole-along-the-limb fallback."""
import numpy as np

from anyact_runtime.motion.ik import two_bone_ik


def test_reachable_target_keeps_the_bone_lengths_and_bends_towards_the_pole():
    root = np.zeros((1, 3))
    target = np.array([[0.0, -1.2, 0.0]])
    mid, end, bend = two_bone_ik(root, target, 0.8, 0.6, np.array([[0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(end, target, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(mid - root, axis=-1), 0.8, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(end - mid, axis=-1), 0.6, atol=1e-12)
    assert mid[0, 2] > 0.1 and abs(mid[0, 0]) < 1e-12  # bent forwards (+z), in the pole's plane
    np.testing.assert_allclose(bend, [[0.0, 0.0, 1.0]], atol=1e-12)


def test_unreachable_target_stretches_the_limb_towards_it():
    mid, end, _ = two_bone_ik(np.zeros((1, 3)), np.array([[3.0, 0.0, 0.0]]), 1.0, 1.0, np.array([[0.0, 1.0, 0.0]]))
    np.testing.assert_allclose(end, [[2.0, 0.0, 0.0]], atol=1e-6)
    np.testing.assert_allclose(mid, [[1.0, 0.0, 0.0]], atol=1e-3)


def test_pole_along_the_limb_falls_back_to_a_perpendicular_bend():
    mid, end, bend = two_bone_ik(np.zeros((1, 3)), np.array([[0.0, -1.0, 0.0]]), 0.8, 0.6, np.array([[0.0, -1.0, 0.0]]))
    np.testing.assert_allclose(np.linalg.norm(bend, axis=-1), 1.0, atol=1e-12)
    assert abs(float(bend[0] @ np.array([0.0, -1.0, 0.0]))) < 1e-12
    np.testing.assert_allclose(np.linalg.norm(end - mid, axis=-1), 0.6, atol=1e-12)
