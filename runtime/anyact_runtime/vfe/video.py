"""Video input: probe a clip and stream its frames with OpenCV (FFmpeg backend).

AnyAct only ever needs a *short* clip of a character. This module opens it, checks that it is
something the rest of the pipeline can work with, and streams frames one at a time (the video
is never held in memory).

* :func:`probe` -> :class:`VideoInfo` (path, fps from the file, frame count, width, height,
  duration). It decodes the first frame, so a file that opens but cannot be decoded fails here.
* :func:`iter_frames` yields ``(index, frame)`` with ``frame`` a BGR ``uint8`` ``(H, W, 3)``
  array; ``index`` is the frame's index in the file (0-based). Skipped frames (``stride``) are
  grabbed, not converted.

Limits (all overridable per call; every violation raises :class:`VideoError`, a
:class:`~anyact_runtime.errors.AnyActError`, whose message names the file, the problem and the
limit):

* :data:`MAX_SIDE` = 4096 px on either side, :data:`MAX_PIXELS` = 4096 x 2160 pixels per frame;
* :data:`MAX_SECONDS` = 60 s of video;
* fps in [:data:`MIN_FPS`, :data:`MAX_FPS`] = [1, 480];
* ``stride``: an int in [1, frame_count].

Frame count: the container's count is used when it reports one; when it does not (some raw
streams), the frames are counted by grabbing them (bounded by the duration limit). A read
failure before the reported count raises ``VideoError`` naming the frame ("truncated or
corrupt"), except in the last :data:`COUNT_SLACK` (1 %, at least 2 frames) of the clip, where
containers that estimate their count from the duration may overshoot: the stream then just ends.
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import AnyActError

__all__ = [
    "MAX_SIDE", "MAX_PIXELS", "MAX_SECONDS", "MIN_FPS", "MAX_FPS", "COUNT_SLACK",
    "VideoError", "VideoInfo", "probe", "iter_frames", "check_stride",
]

MAX_SIDE = 4096
MAX_PIXELS = 4096 * 2160
MAX_SECONDS = 60.0
MIN_FPS = 1.0
MAX_FPS = 480.0
COUNT_SLACK = 0.01  # share of the reported frame count that may be missing at the very end
_MIN_SLACK_FRAMES = 2
_MAX_REPORTED_COUNT = 10_000_000  # anything above is "not reported" (OpenCV returns garbage)
_IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm",
                   ".exr", ".jp2", ".heic"}


class VideoError(AnyActError):
    """A video file that cannot be used; the message names the file and what is wrong."""


@dataclass(frozen=True)
class VideoInfo:
    """What :func:`probe` found out about a clip.

    ``fps`` is the frame rate stored in the file; ``frame_count`` the number of frames (from the
    container, or counted when it reports none: ``count_source`` says which); ``width`` x
    ``height`` the size of the decoded frames in pixels (after OpenCV's automatic rotation);
    ``duration`` = ``frame_count / fps`` seconds.
    """

    path: Path
    fps: float
    frame_count: int
    width: int
    height: int
    codec: str = ""
    count_source: str = "container"

    @property
    def duration(self) -> float:
        return self.frame_count / self.fps

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return (self.width, self.height)

    def to_dict(self) -> dict:
        return {"path": str(self.path), "fps": self.fps, "frame_count": self.frame_count,
                "width": self.width, "height": self.height, "duration": self.duration,
                "codec": self.codec, "count_source": self.count_source}


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------

def _open(path: Path) -> cv2.VideoCapture:
    if not path.exists():
        raise VideoError(f"{path}: video file not found (no such file)")
    if not path.is_file():
        raise VideoError(f"{path}: not a file (is it a directory?)")
    if path.stat().st_size == 0:
        raise VideoError(f"{path}: empty file (0 bytes), not a video")
    if path.suffix.lower() in _IMAGE_SUFFIXES:
        raise VideoError(f"{path}: this is a still image ({path.suffix}), not a video; "
                         f"give a video file (.mp4, .avi, .mov, .mkv, .webm, ...)")
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if not cap.isOpened():
        cap.release()
        raise VideoError(f"{path}: cannot open as a video (not a video file, corrupt, or an "
                         f"unsupported container/codec)")
    return cap


def _check_size(path: Path, width: int, height: int, max_side: int | None,
                max_pixels: int | None) -> None:
    if width <= 0 or height <= 0:
        raise VideoError(f"{path}: the video reports no frame size ({width}x{height})")
    if max_side is not None and max(width, height) > max_side:
        raise VideoError(f"{path}: frame size {width}x{height} is too large: at most {max_side} px "
                         f"on a side is supported; downscale the video first")
    if max_pixels is not None and width * height > max_pixels:
        raise VideoError(f"{path}: frame size {width}x{height} = {width * height} pixels exceeds the "
                         f"pixel budget of {max_pixels} pixels per frame; downscale the video first")


def _fourcc(cap: cv2.VideoCapture) -> str:
    code = int(cap.get(cv2.CAP_PROP_FOURCC) or 0)
    chars = "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4))
    return chars if chars.isprintable() and chars.strip() else ""


def _slack(frame_count: int) -> int:
    return max(_MIN_SLACK_FRAMES, int(math.ceil(COUNT_SLACK * frame_count)))


def _check_limit(value, name: str, cast=float):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) \
            or value <= 0:
        raise VideoError(f"{name} must be a positive number or None, got {value!r}")
    return cast(value)


def check_stride(stride: object, frame_count: int | None = None) -> int:
    """``stride`` as an int, or :class:`VideoError` unless it is an int in [1, frame_count]."""
    if isinstance(stride, (bool, np.bool_)) or not isinstance(stride, numbers.Integral):
        raise VideoError(f"stride must be a positive integer (1 = every frame, 2 = every other "
                         f"frame, ...), got {stride!r} ({type(stride).__name__})")
    stride = int(stride)
    if stride < 1:
        raise VideoError(f"stride must be a positive integer >= 1, got {stride}")
    if frame_count is not None and stride > max(1, frame_count):
        raise VideoError(f"stride {stride} is larger than the video's {frame_count} frames; "
                         f"use a stride in [1, {frame_count}]")
    return stride


# ----------------------------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------------------------

def probe(path: str | Path, *, max_seconds: float | None = MAX_SECONDS,
          max_side: int | None = MAX_SIDE, max_pixels: int | None = MAX_PIXELS) -> VideoInfo:
    """Open ``path``, check it and return its :class:`VideoInfo`; the first frame is decoded.

    Raises :class:`VideoError` for: a missing file, a directory, an empty file, a still image,
    a file OpenCV cannot open as a video, fps missing or outside [MIN_FPS, MAX_FPS], 0 frames
    (or a first frame that cannot be decoded), frames larger than ``max_side`` px on a side or
    ``max_pixels`` pixels, a duration over ``max_seconds`` (``None`` disables a limit).
    """
    path = Path(path)
    max_seconds = _check_limit(max_seconds, "max_seconds")
    max_side = _check_limit(max_side, "max_side", int)
    max_pixels = _check_limit(max_pixels, "max_pixels", int)
    cap = _open(path)
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        if not math.isfinite(fps) or fps <= 0:
            raise VideoError(f"{path}: the video has no frame rate (fps missing or {fps}); "
                             f"re-encode it with a constant frame rate")
        if not MIN_FPS <= fps <= MAX_FPS:
            raise VideoError(f"{path}: absurd frame rate {fps:g} fps; supported: "
                             f"{MIN_FPS:g} to {MAX_FPS:g} fps")
        width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        _check_size(path, width, height, max_side, max_pixels)
        codec = _fourcc(cap)

        reported = cap.get(cv2.CAP_PROP_FRAME_COUNT)
        ok, frame = cap.read()
        if not ok or frame is None:
            if math.isfinite(reported) and reported <= 0:
                raise VideoError(f"{path}: the video has 0 frames")
            raise VideoError(f"{path}: the first frame (frame 0) cannot be decoded: the file is "
                             f"corrupt or its codec ({codec or 'unknown'}) is unsupported")
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise VideoError(f"{path}: unexpected decoded frame format {frame.shape} {frame.dtype}")
        height, width = frame.shape[:2]  # authoritative (orientation metadata is applied)
        _check_size(path, width, height, max_side, max_pixels)

        if math.isfinite(reported) and 0 < reported < _MAX_REPORTED_COUNT:
            frame_count, source = int(round(reported)), "container"
        else:
            # No usable count: count by grabbing, bounded by the duration limit.
            limit = None if max_seconds is None else int(math.floor(max_seconds * fps)) + _MIN_SLACK_FRAMES
            frame_count = 1
            while (limit is None or frame_count <= limit) and cap.grab():
                frame_count += 1
            source = "counted"
    finally:
        cap.release()

    info = VideoInfo(path=path, fps=fps, frame_count=frame_count, width=width, height=height,
                     codec=codec, count_source=source)
    if max_seconds is not None and info.duration > max_seconds + 0.5 / fps:
        at_least = "at least " if source == "counted" else ""
        raise VideoError(f"{path}: the video is {at_least}{info.duration:.2f} s long "
                         f"({frame_count} frames at {fps:g} fps); the maximum is {max_seconds:g} s: "
                         f"trim the clip")
    return info


def iter_frames(path: str | Path, stride: int = 1, *, max_seconds: float | None = MAX_SECONDS,
                max_pixels: int | None = MAX_PIXELS, max_side: int | None = MAX_SIDE,
                start: int = 0, stop: int | None = None, frames: Iterable[int] | None = None,
                info: VideoInfo | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """Stream ``(index, frame)`` pairs, ``frame`` BGR uint8 ``(H, W, 3)``, one at a time.

    Yields the frames ``start, start + stride, ...`` below ``stop`` (default: the end), or,
    if ``frames`` is given, exactly those indices (sorted, duplicates dropped; ``stride`` must
    then be 1). Only the current frame is held. The file is checked with :func:`probe` first
    (pass ``info`` to skip that); the limits are those of :func:`probe`.

    The arguments and the file are checked when ``iter_frames`` is called (not lazily on the
    first ``next``): :class:`VideoError` for a bad ``stride`` / range and the :func:`probe`
    errors; while streaming, :class:`VideoError` for a frame that cannot be read before the end
    (naming its index) or a frame whose size changes.
    """
    stride = check_stride(stride)  # type only; the range is checked once the count is known
    if info is None:
        info = probe(path, max_seconds=max_seconds, max_side=max_side, max_pixels=max_pixels)
    path = Path(path)
    n = info.frame_count
    stride = check_stride(stride, n)
    if frames is not None:
        if stride != 1:
            raise VideoError("iter_frames: give either stride or frames, not both")
        wanted = sorted({int(i) for i in frames})
        if wanted and (wanted[0] < 0 or wanted[-1] >= n):
            raise VideoError(f"{path}: requested frame indices must be in [0, {n - 1}], "
                             f"got {wanted[0]}..{wanted[-1]}")
    else:
        for name, v in (("start", start), ("stop", stop)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, numbers.Integral)):
                raise VideoError(f"iter_frames: {name} must be an int, got {v!r}")
        stop_ = n if stop is None else min(int(stop), n)
        if not 0 <= start < max(stop_, 1):
            raise VideoError(f"{path}: start frame {start} is outside the video's frames [0, {n - 1}]")
        wanted = list(range(int(start), stop_, stride))
    return _stream(path, info, wanted)


def _stream(path: Path, info: VideoInfo, wanted: list[int]) -> Iterator[tuple[int, np.ndarray]]:
    if not wanted:
        return
    cap = _open(path)
    try:
        n = info.frame_count
        k = 0  # position in `wanted`
        for index in range(wanted[-1] + 1):
            need = index == wanted[k]
            ok = cap.grab()
            frame = None
            if ok and need:
                ok, frame = cap.retrieve()
                ok = ok and frame is not None
            if not ok:
                if index >= n - _slack(n):
                    return  # the container over-estimated its count: the stream just ends
                raise VideoError(f"{path}: frame {index} cannot be read (the video reports {n} "
                                 f"frames): the file is truncated or corrupt")
            if need:
                if frame.shape[:2] != (info.height, info.width):
                    raise VideoError(f"{path}: frame {index} has size {frame.shape[1]}x{frame.shape[0]}, "
                                     f"but the video started at {info.width}x{info.height}")
                yield index, frame
                k += 1
                if k == len(wanted):
                    return
    finally:
        cap.release()
