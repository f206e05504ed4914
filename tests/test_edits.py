"""Motion edits: known answers (2x jump doubles the apex, 0 spread changes nothing, a straight
path gives a straight root track) and bad arguments."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_runtime.errors import AnyActError
from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.edits import follow_path, scale_jump, spread_arms
from anyact_runtime.motion.features import facing_angles
from anyact_runtime.motion.motion import Motion


@pytest.fixture(scope="module")
def walk(raw_takes):
    return Motion.load_bvh(raw_takes["dataset-2_walk_normal_001.bvh"]).resample(20.0)


@pytest.fixture(scope="module")
def jump(walk):
    """A standing pose lifted by a parabola of 0.3 m apex in the middle 20 of 60 frames."""
    f = 60
    rot = np.repeat(walk.rotations[:1], f, axis=0)
    root = np.repeat(walk.root_positions[:1], f, axis=0)
    t = np.arange(20) / 19.0
    root[20:40, 1] += 0.3 * (1 - (2 * t - 1) ** 2)
    return Motion(rot, root, 20.0)


def test_jump_scaling_known_answer(jump):
    base = jump.root_positions[0, 1]
    apex = jump.root_positions[:, 1].max() - base
    assert scale_jump(jump, 2.0).root_positions[:, 1].max() - base == pytest.approx(2 * apex, abs=1e-9)
    assert scale_jump(jump, 0.0).root_positions[:, 1].max() == pytest.approx(base, abs=1e-9)
    same = scale_jump(jump, 1.0)
    assert np.array_equal(same.root_positions, jump.root_positions) and np.array_equal(same.rotations, jump.rotations)
    assert np.array_equal(scale_jump(jump, 2.0).rotations, jump.rotations)  # only the root moves


@pytest.mark.data
def test_arm_spread(walk):
    assert np.allclose(spread_arms(walk, 0.0).joints(), walk.joints(), atol=1e-12)
    j0, j1 = walk.joints(), spread_arms(walk, 30.0).joints()
    chest = sk.JOINT_INDEX["Chest"]
    for hand in ("Hand_L", "Hand_R"):  # both hands lift sideways, away from the chest
        k = sk.JOINT_INDEX[hand]
        assert (j1[:, k, 1] > j0[:, k, 1]).mean() > 0.95
        d1, d0 = (np.linalg.norm(j[:, k] - j[:, chest], axis=1) for j in (j1, j0))
        assert (d1 >= d0 - 1e-9).mean() > 0.95
    untouched = [k for k in range(sk.NUM_JOINTS) if k not in (7, 8, 9, 11, 12, 13)]
    assert np.allclose(j1[:, untouched], j0[:, untouched], atol=1e-9)


@pytest.mark.data
def test_straight_path_gives_straight_track(walk):
    out = follow_path(walk, [[0.0, 0.0], [40.0, 0.0]])  # straight along +x, longer than the walk
    hips = out.joints()[:, sk.JOINT_INDEX["Hips"]]
    assert np.abs(hips[:, 2]).max() < 1e-9                        # on the line
    assert np.all(np.diff(hips[:, 0]) >= -1e-12)                    # forward only
    orig = walk.joints()[:, sk.JOINT_INDEX["Hips"]]
    travelled = np.linalg.norm(np.diff(orig[:, [0, 2]], axis=0), axis=1).sum()
    assert hips[-1, 0] - hips[0, 0] == pytest.approx(travelled, rel=1e-6)
    yaw = facing_angles(out.joints())
    assert np.abs(np.angle(np.exp(1j * (yaw - np.pi / 2)))).mean() < np.deg2rad(15)  # faces +x on average


@pytest.mark.data
def test_bad_edit_arguments(walk):
    for bad in (float("nan"), -1.0, "2", True):
        with pytest.raises(AnyActError, match="jump height"):
            scale_jump(walk, bad)
    with pytest.raises(AnyActError, match="arm spread"):
        spread_arms(walk, 400.0)
    with pytest.raises(AnyActError, match="waypoints"):
        follow_path(walk, [[0.0, 0.0]])
    with pytest.raises(AnyActError, match="repeat"):
        follow_path(walk, [[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
