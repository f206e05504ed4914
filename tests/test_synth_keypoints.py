"""The synthetic keypoint-image generator (training/anyact_training/synth/keypoints.py).

A few dozen small offscreen renders in all (pyrender; OSMesa when there is no display)."""
from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

# not imported here: OpenGL must not load before the module has picked its platform (OSMesa
# when there is no display)
if importlib.util.find_spec("pyrender") is None or importlib.util.find_spec("trimesh") is None:
    pytest.skip("pyrender / trimesh not installed", allow_module_level=True)

from anyact_runtime.cue.keypoint_sets import AP10K, COCO17  # noqa: E402
from anyact_runtime.motion.skeleton import JOINT_INDEX  # noqa: E402
from anyact_runtime.testing.synthetic import procedural_figure  # noqa: E402
from anyact_training.synth import keypoints as sk  # noqa: E402
from anyact_training.synth.animal_parts import SPECIES  # noqa: E402
from anyact_training.synth.animals import animal_figure  # noqa: E402
from anyact_training.synth.camera import Camera, look_at_camera  # noqa: E402
from anyact_training.synth.figures import sphere_part  # noqa: E402
from anyact_training.synth.renderer import SynthRenderer  # noqa: E402

pytestmark = [pytest.mark.torch, pytest.mark.render]

PROCESSED = Path(__file__).resolve().parents[1] / "data" / "processed"
GREY = np.full((96, 96, 3), 128, np.uint8)


@pytest.fixture(scope="module")
def renderer():
    r = SynthRenderer(96)
    yield r
    r.close()


@pytest.fixture(scope="module")
def pose() -> np.ndarray:
    return procedural_figure(2, 30.0)[0]       # at rest: arms hanging, facing +z, left = +x


def _side_camera(joints: np.ndarray, side: float, size: int = 96) -> Camera:
    """Camera on the +x (side=1) or -x side of the body at chest height, looking at the body."""
    c = 0.5 * (joints.min(0) + joints.max(0))
    return look_at_camera(c + np.array([side * 4.0, 0.0, 0.0]), c, size, size, 40.0)


def test_projection_convention(renderer):
    """A small sphere's rasterised mask centroid (pixel (i, j) centred at (j+.5, i+.5)) lands on the
    projected centre; the depth buffer is the linear depth along the view axis; y points down."""
    cam = look_at_camera([0.4, 0.3, 3.0], [0.0, 0.0, 0.0], 96, 96, 45.0, roll_deg=7.0, cx=41.3, cy=53.8)
    for p in (np.array([0.12, 0.05, 0.1]), np.array([-0.2, -0.15, -0.1])):
        rgb, depth = renderer.render_parts([sphere_part(p, 0.1, (1, 1, 1))], cam)
        mask = depth > 0
        assert 20 < mask.sum() < 400
        ii, jj = np.nonzero(mask)
        centroid = np.array([jj.mean() + 0.5, ii.mean() + 0.5])
        uv, z = cam.project(p[None])
        assert np.abs(centroid - uv[0]).max() < 1.0, (centroid, uv[0])
        i, j = int(uv[0, 1]), int(uv[0, 0])
        assert abs(float(depth[i, j]) - (z[0] - 0.1)) < 0.01
        assert rgb[i, j].mean() > 100        # the lit sphere is bright
    up, _ = cam.project(np.array([[0.0, 0.5, 0.0], [0.0, -0.5, 0.0]]))
    assert up[0, 1] < up[1, 1]               # higher in the world = smaller y in the image


def test_shapes_and_dtypes(renderer, pose):
    rng = np.random.default_rng(0)
    for img, kp, vis in (renderer.human(pose, rng), renderer.animal(rng)):
        assert img.shape == (96, 96, 3) and img.dtype == np.uint8
        assert kp.shape == (17, 2) and kp.dtype == np.float32
        assert vis.shape == (17,) and vis.dtype == bool
    s = renderer.animal_sample(np.random.default_rng(1), "dog")
    assert s.in_frame.shape == (17,) and s.in_frame.dtype == bool
    assert not (s.visible & ~s.in_frame).any()


