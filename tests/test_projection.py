"""Pinhole cameras, random cameras, 2D augmentation and JD-Min views (runtime/anyact_runtime/geometry/projection.py)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from anyact_runtime.cue.cue import Cue, CueError
from anyact_runtime.geometry.camera import DEFAULT_SIZE, Camera, in_image, look_at_camera, project
from anyact_runtime.geometry.projection import AugmentParams, CameraParams, augment_cue_2d, project_cue, random_camera
from anyact_runtime.geometry.views import fixed_views, orthographic_view_project, view_rotation
from anyact_runtime.motion import skeleton as sk

FPS = 20.0

# A standing figure, metres, y up, facing +z, left = +x (arms slightly forward and down so no
# 2D segment is degenerate from common views).
_REST = {
    "joint_Root": (0, 0, 0), "Hips": (0, 0.91, 0), "Spine": (0, 1.07, 0), "Chest": (0, 1.16, 0),
    "Neck": (0, 1.32, 0), "Head": (0, 1.42, 0.02),
    "Shoulder_L": (0.05, 1.30, 0), "UpperArm_L": (0.18, 1.30, 0), "LowerArm_L": (0.38, 1.18, 0.08),
    "Hand_L": (0.55, 1.02, 0.17),
    "Shoulder_R": (-0.05, 1.30, 0), "UpperArm_R": (-0.18, 1.30, 0), "LowerArm_R": (-0.38, 1.18, 0.08),
    "Hand_R": (-0.55, 1.02, 0.17),
    "UpperLeg_L": (0.065, 0.85, 0), "LowerLeg_L": (0.08, 0.46, 0.03), "Foot_L": (0.08, 0.07, 0),
    "Toes_L": (0.08, 0.0, 0.12),
    "UpperLeg_R": (-0.065, 0.85, 0), "LowerLeg_R": (-0.08, 0.46, 0.03), "Foot_R": (-0.08, 0.07, 0),
    "Toes_R": (-0.08, 0.0, 0.12),
}
REST = np.array([_REST[n] for n in sk.JOINT_NAMES], dtype=np.float64)


def walking_figure(frames: int, speed: float = 1.2, turn_rate: float = 0.3, fps: float = FPS) -> np.ndarray:
    """(F, 22, 3): the rest figure walking on a curve (heading turns at ``turn_rate`` rad/s),
    with arm swing and hip bob."""
    t = np.arange(frames) / fps
    heading = turn_rate * t
    c, s = np.cos(heading), np.sin(heading)
    rot = np.zeros((frames, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 2] = c, s, 1, -s, c
    body = np.broadcast_to(REST, (frames, 22, 3)).copy()
    swing = 0.15 * np.sin(2 * np.pi * 1.0 * t)
    for name, sign in (("LowerArm_L", 1), ("Hand_L", 2), ("LowerArm_R", -1), ("Hand_R", -2)):
        body[:, sk.JOINT_INDEX[name], 2] += sign * swing
    body[:, :, 1] += 0.02 * np.sin(4 * np.pi * t)[:, None]
    vel = speed * np.stack([s, np.zeros_like(s), c], axis=1)
    path = np.cumsum(vel, axis=0) / fps
    return np.einsum("fij,fkj->fki", rot, body) + path[:, None, :]


def standing_figure(frames: int) -> np.ndarray:
    return np.broadcast_to(REST + np.array([1.0, 0.0, -2.0]), (frames, 22, 3)).copy()


def rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (radians) of the relative rotation between (..., 3, 3) rotations, numerically robust."""
    return 2.0 * np.arcsin(np.clip(np.linalg.norm(a - b, axis=(-2, -1)) / (2.0 * np.sqrt(2.0)), 0, 1))


