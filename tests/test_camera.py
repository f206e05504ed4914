"""The one camera model (runtime/anyact_runtime/geometry/camera.py) and its three users: the runtime
look-at, the preview's follow camera and the synthetic keypoint renders' camera agree; the OpenGL
pose round-trips."""
from __future__ import annotations

import math

import numpy as np
import pytest

from anyact_runtime.geometry.camera import Camera, look_at_camera, look_at_rotation, project
from anyact_runtime.motion.rotations import axis_angle_matrix
from anyact_runtime.render.scene import YFOV, FollowCamera
from anyact_runtime.testing.synthetic import procedural_figure

SIZE = (320, 240)
FOCAL = 300.0
EYE, TARGET = np.array([0.0, 1.0, 5.0]), np.array([0.0, 1.0, 0.0])


def _synth_look_at(eye, target, fov_deg, roll_deg=0.0, **kw):
    from anyact_training.synth.camera import look_at_camera as synth_look_at
    return synth_look_at(eye, target, SIZE[0], SIZE[1], fov_deg, roll_deg, **kw)


def _fov_deg(focal: float) -> float:
    """The horizontal field of view of ``focal`` over the width of SIZE."""
    return math.degrees(2 * math.atan(SIZE[0] / 2 / focal))


def _follow_camera() -> FollowCamera:
    return FollowCamera(procedural_figure(40, 20.0), 20.0, SIZE)   # faces +z, sways along x


def _projector(user: str):
    """(project (N, 3) world points -> (N, 2) pixels, the look-at target) of one user of the model."""
    if user == "runtime":
        cam = look_at_camera(EYE, TARGET, 0.0, FOCAL, SIZE)
        return (lambda p: project(p[None], cam)[0][0]), TARGET
    if user == "synth":
        cam = _synth_look_at(EYE, TARGET, _fov_deg(FOCAL))
        return (lambda p: cam.project(p)[0]), TARGET
    follow = _follow_camera()
    return (lambda p: follow.project(7, p)[0]), follow.targets[7]


@pytest.mark.parametrize("user", ["runtime", "follow", pytest.param("synth", marks=pytest.mark.torch)])
def test_known_answer_in_every_user(user):
    """The target projects to the image centre, a point 1 m to the world's +x lands right of it
    (at the same height: no roll), a point above lands above it."""
    proj, target = _projector(user)
    uv = proj(np.stack([target, target + [1.0, 0.0, 0.0], target + [0.0, 0.5, 0.0]]))
    np.testing.assert_allclose(uv[0], [SIZE[0] / 2, SIZE[1] / 2], atol=1e-9)
    assert uv[1, 0] > SIZE[0] / 2 + 10
    assert uv[2, 1] < SIZE[1] / 2 - 10
    if user != "follow":  # the camera on the line z: 1 m at 5 m is focal / 5 pixels
        np.testing.assert_allclose(uv[1], [SIZE[0] / 2 + FOCAL / 5, SIZE[1] / 2], atol=1e-9)


def test_follow_camera_is_the_runtime_look_at():
    """Each frame of the follow camera is the runtime look-at from its position to its target:
    same projection, same OpenGL pose, and its axes are the look-at's rows."""
    follow = _follow_camera()
    pts = procedural_figure(40, 20.0)
    for k in (0, 13, 39):
        cam = look_at_camera(follow.positions[k], follow.targets[k], 0.0, follow.focal, SIZE)
        np.testing.assert_allclose(follow.project(k, pts[k])[0], project(pts[k][None], cam)[0][0], atol=1e-9)
        np.testing.assert_allclose(follow.project(k, pts[k])[1], project(pts[k][None], cam)[1][0], atol=1e-12)
        np.testing.assert_allclose(follow.pose(k), cam.gl_pose(0), atol=1e-12)
    np.testing.assert_allclose(np.stack([follow.right, -follow.up, follow.forward]), cam.R[0], atol=1e-12)
    assert follow.focal == pytest.approx((SIZE[1] / 2) / math.tan(YFOV / 2))


def test_follow_camera_keeps_points_behind_finite():
    follow = _follow_camera()
    behind = follow.positions[3] - 2.0 * follow.forward
    uv, depth = follow.project(3, np.stack([behind, follow.targets[3]]))
    assert depth[0] < 0 and np.isfinite(uv).all()
    uv_nan, _ = project(np.stack([behind, follow.targets[3]])[None], follow.camera.frame(3))
    assert np.isnan(uv_nan[0, 0]).all()
    np.testing.assert_array_equal(uv_nan[0, 1], uv[1])


