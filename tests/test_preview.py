"""Motion previews (`Motion.render` / `anyact_runtime.render.preview.render`): both backends write
readable files of the right length and size, the body is drawn and the camera follows it, the
side-by-side panel is time-aligned with the clip and its cue, the OpenCV fallback warns once,
GIFs, and bad inputs."""
from __future__ import annotations

import sys
import warnings

import cv2
import numpy as np
import pytest

from anyact_runtime.cue.cue import Cue
from anyact_runtime.errors import AnyActError
from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.motion import Motion
from anyact_runtime.render import preview as pv
from anyact_runtime.render.backends import import_pyrender
from anyact_runtime.render.scene import Ground
from anyact_runtime.render.writers import open_writer

SIZE = (160, 120)

# World direction of each bone (parent -> this joint) in a relaxed standing pose: y up, facing +z,
# left = +x. Right-side joints mirror their left counterpart in x.
_DIRS = {
    "Spine": (0, 1, 0), "Chest": (0, 1, 0), "Neck": (0, 1, 0), "Head": (0, 1, 0),
    "Shoulder_L": (0.36, 0.93, 0), "UpperArm_L": (1, 0, 0), "LowerArm_L": (0.15, -1, 0),
    "Hand_L": (0.08, -1, 0.25), "UpperLeg_L": (0.95, -0.3, 0), "LowerLeg_L": (0.03, -1, 0),
    "Foot_L": (0, -1, -0.08), "Toes_L": (0, -0.45, 1),
}
for _n, _d in list(_DIRS.items()):
    if _n.endswith("_L"):
        _DIRS[_n[:-2] + "_R"] = (-_d[0], _d[1], _d[2])


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _rot_between(a, b):
    """The smallest rotation taking unit vector a to unit vector b."""
    v, c = np.cross(a, b), float(a @ b)
    if c < -0.999999:
        axis = _unit(np.cross(a, [1, 0, 0] if abs(a[0]) < 0.9 else [0, 1, 0]))
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def _kabsch(src, dst):
    u, _, vt = np.linalg.svd(np.asarray(dst).T @ np.asarray(src))
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1, 1, d]) @ vt


def standing_rotations() -> np.ndarray:
    """(22, 3, 3) local rotations that pose the canonical skeleton standing upright."""
    world = [np.eye(3)] * sk.NUM_JOINTS
    for j in range(1, sk.NUM_JOINTS):
        p = sk.PARENTS[j]
        kids = sk.children(j)
        if not kids:
            world[j] = world[p]
            continue
        src = [sk.OFFSETS[c] for c in kids]
        dst = [_unit(_DIRS[sk.JOINT_NAMES[c]]) * np.linalg.norm(sk.OFFSETS[c]) for c in kids]
        if len(kids) == 1:
            world[j] = _rot_between(_unit(world[p] @ src[0]), _unit(dst[0])) @ world[p]
        else:
            world[j] = _kabsch(src, dst)
    local = np.empty((sk.NUM_JOINTS, 3, 3))
    local[0] = np.eye(3)
    for j in range(1, sk.NUM_JOINTS):
        local[j] = world[sk.PARENTS[j]].T @ world[j]
    return local


def standing_motion(frames: int = 20, velocity=(0.0, 0.0, 0.0), fps: float = 20.0) -> Motion:
    """A standing pose translated at ``velocity`` m/s, its toes on the ground."""
    rot = np.repeat(standing_rotations()[None], frames, axis=0)
    m0 = Motion(rot[:1], np.zeros((1, 3)), fps)
    toe_y = m0.joints()[0, [sk.JOINT_INDEX["Toes_L"], sk.JOINT_INDEX["Toes_R"]], 1].min()
    t = np.arange(frames) / fps
    root = np.asarray(velocity, float)[None] * t[:, None] + [0.0, 0.04 - toe_y, 0.0]
    return Motion(rot, root, fps)


