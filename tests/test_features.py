"""Features: exact decoding (BVH -> features -> BVH within 1 mm on every test take), layout."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_runtime.motion import features as F
from anyact_runtime.motion.motion import Motion

pytestmark = pytest.mark.data


def test_round_trip_every_test_take(test_take_paths, tmp_path):
    """Every test-split take: source BVH -> canonical 20 fps -> float32 features -> BVH file ->
    reload: every joint's world position within 1 mm."""
    assert len(test_take_paths) > 200
    worst = 0.0
    for i, path in enumerate(test_take_paths):
        m = Motion.load_bvh(path).resample(F.FPS)
        feats = F.motion_to_features(m).astype(np.float32)
        back = F.features_to_motion(feats, F.FPS, start=F.motion_start(m))
        if i % 20 == 0:  # also through the BVH writer and reader
            out = tmp_path / "rt.bvh"
            back.save_bvh(out)
            back = Motion.load_bvh(out)
        worst = max(worst, float(np.abs(back.joints() - m.joints()).max()))
    assert worst < 1e-3, f"worst joint error {worst * 1000:.3f} mm"


def test_layout_and_canonical_start(raw_takes):
    m = Motion.load_bvh(raw_takes["dataset-2_walk_normal_001.bvh"]).resample(F.FPS)
    feats = F.motion_to_features(m)
    assert feats.shape == (m.num_frames, F.FEATURE_DIM)
    # a forward walk: positive forward (z in the facing frame) speed, about 1 m/s
    speed = feats[:, F.SL_VEL][:, 1].mean() * F.FPS
    assert 0.5 < speed < 2.0
    # contacts alternate while walking
    c = feats[:, F.SL_CONTACT]
    assert 0.2 < c.mean() < 0.8
    # default decoding starts at the origin facing +z
    j = F.features_to_motion(feats).joints()
    assert np.abs(j[0, F.HIPS, [0, 2]]).max() < 1e-9
    assert abs(F.facing_angles(j[:1])[0]) < 1e-9


def test_resample_keeps_endpoints_and_rate(raw_takes):
    m = Motion.load_bvh(raw_takes["dataset-2_run_active_012.bvh"])
    r = m.resample(20.0)
    assert r.fps == 20.0
    assert r.num_frames == int(np.floor((m.num_frames - 1) / m.fps * 20 + 1e-6)) + 1
    assert np.abs(r.joints()[0] - m.joints()[0]).max() < 1e-9
    # frame 2 at 20 fps is source frame 3 at 30 fps exactly
    assert np.abs(r.joints()[2] - m.joints()[3]).max() < 1e-9
