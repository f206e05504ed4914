"""BVH reader/writer: round trips, an independent reader, bad files, determinism."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_runtime.errors import BvhError
from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.bvh import parse_bvh, read_bvh
from anyact_runtime.motion.motion import Motion
from anyact_runtime.motion.rotations import euler_to_matrix, matrix_to_euler_zxy


def random_motion(frames=30, seed=0, fps=20.0) -> Motion:
    rng = np.random.default_rng(seed)
    ang = rng.uniform(-1.2, 1.2, size=(frames, sk.NUM_JOINTS, 3))
    rot = euler_to_matrix(ang, "ZXY")
    rot[:, 0] = np.eye(3)
    root = np.cumsum(rng.normal(0, 0.02, size=(frames, 3)), axis=0)
    return Motion(rot, root, fps)


def test_euler_zxy_round_trip():
    rng = np.random.default_rng(1)
    ang = rng.uniform([-np.pi, -np.pi / 2 + 1e-3, -np.pi], [np.pi, np.pi / 2 - 1e-3, np.pi], size=(2000, 3))
    m = euler_to_matrix(ang, "ZXY")
    back = euler_to_matrix(matrix_to_euler_zxy(m), "ZXY")
    assert np.abs(back - m).max() < 1e-9
    lock = euler_to_matrix(np.array([[0.3, np.pi / 2, 0.2]]), "ZXY")  # gimbal lock still exact
    assert np.abs(euler_to_matrix(matrix_to_euler_zxy(lock), "ZXY") - lock).max() < 1e-9


def test_write_read_round_trip(tmp_path):
    m = random_motion()
    p = tmp_path / "m.bvh"
    m.save_bvh(p)
    back = Motion.load_bvh(p)
    assert back.num_frames == m.num_frames and abs(back.fps - m.fps) < 1e-6
    assert np.abs(back.joints() - m.joints()).max() < 1e-6  # metres: well below 1 mm


def test_writer_is_deterministic(tmp_path):
    m = random_motion(seed=3)
    m.save_bvh(tmp_path / "a.bvh")
    m.save_bvh(tmp_path / "b.bvh")
    assert (tmp_path / "a.bvh").read_bytes() == (tmp_path / "b.bvh").read_bytes()


@pytest.mark.data
def test_source_take_maps_to_canonical(raw_takes):
    path = raw_takes["dataset-2_walk_normal_001.bvh"]
    data = read_bvh(path)
    _, wp = data.world_transforms()
    m = Motion.load_bvh(path)
    order = [data.names.index(n) for n in sk.JOINT_NAMES]
    # canonical offsets are the data's own (medians): every non-root joint within 1 mm
    assert np.abs(m.joints()[:, 1:] - wp[:, order][:, 1:] / 100).max() < 1e-3
    assert abs(m.fps - 30.0) < 0.01


def test_independent_reader_bvh_package(tmp_path):
    """PyPI `bvh` parses our file: same joints, parents, channels, frames and values."""
    bvh = pytest.importorskip("bvh")
    m = random_motion(seed=5)
    p = tmp_path / "m.bvh"
    m.save_bvh(p)
    tree = bvh.Bvh(p.read_text())
    assert tree.get_joints_names() == list(sk.JOINT_NAMES)
    assert tree.nframes == m.num_frames
    assert abs(tree.frame_time - 1 / m.fps) < 1e-7
    for k, name in enumerate(sk.JOINT_NAMES):
        parent = tree.joint_parent(name)
        assert (parent.name if parent is not None else None) == (sk.JOINT_NAMES[sk.PARENTS[k]] if k else None)
        assert np.allclose(tree.joint_offset(name), sk.OFFSETS[k] * 100, atol=1e-5)
    ang = np.array(tree.frames_joint_channels("Hand_L", ["Zrotation", "Xrotation", "Yrotation"]), dtype=float)
    assert np.abs(euler_to_matrix(np.deg2rad(ang), "ZXY") - m.rotations[:, sk.JOINT_INDEX["Hand_L"]]).max() < 1e-6
    pos = np.array(tree.frames_joint_channels("joint_Root", ["Xposition", "Yposition", "Zposition"]), dtype=float)
    assert np.abs(pos / 100 - m.root_positions).max() < 1e-7


def test_independent_fk_bvhio(tmp_path):
    """PyPI `bvhio` does its own forward kinematics: world positions within 1 mm of ours."""
    bvhio = pytest.importorskip("bvhio")
    m = random_motion(frames=12, seed=7)
    p = tmp_path / "m.bvh"
    m.save_bvh(p)
    root = bvhio.readAsHierarchy(str(p))
    joints = {j.Name: j for j, _, _ in root.layout()}
    ours = m.joints() * 100
    for f in range(m.num_frames):
        root.loadPose(f)
        for k, name in enumerate(sk.JOINT_NAMES):
            pw = np.array(joints[name].PositionWorld, dtype=float)
            assert np.abs(pw - ours[f, k]).max() < 0.1, (f, name)  # 0.1 cm = 1 mm


_HEAD = "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n"


@pytest.mark.parametrize("text,reason", [
    (_HEAD + "}\nMOTION\nFrames: 0\nFrame Time: 0.05\n", "zero frames"),
    (_HEAD + "}\nMOTION\nFrames: 2\nFrame Time: 0.05\n1 2 3\n4 5\n", "truncated"),
    (_HEAD + "}\nMOTION\nFrames: 1\nFrame Time: 0.05\n1 nan 3\n", "non-finite"),
    ("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n", "no MOTION"),
    ("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 2 Xrotation Wobble\n}\nMOTION\nFrames: 1\nFrame Time: 0.05\n1 2\n",
     "bad CHANNELS"),
    (_HEAD + "}\nMOTION\nFrames: 1\nFrame Time: 0\n1 2 3\n", "Frame Time"),
    ("hello world", "no MOTION"),
])
def test_bad_bvh_text_raises_named_error(text, reason):
    with pytest.raises(BvhError, match=reason):
        parse_bvh(text, "bad.bvh")


def test_unknown_joint_and_binary_file(tmp_path):
    m = random_motion(frames=3)
    text = (m.to_bvh_data() and __import__("anyact_runtime.motion.bvh", fromlist=["x"]).format_bvh(m.to_bvh_data()))
    p = tmp_path / "renamed.bvh"
    p.write_text(text.replace("JOINT Head", "JOINT Skull"))
    with pytest.raises(BvhError, match=r"unknown joint.*Skull"):
        Motion.load_bvh(p)
    b = tmp_path / "binary.bvh"
    b.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(BvhError, match="not UTF-8"):
        read_bvh(b)
    with pytest.raises(BvhError, match="cannot read"):
        read_bvh(tmp_path / "missing.bvh")