def test_deterministic_for_a_seed(renderer, pose):
    a = renderer.human(pose, np.random.default_rng(7))
    b = renderer.human(pose, np.random.default_rng(7))
    c = renderer.animal(np.random.default_rng(7))
    d = renderer.animal(np.random.default_rng(7))
    for x, y in ((a, b), (c, d)):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v)
    assert not np.array_equal(a[0], renderer.human(pose, np.random.default_rng(8))[0])


def test_human_keypoints_are_the_joints_left_is_left(renderer, pose):
    """Frontal camera (on +z, the figure faces it): COCO l_* are the *_L joints and appear on the
    image right; every keypoint is visible and lies on the rendered body."""
    c = 0.5 * (pose.min(0) + pose.max(0))
    cam = look_at_camera(c + np.array([0.0, 0.3, 4.0]), c, 96, 96, 40.0)
    s = renderer.human_sample(pose, np.random.default_rng(3), camera=cam, background=GREY, degrade_image=False,
                              occluders=False)
    uv, _ = cam.project(pose)
    pairs = {"l_shoulder": "UpperArm_L", "r_shoulder": "UpperArm_R", "l_elbow": "LowerArm_L",
             "r_elbow": "LowerArm_R", "l_wrist": "Hand_L", "r_wrist": "Hand_R", "l_hip": "UpperLeg_L",
             "r_hip": "UpperLeg_R", "l_knee": "LowerLeg_L", "r_knee": "LowerLeg_R", "l_ankle": "Foot_L",
             "r_ankle": "Foot_R"}
    for kp_name, joint in pairs.items():
        np.testing.assert_allclose(s.keypoints[COCO17.index(kp_name)], uv[JOINT_INDEX[joint]], atol=1e-3)
    for side in ("shoulder", "wrist", "hip", "ankle", "eye", "ear"):
        assert s.keypoints[COCO17.index(f"l_{side}"), 0] > s.keypoints[COCO17.index(f"r_{side}"), 0]
    assert s.visible.all()
    ij = np.floor(s.keypoints).astype(int)
    assert s.mask[ij[5:, 1], ij[5:, 0]].all()                 # joints lie on the body
    near = np.pad(s.mask, 1)                                  # face points on the head's outline
    near = np.any([near[a:a + 96, b:b + 96] for a in range(3) for b in range(3)], axis=0)
    assert near[ij[:5, 1], ij[:5, 0]].all()
    nose, eyes = s.keypoints[0], s.keypoints[1:3]
    assert (eyes[:, 1] < nose[1]).all()      # eyes above the nose


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_far_side_arm_is_occluded(renderer, pose, side):
    """Side view: the far arm hangs behind the torso and pelvis -> hidden; the near one is visible."""
    cam = _side_camera(pose, side)
    near, far = ("l", "r") if side > 0 else ("r", "l")
    for seed in range(2):
        s = renderer.human_sample(pose, np.random.default_rng(seed), camera=cam, background=GREY,
                                  degrade_image=False, occluders=False)
        assert s.in_frame.all()
        for j in ("elbow", "wrist", "shoulder"):
            assert s.visible[COCO17.index(f"{near}_{j}")], (near, j)
            assert not s.visible[COCO17.index(f"{far}_{j}")], (far, j)