@pytest.mark.torch
def test_synth_camera_is_the_runtime_look_at_and_its_roll():
    """The synth camera (fov and roll in degrees, a principal point) is the runtime look-at; its GL
    pose is the independent construction it used to be (columns right, up, -forward, then
    post-multiplied by the rotation about the GL z axis by +roll): the same roll sign."""
    rng = np.random.default_rng(0)
    for _ in range(50):
        eye, target = rng.normal(size=3) * 4, rng.normal(size=3)
        fov, roll = rng.uniform(20, 90), rng.uniform(-40, 40)
        cx, cy = rng.uniform(0, SIZE[0]), rng.uniform(0, SIZE[1])
        synth = _synth_look_at(eye, target, fov, roll, cx=cx, cy=cy)
        focal = (SIZE[0] / 2) / math.tan(math.radians(fov) / 2)
        runtime = look_at_camera(eye, target, math.radians(roll), focal, SIZE, principal=(cx, cy))
        np.testing.assert_allclose(synth.R, runtime.R, atol=1e-15)
        pts = rng.normal(size=(20, 3)) * 3
        uv, z = synth.project(pts)
        ref_uv, ref_z = project(pts[None], runtime)
        np.testing.assert_allclose(uv, ref_uv[0], atol=1e-9)
        np.testing.assert_allclose(z, ref_z[0], atol=1e-12)
        f = (target - eye) / np.linalg.norm(target - eye)
        right = np.cross(f, [0.0, 1.0, 0.0])
        right /= np.linalg.norm(right)
        gl = np.stack([right, np.cross(right, f), -f], axis=1) @ axis_angle_matrix(np.array([0, 0, 1.0]), math.radians(roll))
        np.testing.assert_allclose(synth.pose[:3, :3], gl, atol=1e-12)
        np.testing.assert_allclose(synth.pose[:3, 3], eye, atol=1e-12)
        assert (synth.fx, synth.fy, synth.cx, synth.cy) == (focal, focal, cx, cy)
    synth.cx += 3.0
    assert synth.principal_point[0] == cx + 3.0 and synth.cy == cy


@pytest.mark.torch
def test_straight_up_and_down_fallbacks():
    """Looking straight down both give image right = world +x; looking straight up the synth keeps
    +x, the runtime turns to forward x (0, 0, -1) = -x."""
    for dy, runtime_right in ((-2.0, [1.0, 0.0, 0.0]), (2.0, [-1.0, 0.0, 0.0])):
        target = EYE + [0.0, dy, 0.0]
        np.testing.assert_allclose(look_at_camera(EYE, target, 0.0, FOCAL, SIZE).R[0, 0], runtime_right)
        synth = _synth_look_at(EYE, target, 60.0)
        np.testing.assert_allclose(synth.R[0, 0], [1.0, 0.0, 0.0])
        np.testing.assert_allclose(synth.pose[:3, 3], EYE)


def test_gl_pose_round_trips():
    rng = np.random.default_rng(1)
    eye, target = rng.normal(size=(6, 3)) * 4, rng.normal(size=(6, 3))
    cam = look_at_camera(eye, target, rng.uniform(-1, 1, 6), FOCAL, SIZE, principal=(100.5, 90.25))
    pose = cam.gl_pose()
    assert pose.shape == (6, 4, 4)
    np.testing.assert_allclose(pose[:, :3, 3], eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(pose[:, :3, :3]), 1.0)
    np.testing.assert_allclose(pose[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (6, 4)))
    np.testing.assert_array_equal(cam.gl_pose(4), pose[4])
    back = Camera.from_gl_pose(pose, FOCAL, SIZE, principal=cam.principal)
    np.testing.assert_array_equal(back.R, cam.R)             # the axis flips and transposes are exact
    np.testing.assert_allclose(back.t, cam.t, atol=1e-12)
    np.testing.assert_allclose(back.gl_pose(), pose, atol=1e-12)
    # exact sign flips: in the GL camera frame x is the same, y and z are negated
    pts = rng.normal(size=(6, 5, 3))
    cv = np.einsum("fij,fkj->fki", cam.R, pts) + cam.t[:, None]
    gl = np.einsum("fji,fkj->fki", pose[:, :3, :3], pts - pose[:, None, :3, 3])
    np.testing.assert_allclose(gl, cv * [1.0, -1.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(project(pts, back)[0], project(pts, cam)[0], atol=1e-9, equal_nan=True)


def test_principal_point_and_frames():
    cam = look_at_camera(EYE, TARGET, 0.0, FOCAL, SIZE, principal=(10.0, 20.0))
    np.testing.assert_allclose(project(TARGET[None, None], cam)[0][0, 0], [10.0, 20.0], atol=1e-9)
    np.testing.assert_allclose(cam.intrinsics[:2, 2], [10.0, 20.0])
    with pytest.raises(ValueError):
        Camera(cam.R, cam.t, FOCAL, SIZE, principal=(np.nan, 0.0))
    eyes = EYE + np.arange(4)[:, None] * [1.0, 0.0, 0.0]
    moving = look_at_camera(eyes, TARGET, 0.0, FOCAL, SIZE)
    one = moving.frame(2)
    assert one.num_frames == 1 and one.size == SIZE
    np.testing.assert_array_equal(one.R[0], moving.R[2])
    np.testing.assert_array_equal(one.t[0], moving.t[2])
    # the one look-at: eye/target constructors are the rotation of the viewing direction
    np.testing.assert_array_equal(moving.R, look_at_rotation(TARGET - eyes))