def read_frames(path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        out.append(frame)
    cap.release()
    return out


def body_mask(img: np.ndarray) -> np.ndarray:
    """Pixels of the coloured limbs (the ground and sky are grey, the torso is near-white)."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    return (hsv[..., 1] > 110) & (hsv[..., 2] > 60)


@pytest.fixture(scope="module")
def walker() -> Motion:
    return standing_motion(20, velocity=(2.0, 0.0, 0.0))  # 1 s, 2 m along +x


@pytest.fixture(scope="module")
def gl_ok() -> bool:
    try:
        pyrender, _ = import_pyrender()
        r = pyrender.OffscreenRenderer(16, 16)
        r.delete()
        return True
    except Exception:
        return False


def test_standing_helper_is_upright():
    j = standing_motion(1).joints()[0]
    assert j[sk.JOINT_INDEX["Head"], 1] > 1.3
    assert j[sk.JOINT_INDEX["Hand_L"], 0] > 0.1 > -0.1 > j[sk.JOINT_INDEX["Hand_R"], 0]
    assert j[sk.JOINT_INDEX["Toes_L"], 2] > j[sk.JOINT_INDEX["Foot_L"], 2]
    assert abs(j[sk.JOINT_INDEX["Toes_L"], 1] - 0.04) < 1e-5


def _check_render(res, path, frames, size, backend):
    assert res["backend"] == backend and res["frames"] == frames and res["size"] == list(size)
    got = read_frames(res["path"])
    assert len(got) == frames
    assert got[0].shape == (size[1], size[0], 3)
    return got


def _check_follows(frames, walker_motion, size):
    w, h = size
    counts, xs = [], []
    for img in frames:
        m = body_mask(img)
        counts.append(int(m.sum()))
        xs.append(np.nonzero(m)[1].mean())
    assert min(counts) > 0.01 * w * h            # the body is there in every frame
    xs = np.array(xs)
    assert np.abs(xs - w / 2).max() < 0.12 * w   # and stays centred while it moves 2 m


@pytest.mark.render
@pytest.mark.parametrize("backend", ["opencv", "pyrender"])
def test_backend_writes_video_with_body_and_following_camera(tmp_path, walker, backend, gl_ok):
    if backend == "pyrender" and not gl_ok:
        pytest.skip("pyrender / OSMesa not available")
    calls = []
    res = walker.render(tmp_path / f"w_{backend}.mp4", backend=backend, size=SIZE, progress=calls.append)
    assert "warning" not in res and res["fps"] == 20.0
    frames = _check_render(res, res["path"], 20, SIZE, backend)
    assert calls == [1] * 20
    _check_follows(frames, walker, SIZE)
    # an empty scene (ground and shadows only, same camera) has no limb-coloured pixel
    pts = pv.sample_points(pv.body_points(walker), walker.fps, np.arange(20) / 20.0)
    cam = pv.FollowCamera(pts, 20.0, SIZE)
    empty = Ground(cam).draw(0, pts[0])
    assert body_mask(empty).sum() == 0
    assert np.abs(frames[0].astype(int) - empty.astype(int)).max(axis=2).__gt__(40).sum() > 0.02 * SIZE[0] * SIZE[1]


@pytest.mark.render
def test_backends_frame_the_body_alike(tmp_path, walker, gl_ok):
    if not gl_ok:
        pytest.skip("pyrender / OSMesa not available")
    a = read_frames(pv.render(walker, tmp_path / "a.mp4", backend="opencv", size=SIZE)["path"])
    b = read_frames(pv.render(walker, tmp_path / "b.mp4", backend="pyrender", size=SIZE)["path"])
    for fa, fb in zip(a[::6], b[::6]):
        ma, mb = body_mask(fa), body_mask(fb)
        ca, cb = np.argwhere(ma).mean(0), np.argwhere(mb).mean(0)
        assert np.abs(ca - cb).max() < 0.05 * SIZE[0]
        inter, union = (ma & mb).sum(), (ma | mb).sum()
        assert inter / union > 0.5


def test_fps_option_changes_the_frame_count(tmp_path, walker):
    res = pv.render(walker, tmp_path / "f.avi", backend="opencv", size=SIZE, fps=30)
    assert res["frames"] == 30 and res["fps"] == 30.0
    assert len(read_frames(res["path"])) == 30


def _brightness_clip(tmp_path, n=40, fps=30.0, size=SIZE):
    writer, path = open_writer(tmp_path / "clip.mp4", fps, size)
    for i in range(n):
        writer.write(np.full((size[1], size[0], 3), 6 * i, np.uint8))
    writer.release()
    return path


def test_side_by_side_is_time_aligned_with_clip_and_cue(tmp_path):
    clip = _brightness_clip(tmp_path)            # frame i has brightness 6 i, 30 fps
    motion = standing_motion(30)                 # 1.5 s at 20 fps: longer than the 1.33 s clip
    stride = 2                                   # the cue: 15 fps, cue frame c = video frame 2c
    n_cue = 20
    joints = np.zeros((n_cue, 10, 2), np.float32)
    mask = np.zeros((n_cue, 10), bool)
    joints[:, 3] = np.stack([20 + 6 * np.arange(n_cue), np.full(n_cue, 60)], axis=1)  # l_wrist moves right
    mask[:, 3] = True
    cue = Cue(joints, mask, 15.0, SIZE)
    res = pv.render(motion, tmp_path / "sbs.mp4", video=clip, cue=cue, stride=stride, backend="opencv", size=SIZE)
    frames = _check_render(res, res["path"], 30, (2 * SIZE[0], SIZE[1]), "opencv")
    w = SIZE[0]
    for k, img in enumerate(frames):
        left, right = img[:, :w], img[:, w:]
        t = k / 20.0
        i = min(int(np.floor(t * 30 + 0.5)), 39)
        assert abs(np.median(left[..., 1][90:, :]) - 6 * i) <= 4, (k, i)
        c = min(int(np.floor(t * 15 + 0.5)), n_cue - 1)
        # the cue's one valid joint: the pixels that differ from the uniform clip frame (below
        # the "masked: ..." legend at the top)
        body = left[30:].astype(int)
        dot = np.abs(body - np.median(body, axis=(0, 1))).max(axis=2) > 40
        assert dot.sum() >= 3, k
        ys, xs = np.nonzero(dot)
        assert abs(xs.mean() - (20 + 6 * c)) <= 1.5 and abs(ys.mean() + 30 - 60) <= 1.5, (k, c)
        assert body_mask(right).sum() > 0.01 * w * SIZE[1]


def test_side_by_side_letterboxes_and_loads_cue_files(tmp_path):
    clip = _brightness_clip(tmp_path, n=10, size=(200, 100))
    cue = Cue(np.full((10, 10, 2), 50, np.float32), np.ones((10, 10), bool), 30.0, (200, 100))
    cue_path = cue.save(tmp_path / "c.npz")
    res = pv.render(standing_motion(6), tmp_path / "lb.mp4", video=clip, cue=cue_path, backend="opencv", size=SIZE)
    img = read_frames(res["path"])[0]
    assert img.shape == (SIZE[1], 2 * SIZE[0], 3)
    assert img[:15, :SIZE[0]].max() < 20 and img[-15:, :SIZE[0]].max() < 20  # black bars (200x100 into 160x120)


def test_fallback_warns_once_when_pyrender_is_missing(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrender", None)   # `import pyrender` now raises ImportError
    monkeypatch.setattr(pv, "_fallback_warned", False)
    m = standing_motion(4)
    with pytest.warns(RuntimeWarning, match="pyrender unavailable"):
        r1 = pv.render(m, tmp_path / "a.mp4", size=SIZE)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r2 = pv.render(m, tmp_path / "b.mp4", size=SIZE)
    assert not [w for w in caught if "pyrender" in str(w.message)]
    for r in (r1, r2):
        assert r["backend"] == "opencv" and "pyrender" in r["warning"]
        assert len(read_frames(r["path"])) == 4
    with pytest.raises(AnyActError, match="pyrender"):
        pv.render(m, tmp_path / "c.mp4", size=SIZE, backend="pyrender")


def test_gif(tmp_path):
    from PIL import Image

    res = pv.render(standing_motion(10), tmp_path / "m.gif", backend="opencv", size=(96, 72))
    assert res["path"].endswith(".gif") and res["frames"] == 10
    with Image.open(res["path"]) as im:
        assert im.size == (96, 72) and im.n_frames == 10
        assert im.info["duration"] == 50


def test_gif_needs_pillow_or_imageio(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "PIL", None)
    monkeypatch.setitem(sys.modules, "imageio", None)
    with pytest.raises(AnyActError, match="Pillow or imageio"):
        pv.render(standing_motion(3), tmp_path / "m.gif", backend="opencv", size=(96, 72))


def test_gif_durations_do_not_drift():
    d = pv._gif_durations(30, 30.0)
    assert sum(d) == 1000 and set(d) <= {30, 40}


def test_bad_inputs(tmp_path, walker):
    with pytest.raises(AnyActError, match="Motion"):
        pv.render(np.zeros((5, 22, 3)), tmp_path / "x.mp4")
    empty = standing_motion(2)
    empty.rotations, empty.root_positions = empty.rotations[:0], empty.root_positions[:0]
    with pytest.raises(AnyActError, match="empty"):
        pv.render(empty, tmp_path / "x.mp4")
    with pytest.raises(AnyActError, match=r"\.mov"):
        walker.render(tmp_path / "x.mov")
    with pytest.raises(AnyActError, match="extension"):
        walker.render(tmp_path / "x")
    bad = tmp_path / "clip.mp4"
    bad.write_text("not a video")
    with pytest.raises(AnyActError, match="clip.mp4"):
        walker.render(tmp_path / "x.mp4", video=bad, backend="opencv")
    with pytest.raises(AnyActError, match="not found"):
        walker.render(tmp_path / "x.mp4", video=tmp_path / "missing.mp4", backend="opencv")
    with pytest.raises(AnyActError, match="video="):
        walker.render(tmp_path / "x.mp4", cue=tmp_path / "c.npz")
    with pytest.raises(AnyActError, match="backend"):
        walker.render(tmp_path / "x.mp4", backend="vulkan")
    with pytest.raises(AnyActError, match="size"):
        walker.render(tmp_path / "x.mp4", size=(0, 10))
    with pytest.raises(AnyActError, match="fps"):
        walker.render(tmp_path / "x.mp4", fps=-1)
    with pytest.raises(AnyActError, match="stride"):
        walker.render(tmp_path / "x.mp4", stride=0)
    with pytest.raises(AnyActError, match="does not exist"):
        walker.render(tmp_path / "nope" / "x.mp4")
    clip = _brightness_clip(tmp_path, n=10)
    cue = Cue(np.zeros((5, 10, 2), np.float32), np.ones((5, 10), bool), 15.0, SIZE)
    with pytest.raises(AnyActError, match="stride"):  # a stride-2 cue given without its stride
        walker.render(tmp_path / "x.mp4", video=clip, cue=cue, backend="opencv")


def test_odd_video_sizes_are_rounded_to_even(tmp_path):
    res = pv.render(standing_motion(3), tmp_path / "o.mp4", backend="opencv", size=(161, 121))
    assert res["size"] == [160, 120]
    assert read_frames(res["path"])[0].shape == (120, 160, 3)