def test_out_of_frame_keypoints_are_not_visible(renderer, pose):
    c = 0.5 * (pose.min(0) + pose.max(0))
    cam = look_at_camera(c + np.array([0.0, 0.0, 4.0]), c, 96, 96, 40.0, cx=48.0, cy=5.0)  # upper body off
    s = renderer.human_sample(pose, np.random.default_rng(0), camera=cam, background=GREY, degrade_image=False,
                              occluders=False)
    inside = (s.keypoints[:, 0] >= 0) & (s.keypoints[:, 0] < 96) & (s.keypoints[:, 1] >= 0) & (s.keypoints[:, 1] < 96)
    np.testing.assert_array_equal(s.in_frame, inside)
    assert (~s.in_frame).sum() >= 4 and s.in_frame.sum() >= 4
    assert not s.visible[~s.in_frame].any()
    for name in ("nose", "l_eye", "r_ear", "l_shoulder", "r_shoulder"):
        assert not s.in_frame[COCO17.index(name)] and not s.visible[COCO17.index(name)]
    for name in ("l_ankle", "r_ankle", "l_knee", "r_knee"):
        assert s.visible[COCO17.index(name)]


@pytest.mark.parametrize("species", SPECIES)
def test_every_species_renders_with_visible_keypoints(renderer, species):
    """Random cameras (all around, sometimes cut off), no occluding objects."""
    counts = []
    for i in range(5):
        s = renderer.animal_sample(np.random.default_rng([11, i]), species, occluders=False)
        assert s.figure.species == species
        assert s.image.shape == (96, 96, 3) and np.isfinite(s.keypoints).all()
        assert s.mask.mean() > 0.01
        counts.append(int(s.visible.sum()))
    assert np.mean(counts) >= 8, counts


def test_gait_phases_differ():
    """The gait moves the legs: the left front paw of a trotting dog at two phases differs."""
    a = animal_figure(np.random.default_rng(0), "dog", gait="trot", phase=0.1, yaw=0.0)
    b = animal_figure(np.random.default_rng(0), "dog", gait="trot", phase=0.6, yaw=0.0)
    k = AP10K.index("l_front_paw")
    assert np.linalg.norm(a.keypoints[k] - b.keypoints[k]) > 0.05
    # trot: diagonal pairs in phase -> left front and right hind paws move together
    lf, rh = AP10K.index("l_front_paw"), AP10K.index("r_back_paw")
    assert np.sign(a.keypoints[lf, 2] - b.keypoints[lf, 2]) == np.sign(a.keypoints[rh, 2] - b.keypoints[rh, 2])


def test_animal_clip(tmp_path):
    out = sk.render_animal_clip(tmp_path / "roo.mp4", "kangaroo", seconds=0.4, fps=10, size=(160, 120), seed=1)
    assert Path(out["path"]).exists() and Path(out["path"]).stat().st_size > 0
    assert out["keypoints"].shape == (4, 17, 2) and out["visible"].shape == (4, 17)
    assert out["visible"].sum(axis=1).min() >= 6


@pytest.mark.data
@pytest.mark.skipif(not (PROCESSED / "manifest.json").exists(), reason="data/processed missing (make data)")
def test_build_dataset_from_processed(tmp_path):
    meta = sk.build_dataset(tmp_path / "a", PROCESSED, n_train=2, n_val=1, seed=3, size=64)
    sk.build_dataset(tmp_path / "b", PROCESSED, n_train=2, n_val=1, seed=3, size=64)
    assert meta["images"] == 6 and json.loads((tmp_path / "a" / "meta.json").read_text())["files"]
    for name, n in (("human_train", 2), ("human_val", 1), ("animal_train", 2), ("animal_val", 1)):
        a, b = np.load(tmp_path / "a" / f"{name}.npz"), np.load(tmp_path / "b" / f"{name}.npz")
        assert a["images"].shape == (n, 64, 64, 3) and a["images"].dtype == np.uint8
        assert a["keypoints"].shape == (n, 17, 2) and a["keypoints"].dtype == np.float32
        assert a["visible"].shape == (n, 17) and a["visible"].dtype == bool
        for k in ("images", "keypoints", "visible"):
            np.testing.assert_array_equal(a[k], b[k])
    assert sum(meta["species"]["train"].values()) == 2
    assert math.isfinite(meta["ms_per_image"])