def hand_projection(points: np.ndarray, cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Independent pinhole projection: explicit per-component formulas."""
    R, t, f = cam.R, cam.t, cam.focal
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    xc = R[:, 0, 0, None] * x + R[:, 0, 1, None] * y + R[:, 0, 2, None] * z + t[:, 0, None]
    yc = R[:, 1, 0, None] * x + R[:, 1, 1, None] * y + R[:, 1, 2, None] * z + t[:, 1, None]
    zc = R[:, 2, 0, None] * x + R[:, 2, 1, None] * y + R[:, 2, 2, None] * z + t[:, 2, None]
    w, h = cam.size
    return np.stack([w / 2 + f * xc / zc, h / 2 + f * yc / zc], axis=-1), zc


def ks_uniform(samples: np.ndarray, lo: float, hi: float) -> float:
    u = np.sort((np.asarray(samples) - lo) / (hi - lo))
    n = u.size
    i = np.arange(1, n + 1)
    return float(max(np.max(i / n - u), np.max(u - (i - 1) / n)))


# ---------------------------------------------------------------------------------------------
# Pinhole
# ---------------------------------------------------------------------------------------------

def test_pinhole_known_points():
    f, (w, h) = 500.0, (640, 480)
    cam = look_at_camera(np.zeros(3), np.array([0.0, 0.0, -1.0]), 0.0, f, (w, h))  # looks along world -z
    d, x, y = 4.0, 0.3, 0.5
    pts = np.array([[[0, 0, -d], [x, 0, -d], [0, y, -d], [x, -y, -2 * d], [0, 0, 1.0], [0, 0, 0]]])
    uv, depth = project(pts, cam)
    np.testing.assert_allclose(uv[0, 0], [w / 2, h / 2])                  # straight ahead: centre
    np.testing.assert_allclose(uv[0, 1], [w / 2 + f * x / d, h / 2])      # world +x -> image right
    np.testing.assert_allclose(uv[0, 2], [w / 2, h / 2 - f * y / d])      # world up -> image up (y down)
    np.testing.assert_allclose(uv[0, 3], [w / 2 + f * x / (2 * d), h / 2 + f * y / (2 * d)])
    np.testing.assert_allclose(depth[0, :4], [d, d, d, 2 * d])
    assert np.isnan(uv[0, 4]).all() and depth[0, 4] < 0                   # behind: flagged
    assert np.isnan(uv[0, 5]).all()                                         # at the eye: flagged
    assert in_image(uv, (w, h)).tolist() == [[True, True, True, True, False, False]]


def test_look_at_camera_geometry_and_roll():
    rng = np.random.default_rng(0)
    eye = rng.normal(size=(5, 3)) * 3
    target = rng.normal(size=(5, 3))
    cam = look_at_camera(eye, target, rng.uniform(-0.3, 0.3, 5), 600.0)
    assert cam.size == DEFAULT_SIZE
    np.testing.assert_allclose(cam.R @ np.swapaxes(cam.R, 1, 2), np.broadcast_to(np.eye(3), (5, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(cam.R), 1.0)
    np.testing.assert_allclose(cam.centers, eye, atol=1e-12)
    uv, _ = project(target[:, None], cam)
    np.testing.assert_allclose(uv[:, 0], np.broadcast_to([320, 240], (5, 2)), atol=1e-9)
    # roll: positive roll turns the scene clockwise on screen (y down): a point to the right
    # moves down.
    base = look_at_camera(np.zeros(3), np.array([0, 0, -1.0]), 0.0, 500.0)
    rolled = look_at_camera(np.zeros(3), np.array([0, 0, -1.0]), np.deg2rad(30), 500.0)
    p = np.array([[[1.0, 0.0, -5.0]]])
    d0 = project(p, base)[0][0, 0] - 320
    d1 = project(p, rolled)[0][0, 0] - np.array([320, 240])
    np.testing.assert_allclose(d1, [d0[0] * np.cos(np.deg2rad(30)), d0[0] * np.sin(np.deg2rad(30))], atol=1e-9)


def test_project_cue_without_augmentation_is_the_pinhole_projection():
    joints = walking_figure(60)
    cue, cam = project_cue(joints, FPS, np.random.default_rng(3), augment=AugmentParams.none(), return_camera=True)
    assert isinstance(cue, Cue) and cue.fps == FPS and cue.size == cam.size == DEFAULT_SIZE
    assert cam.num_frames == 60
    uv, zc = hand_projection(joints[:, list(sk.CUE_JOINT_INDICES)], cam)
    assert (zc > 0).all()
    assert cue.mask.all()  # framing keeps the whole figure in view
    np.testing.assert_allclose(cue.joints, uv, rtol=0, atol=1e-3)  # float32 pixels
    np.testing.assert_array_equal(cue.joints, project(joints[:, list(sk.CUE_JOINT_INDICES)], cam)[0].astype(np.float32))


def test_project_cue_masks_points_outside_the_image():
    params = CameraParams.static(distance=(0.5, 0.5), fov_deg=(30, 30), max_fill=20.0)
    joints = walking_figure(40)
    cue, cam = project_cue(joints, FPS, np.random.default_rng(1), params, AugmentParams.none(), return_camera=True)
    uv, zc = hand_projection(joints[:, list(sk.CUE_JOINT_INDICES)], cam)
    w, h = cam.size
    inside = (zc > 1e-6) & (uv[..., 0] >= 0) & (uv[..., 0] <= w) & (uv[..., 1] >= 0) & (uv[..., 1] <= h)
    assert 0.05 < (~inside).mean() < 0.95
    np.testing.assert_array_equal(cue.mask, inside)
    assert np.all(cue.joints[~cue.mask] == 0)


def test_project_cue_deterministic_and_seed_dependent():
    joints = walking_figure(50)
    a, ca = project_cue(joints, FPS, np.random.default_rng(11), return_camera=True)
    b, cb = project_cue(joints, FPS, np.random.default_rng(11), return_camera=True)
    c = project_cue(joints, FPS, np.random.default_rng(12))
    np.testing.assert_array_equal(a.joints, b.joints)
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_array_equal(ca.R, cb.R)
    assert not np.array_equal(a.joints, c.joints)


def test_project_cue_round_trips_through_a_file(tmp_path):
    cue = project_cue(walking_figure(30, fps=30.0), 30.0, np.random.default_rng(0))
    back = Cue.load(cue.save(tmp_path / "c.npz"))
    np.testing.assert_array_equal(back.joints, cue.joints)
    assert back.fps == 30.0


def test_project_cue_input_errors():
    with pytest.raises(ValueError, match="22"):
        project_cue(np.zeros((5, 10, 3)), FPS, np.random.default_rng(0))
    bad = walking_figure(5)
    bad[2, 3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        project_cue(bad, FPS, np.random.default_rng(0))
    everything_dropped = AugmentParams(joint_dropout=1.0, root_dropout=1.0)
    with pytest.raises(CueError, match="all joints are masked"):
        project_cue(walking_figure(5), FPS, np.random.default_rng(0), augment=everything_dropped)


# ---------------------------------------------------------------------------------------------
# Random cameras
# ---------------------------------------------------------------------------------------------

def test_camera_yaw_covers_full_circle_and_pitch_range():
    target = np.zeros((2, 3)) + [0.0, 0.9, 0.0]
    params = CameraParams()
    yaws, pitches, dists = [], [], []
    for seed in range(600):
        cam = random_camera(np.random.default_rng(seed), target, params)
        d = cam.centers[0] - target[0]
        yaws.append(np.arctan2(d[0], d[2]))
        pitches.append(np.arcsin(d[1] / np.linalg.norm(d)))
        dists.append(np.linalg.norm(d))
        np.testing.assert_allclose(project(target[:1, None], cam)[0][0, 0], [320, 240], atol=1e-6)
    yaws, pitches = np.array(yaws), np.rad2deg(pitches)
    counts = np.histogram(yaws, bins=12, range=(-np.pi, np.pi))[0]
    assert counts.min() >= 30 and counts.max() <= 70, counts          # expected 50 each
    assert ks_uniform(yaws, -np.pi, np.pi) < 0.07
    drift = params.drift_pitch_deg[1]
    assert pitches.min() >= params.pitch_deg[0] - drift - 1e-9 and pitches.max() <= params.pitch_deg[1] + drift + 1e-9
    assert pitches.min() < 0 < 30 < pitches.max()
    lo, hi = params.distance
    assert min(dists) >= lo * (1 - params.drift_distance[1]) - 1e-9


def test_camera_keeps_the_subject_in_frame():
    joints = walking_figure(200, speed=1.5, turn_rate=0.4)
    visible = []
    for seed in range(30):
        cue = project_cue(joints, FPS, np.random.default_rng(seed), augment=AugmentParams.none())
        visible.append(cue.mask.mean())
    assert min(visible) == 1.0
    # a static tripod over a long walk is forced to follow just enough
    cam = random_camera(np.random.default_rng(0), joints[:, 1], CameraParams.static(follow=(0.0, 0.0)),
                        subject_radius=1.0)
    assert 0.0 < cam.meta["follow"] <= 1.0
    uv, _ = project(joints[:, list(sk.CUE_JOINT_INDICES)], cam)
    assert in_image(uv, cam.size).all()


def test_static_and_follow_cameras():
    standing = standing_figure(100)[:, 1]
    cam = random_camera(np.random.default_rng(4), standing, CameraParams.static(follow=(0.0, 0.0)))
    assert cam.meta["follow"] == 0.0
    np.testing.assert_allclose(cam.R, np.broadcast_to(cam.R[0], cam.R.shape), atol=1e-12)
    np.testing.assert_allclose(cam.centers, np.broadcast_to(cam.centers[0], (100, 3)), atol=1e-9)
    # a pure tracking camera keeps the (unsmoothed) root at the image centre
    root = walking_figure(100)[:, 1]
    track = CameraParams.static(follow=(1.0, 1.0), follow_smoothing_s=0.0)
    cam = random_camera(np.random.default_rng(4), root, track)
    np.testing.assert_allclose(project(root[:, None], cam)[0][:, 0], np.broadcast_to([320, 240], (100, 2)), atol=1e-6)
    assert np.linalg.norm(cam.centers[-1] - cam.centers[0]) > 3.0  # it moved with the subject


def test_camera_path_moves_slowly_but_is_not_static():
    frames = 1200  # 60 s at 20 fps
    params = CameraParams()
    root = walking_figure(frames, speed=1.0)[:, 1]
    bound = params.max_angular_speed() / FPS
    assert bound < np.deg2rad(0.5)
    root_speed = np.linalg.norm(np.diff(root, axis=0), axis=1).max()
    for seed in range(10):
        cam = random_camera(np.random.default_rng(seed), root, params, fps=FPS)
        step = rotation_angle(cam.R[1:], cam.R[:-1])
        assert step.max() <= bound + 1e-9
        assert rotation_angle(cam.R, cam.R[0]).max() > np.deg2rad(2.0)  # drifts over the minute
        # eye speed: subject speed + distance drift + orbit speed
        dmax = cam.meta["distance"] * (1 + params.drift_distance[1])
        eye_bound = root_speed + dmax * (2 * np.pi * params.drift_freq_hz[1] * params.drift_distance[1] / FPS + bound)
        assert np.linalg.norm(np.diff(cam.centers, axis=0), axis=1).max() <= eye_bound + 1e-9
    # without drift and with a still subject the camera does not move at all
    still = np.broadcast_to([0.0, 0.9, 0.0], (frames, 3))
    cam = random_camera(np.random.default_rng(0), still, CameraParams.static())
    assert rotation_angle(cam.R, cam.R[0]).max() < 1e-9


def test_camera_params_validation():
    with pytest.raises(ValueError, match="pitch_deg"):
        CameraParams(pitch_deg=(0, 95))
    with pytest.raises(ValueError, match="distance"):
        CameraParams(distance=(5, 2))
    with pytest.raises(ValueError, match="joint_dropout"):
        AugmentParams(joint_dropout=1.5)


# ---------------------------------------------------------------------------------------------
# Augmentation statistics
# ---------------------------------------------------------------------------------------------

def _pair(joints, fps, seed, augment, camera_params=CameraParams()):
    """(augmented cue, unaugmented cue) through the same camera (same seed)."""
    aug = project_cue(joints, fps, np.random.default_rng(seed), camera_params, augment)
    ref = project_cue(joints, fps, np.random.default_rng(seed), camera_params, AugmentParams.none())
    return aug, ref


def test_none_is_identity_and_defaults_change_the_cue():
    joints = walking_figure(40)
    aug, ref = _pair(joints, FPS, 0, AugmentParams.none())
    np.testing.assert_array_equal(aug.joints, ref.joints)
    aug, ref = _pair(joints, FPS, 0, AugmentParams())
    both = aug.mask & ref.mask
    assert np.abs(aug.joints[both] - ref.joints[both]).max() > 1.0


def test_jitter_std_matches_sigma_relative_to_body_scale():
    sigma = 0.05
    joints = walking_figure(2000)
    aug, ref = _pair(joints, FPS, 5, _only(jitter_sigma=sigma))
    assert ref.mask.all() and aug.mask.all()
    scale = np.linalg.norm(ref.joints[:, 1:].astype(np.float64) - ref.joints[:, :1], axis=-1).mean()
    noise = (aug.joints.astype(np.float64) - ref.joints) / scale
    assert abs(noise.std() / sigma - 1) < 0.05
    assert abs(noise.mean()) < 0.05 * sigma
    # i.i.d.: x and y, and consecutive frames, are uncorrelated
    assert abs(np.corrcoef(noise[..., 0].ravel(), noise[..., 1].ravel())[0, 1]) < 0.03
    assert abs(np.corrcoef(noise[1:].ravel(), noise[:-1].ravel())[0, 1]) < 0.03


def test_jitter_is_relative_to_the_body_size_in_the_image():
    joints = standing_figure(500)
    stds = []
    for distance in (3.0, 9.0):
        params = CameraParams.static(distance=(distance, distance), fov_deg=(60, 60), follow=(1, 1))
        aug, ref = _pair(joints, FPS, 2, _only(jitter_sigma=0.05), params)
        stds.append((aug.joints - ref.joints).std())
    assert stds[0] / stds[1] == pytest.approx(3.0, rel=0.1)  # 3x closer: 3x the pixels of noise


def _only(**kw):
    """AugmentParams with everything off except ``kw``."""
    base = dict(torso_scale=(1, 1), arm_scale=(1, 1), leg_scale=(1, 1), rotation_deg=(0, 0), jitter_sigma=0.0,
                joint_dropout=0.0, part_dropout=0.0, root_dropout=0.0)
    base.update(kw)
    return AugmentParams(**base)


def test_joint_dropout_rate_and_root_protection():
    joints = walking_figure(2000)
    cue = project_cue(joints, FPS, np.random.default_rng(8), augment=_only(joint_dropout=0.2))
    assert cue.mask[:, 0].all()                              # root never dropped
    assert abs((~cue.mask[:, 1:]).mean() - 0.2) < 0.015
    # independent across joints: both joints of a part dropped together ~ p^2
    assert abs((~cue.mask[:, 2] & ~cue.mask[:, 3]).mean() - 0.04) < 0.015
    cue = project_cue(joints, FPS, np.random.default_rng(8), augment=_only(root_dropout=0.3))
    assert abs((~cue.mask[:, 0]).mean() - 0.3) < 0.03 and cue.mask[:, 1:].all()


def test_part_dropout_rate_blocks_and_root_protection():
    fps = 20.0
    joints = walking_figure(4000)
    rates = []
    for seed in range(3):
        cue = project_cue(joints, fps, np.random.default_rng(seed),
                          augment=_only(part_dropout=0.3, part_dropout_seconds=0.5))
        m = cue.mask
        assert m[:, 0].all()
        for a, b in sk.CUE_PARTS.values():
            if a == 0:
                continue
            np.testing.assert_array_equal(m[:, a], m[:, b])  # whole parts
        rates.append((~m[:, 1:]).mean())
        # dropout comes in blocks of 0.5 s = 10 frames: runs of drops have lengths multiple of 10
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ~m[:, 2], [0]]).astype(np.int8)))
        runs = edges[1::2] - edges[::2]
        inner = runs[(edges[::2] > 0) & (edges[1::2] < len(m))]  # runs not cut by the ends
        assert np.all(inner % 10 == 0) and len(inner) > 20
    assert abs(np.mean(rates) - 0.3) < 0.03


def test_rotation_angles_are_uniform_over_their_range():
    lo, hi = -30.0, 30.0
    joints = walking_figure(3)
    angles = []
    for seed in range(300):
        aug, ref = _pair(joints, FPS, seed, _only(rotation_deg=(lo, hi)))
        a = ref.joints[0, 1].astype(np.float64) - ref.joints[0, 0]   # root -> head
        b = aug.joints[0, 1].astype(np.float64) - aug.joints[0, 0]
        angles.append(np.rad2deg(np.arctan2(a[0] * b[1] - a[1] * b[0], a @ b)))
        np.testing.assert_allclose(aug.joints[:, 0], ref.joints[:, 0], atol=1e-4)  # about the root
    angles = np.array(angles)
    assert angles.min() >= lo - 1e-3 and angles.max() <= hi + 1e-3
    assert angles.min() < lo + 3 and angles.max() > hi - 3
    assert ks_uniform(angles, lo, hi) < 0.1
    counts = np.histogram(angles, bins=6, range=(lo, hi))[0]
    assert counts.min() >= 30 and counts.max() <= 70, counts   # expected 50 each


def test_limb_scales_in_range_and_symmetric():
    joints = walking_figure(30)
    arm_rng, leg_rng, torso_rng = (0.7, 1.3), (0.6, 1.4), (0.8, 1.2)
    params = _only(arm_scale=arm_rng, leg_scale=leg_rng, torso_scale=torso_rng)
    arm_scales, leg_scales = [], []

    def length(cue, a, b):
        return np.linalg.norm(cue.joints[:, b].astype(np.float64) - cue.joints[:, a], axis=-1)

    for seed in range(40):
        aug, ref = _pair(joints, FPS, seed, params)
        ratios = {}
        for name, (a, b) in {"l_fore": (2, 3), "r_fore": (4, 5), "l_shin": (6, 7), "r_shin": (8, 9),
                             "torso": (0, 1)}.items():
            r = length(aug, a, b) / length(ref, a, b)
            assert np.ptp(r) < 1e-3, name                       # one scale per sequence
            ratios[name] = r.mean()
        assert ratios["l_fore"] == pytest.approx(ratios["r_fore"], abs=1e-4)   # same for both arms
        assert ratios["l_shin"] == pytest.approx(ratios["r_shin"], abs=1e-4)   # same for both legs
        assert arm_rng[0] - 1e-4 <= ratios["l_fore"] <= arm_rng[1] + 1e-4
        assert leg_rng[0] - 1e-4 <= ratios["l_shin"] <= leg_rng[1] + 1e-4
        assert torso_rng[0] - 1e-4 <= ratios["torso"] <= torso_rng[1] + 1e-4
        arm_scales.append(ratios["l_fore"])
        leg_scales.append(ratios["l_shin"])
    assert np.ptp(arm_scales) > 0.4 and np.ptp(leg_scales) > 0.5     # they do vary
    assert abs(np.corrcoef(arm_scales, leg_scales)[0, 1]) < 0.5       # drawn independently


def test_augment_cue_2d_shape_errors():
    with pytest.raises(ValueError, match="limb_bases"):
        augment_cue_2d(np.zeros((3, 10, 2)), np.zeros((3, 3, 2)), np.ones((3, 10), bool), np.random.default_rng(0))


# ---------------------------------------------------------------------------------------------
# JD-Min fixed views
# ---------------------------------------------------------------------------------------------

def test_fixed_views_are_fixed():
    v = fixed_views()
    assert v.shape == (100, 2)
    np.testing.assert_array_equal(v, fixed_views(100))
    assert len({tuple(r) for r in v.tolist()}) == 100
    np.testing.assert_allclose(np.unique(np.round(np.rad2deg(v[:, 1]), 9)), [-10, 5, 20, 35, 50])
    yaws = np.unique(v[:, 0])
    assert len(yaws) == 20 and yaws[0] == 0.0
    np.testing.assert_allclose(np.diff(yaws), 2 * np.pi / 20)
    with pytest.raises(ValueError):
        fixed_views(7)


def test_view_rotation_and_orthographic_projection():
    for yaw, pitch in fixed_views()[::7]:
        R = view_rotation(yaw, pitch)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        eye_dir = np.array([np.cos(pitch) * np.sin(yaw), np.sin(pitch), np.cos(pitch) * np.cos(yaw)])
        on_axis = np.array([[[0.0, 0.0, 0.0], 2.5 * eye_dir, -7.0 * eye_dir]])
        np.testing.assert_allclose(orthographic_view_project(on_axis, yaw, pitch), 0.0, atol=1e-12)
        # consistent with a far perspective camera on the same viewing direction
        pts = np.random.default_rng(0).normal(size=(2, 5, 3))
        far = 1e4
        cam = look_at_camera(far * eye_dir, np.zeros(3), 0.0, 1000.0)
        uv, _ = project(pts, cam)
        np.testing.assert_allclose((uv - [320, 240]) * far / 1000.0, orthographic_view_project(pts, yaw, pitch),
                                   atol=2e-3)
    # front view: the character's left (+x) is on the image right, up is image up (y down)
    pts = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])
    np.testing.assert_allclose(orthographic_view_project(pts, 0.0, 0.0), [[[1, 0], [0, -1], [0, 0]]], atol=1e-12)
    # from above (pitch > 0) a point in front of the character (+z) appears lower in the image
    assert orthographic_view_project(pts, 0.0, np.deg2rad(30))[0, 2, 1] > 0
    # from the character's left (yaw 90 deg, camera on +x) its front (+z) is on the image left
    np.testing.assert_allclose(orthographic_view_project(pts, np.pi / 2, 0.0)[0, 2], [-1, 0], atol=1e-12)


def test_runtime_modules_do_not_import_torch():
    runtime = Path(__file__).resolve().parents[1] / "runtime"
    code = (f"import sys; sys.path.insert(0, {str(runtime)!r}); "
            "import anyact_runtime.cue.cue, anyact_runtime.geometry.projection; "
            "assert 'torch' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
