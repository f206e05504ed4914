"""Video input (runtime/anyact_runtime/vfe/video.py): probing, streaming and every rejection."""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from anyact_runtime.errors import AnyActError  # noqa: E402
from anyact_runtime.vfe.video import MAX_SECONDS, VideoError, VideoInfo, iter_frames, probe  # noqa: E402
from tests.conftest import SHARED  # noqa: E402

cv2.setNumThreads(1)
VIDEOS = SHARED / "data" / "videos"


def write_video(path, n, size=(32, 24), fps=30.0, code="MJPG"):
    """A small clip whose frame i is uniformly grey level 10 * i (mod 250) with a white square."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*code), fps, size)
    assert w.isOpened(), f"cannot write {path} with {code}"
    for i in range(n):
        f = np.full((size[1], size[0], 3), (10 * i) % 250, np.uint8)
        f[2:6, 2:6] = 255
        w.write(f)
    w.release()
    return path


@pytest.fixture(scope="module")
def clip10(tmp_path_factory):
    return write_video(tmp_path_factory.mktemp("video") / "ten.avi", 10)


# ---- good input -------------------------------------------------------------------------------

def test_probe_small_clip(clip10):
    info = probe(clip10)
    assert isinstance(info, VideoInfo)
    assert (info.width, info.height, info.frame_count) == (32, 24, 10)
    assert info.fps == pytest.approx(30.0)
    assert info.duration == pytest.approx(10 / 30)
    assert info.size == (32, 24)
    assert info.to_dict()["frame_count"] == 10


def test_iter_frames_streams_bgr_frames_in_order(clip10):
    got = list(iter_frames(clip10))
    assert [i for i, _ in got] == list(range(10))
    for i, f in got:
        assert f.shape == (24, 32, 3) and f.dtype == np.uint8
        assert abs(float(np.median(f)) - 10 * i) <= 3  # the right frame (MJPG is lossy)


def test_iter_frames_stride_start_stop_and_selection(clip10):
    assert [i for i, _ in iter_frames(clip10, stride=3)] == [0, 3, 6, 9]
    assert [i for i, _ in iter_frames(clip10, stride=2, start=3, stop=8)] == [3, 5, 7]
    frames = dict(iter_frames(clip10, frames=[7, 2, 2, 5]))
    assert sorted(frames) == [2, 5, 7]
    assert abs(float(np.median(frames[7])) - 70) <= 3
    gen = iter_frames(clip10)
    assert next(gen)[0] == 0  # a generator: one frame at a time
    gen.close()


@pytest.mark.skipif(not (VIDEOS / "dlclive_dog_clip.avi").exists(), reason="shared clips absent")
def test_probe_real_clips():
    dog = probe(VIDEOS / "dlclive_dog_clip.avi")
    assert (dog.width, dog.height) == (350, 370)
    assert dog.fps == pytest.approx(30.0)
    assert dog.frame_count == 296
    assert dog.duration == pytest.approx(296 / 30)
    walk = probe(VIDEOS / "sam2_dog_walkway.mp4")
    assert (walk.width, walk.height) == (1280, 720)
    assert walk.fps == pytest.approx(30000 / 1001, abs=1e-3)
    assert walk.frame_count == 289


# ---- rejections -------------------------------------------------------------------------------

def test_missing_file(tmp_path):
    with pytest.raises(VideoError, match="not found"):
        probe(tmp_path / "nope.mp4")
    with pytest.raises(VideoError, match="not a file"):
        probe(tmp_path)


def test_text_file_renamed_mp4(tmp_path):
    p = tmp_path / "notes.mp4"
    p.write_text("this is not a video\n" * 20)
    with pytest.raises(VideoError, match="cannot open as a video"):
        probe(p)
    with pytest.raises(AnyActError):  # the common base class
        iter_frames(p)


def test_empty_file_and_still_image(tmp_path):
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(VideoError, match="empty file"):
        probe(tmp_path / "empty.mp4")
    cv2.imwrite(str(tmp_path / "still.png"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(VideoError, match="still image"):
        probe(tmp_path / "still.png")


def test_zero_frame_video(tmp_path):
    p = write_video(tmp_path / "zero.avi", 0)
    with pytest.raises(VideoError, match="0 frames"):
        probe(p)


def test_absurd_size(tmp_path):
    p = write_video(tmp_path / "wide.avi", 2, size=(4160, 16))
    with pytest.raises(VideoError, match=r"4160x16 is too large: at most 4096 px on a side"):
        probe(p)
    small = write_video(tmp_path / "small.avi", 2, size=(64, 48))
    with pytest.raises(VideoError, match=r"64x48 = 3072 pixels exceeds the pixel budget of 1000 pixels"):
        probe(small, max_pixels=1000)
    with pytest.raises(VideoError, match="pixel budget"):
        iter_frames(small, max_pixels=1000)


def test_too_long(tmp_path):
    p = write_video(tmp_path / "long.avi", int(MAX_SECONDS * 30) + 30, size=(16, 16))
    with pytest.raises(VideoError, match=r"61\.00 s long .*the maximum is 60 s"):
        probe(p)
    assert probe(p, max_seconds=None).frame_count == 1830
    short = write_video(tmp_path / "short.avi", 45, size=(16, 16))
    with pytest.raises(VideoError, match=r"1\.50 s long .*the maximum is 1 s"):
        iter_frames(short, max_seconds=1)


@pytest.mark.parametrize("fps", [1000.0, 0.5])
def test_absurd_fps(tmp_path, fps):
    p = write_video(tmp_path / "fps.avi", 3, size=(16, 16), fps=fps)
    with pytest.raises(VideoError, match=f"absurd frame rate {fps:g} fps"):
        probe(p)


@pytest.mark.parametrize("stride", [0, -2, 1.5, "2", True, None])
def test_bad_stride(clip10, stride):
    with pytest.raises(VideoError, match="stride must be a positive integer"):
        iter_frames(clip10, stride=stride)  # raised at the call, not lazily


def test_stride_larger_than_video(clip10):
    with pytest.raises(VideoError, match=r"stride 11 is larger than the video's 10 frames"):
        iter_frames(clip10, stride=11)
    assert [i for i, _ in iter_frames(clip10, stride=10)] == [0]


def test_bad_range(clip10):
    with pytest.raises(VideoError, match="start frame 10 is outside"):
        iter_frames(clip10, start=10)
    with pytest.raises(VideoError, match=r"must be in \[0, 9\]"):
        iter_frames(clip10, frames=[3, 12])


def test_unreadable_frame_midway(tmp_path):
    full = write_video(tmp_path / "full.avi", 60, size=(64, 64))
    data = full.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 2])  # the header still claims 60 frames
    info = probe(cut)
    assert info.frame_count == 60
    seen = []
    with pytest.raises(VideoError, match=r"frame \d+ cannot be read \(the video reports 60 frames\): "
                                         r"the file is truncated or corrupt") as exc:
        for i, _ in iter_frames(cut):
            seen.append(i)
    bad = int(str(exc.value).split("frame ")[1].split()[0])
    assert 5 < bad < 55 and seen == list(range(bad))  # names the first frame that failed
