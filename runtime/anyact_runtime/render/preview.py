"""Motion previews: a :class:`~anyact_runtime.motion.motion.Motion` as a shaded body on a ground plane.

:func:`render` (also :meth:`Motion.render <anyact_runtime.motion.motion.Motion.render>`) writes a short
video (``.mp4``; ``.avi`` with MJPG where mp4v is missing) or a ``.gif`` of the motion:

* the body is a set of capsules on the 22-joint skeleton (head a sphere with a small "nose"
  showing where the face points); left limbs in warm, right limbs in cool colours, the same hues
  the cue overlay uses (left arm amber, right arm blue, left leg green, right leg magenta);
* a checkered ground at y = 0 with soft contact shadows under the feet (dark when a foot is
  planted, fading as it lifts) and under the pelvis;
* a following camera: a fixed offset (in front of the character's mean facing, 30 degrees to
  its left, 15 degrees above) from the hips track smoothed over ~0.3 s (Gaussian), so it does not shake;
  its distance is chosen once so that the whole motion stays inside the frame.

Two backends draw the same scene with the same camera (same framing):

* ``"pyrender"``: the body as capsule meshes (trimesh) lit by a directional light + ambient,
  offscreen OpenGL (OSMesa when there is no display), one renderer for all frames, only node
  poses change per frame; it is composited over the ground below;
* ``"opencv"``: a painter's-algorithm drawing (capsules as thick shaded lines ordered by depth)
  for installs without pyrender / PyOpenGL / OSMesa. ``backend="auto"`` uses pyrender when a GL
  context can be made and falls back to OpenCV otherwise, warning once per process.

The ground (the y = 0 plane in the same camera, checkered, fading to its mean colour towards the
horizon) and its blob shadows are computed per pixel and shared by both backends.

With ``video`` the output is side by side: the input clip (letterboxed, with the cue drawn by
:func:`anyact_runtime.render.overlay.draw_cue_frame` when ``cue`` is given) on the left, the body on the
right, time-aligned: output frame ``k`` is at ``t = k / fps``; the motion is sampled at
``t * motion.fps`` (linear interpolation), the clip shows frame ``round(t * video_fps)`` and the
cue frame ``round(t * video_fps / stride)`` (cue frame ``c`` is video frame ``c * stride``, as
for ``anyact cue --stride``), all clamped to their last frame. The output lasts as long as the
motion.

pyrender, trimesh, PyOpenGL and Pillow are imported lazily: the runtime needs only numpy and
OpenCV.
"""
from __future__ import annotations

import logging
import math
import numbers
import os
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np

from ..errors import AnyActError
from .backends import OpenCVBody, PyrenderBody
from .scene import BONES, FollowCamera, body_points, label, sample_points

__all__ = ["PreviewError", "render", "SUFFIXES", "BACKENDS"]

log = logging.getLogger(__name__)

SUFFIXES = (".mp4", ".avi", ".gif")
BACKENDS = ("auto", "pyrender", "opencv")

_fallback_warned = False


class PreviewError(AnyActError):
    """A preview that cannot be made; the message names what is wrong."""


# ----------------------------------------------------------------------------------------------
# output writers
# ----------------------------------------------------------------------------------------------

def _write_video(path: Path, frames: Iterator[np.ndarray], fps: float, size: tuple[int, int]) -> Path:
    from .writers import open_writer

    writer, actual = open_writer(path, fps, size)
    try:
        for img in frames:
            writer.write(img)
    finally:
        writer.release()
    return actual


def _gif_durations(n: int, fps: float) -> list[int]:
    """Per-frame durations in ms, multiples of 10 (GIF stores centiseconds) without drift."""
    edges = np.round(np.arange(n + 1) / fps * 100).astype(int) * 10
    return [max(10, int(v)) for v in np.diff(edges)]


def _write_gif(path: Path, frames: Iterator[np.ndarray], fps: float, n: int) -> Path:
    try:
        from PIL import Image
    except ImportError:
        Image = None
    durations = _gif_durations(n, fps)
    if Image is not None:
        def pal(img):
            rgb = Image.fromarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
            return rgb.quantize(colors=255, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)

        it = iter(frames)
        first = pal(next(it))
        first.save(path, save_all=True, append_images=(pal(f) for f in it), duration=durations,
                   loop=0, optimize=False, disposal=1)
        return path
    try:
        import imageio
    except ImportError:
        raise PreviewError(f"{path}: writing a .gif needs Pillow or imageio; install one "
                           f"(`pip install pillow`), or write .mp4 instead") from None
    # Without Pillow, imageio writes GIFs through one of its other plugins (e.g. imageio-ffmpeg),
    # whose timing options differ: try fps, then the plugin's defaults.
    try:
        try:
            writer = imageio.get_writer(str(path), mode="I", fps=fps)
        except TypeError:
            writer = imageio.get_writer(str(path), mode="I")
    except Exception as exc:
        raise PreviewError(f"{path}: imageio cannot write a .gif here ({type(exc).__name__}: {exc}); "
                           f"install Pillow (`pip install pillow`), or write .mp4 instead") from exc
    with writer:
        for img in frames:
            writer.append_data(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    return path


# ----------------------------------------------------------------------------------------------
# the clip panel
# ----------------------------------------------------------------------------------------------

def _nearest(x: np.ndarray) -> np.ndarray:
    return np.floor(x + 0.5 + 1e-9).astype(int)


class _ClipPanel:
    """Streams the clip frames needed by the output times and draws the cue on them."""

    def __init__(self, video, cue, times: np.ndarray, stride: int, size: tuple[int, int]):
        from ..cue.cue import Cue, CueError
        from ..vfe.video import VideoError, iter_frames, probe

        try:
            self.info = probe(video)
        except VideoError:
            raise
        except Exception as exc:  # pragma: no cover - OpenCV oddities
            raise PreviewError(f"{video}: cannot read the video ({type(exc).__name__}: {exc})") from exc
        info = self.info
        self.size = size
        self.idx = np.minimum(_nearest(times * info.fps), info.frame_count - 1)
        self.cue = None
        if cue is not None:
            if isinstance(cue, (str, os.PathLike)):
                cue = Cue.load(cue)
            if not isinstance(cue, Cue):
                raise PreviewError(f"cue must be a Cue or the path of a cue .npz, got {type(cue).__name__}")
            want = info.fps / stride
            if abs(cue.fps - want) > 0.01 * want:
                hint = info.fps / cue.fps
                raise CueError(f"the cue's fps ({cue.fps:g}) does not match the video's fps / stride "
                               f"({info.fps:g} / {stride} = {want:g}); pass the stride the cue was "
                               f"tracked with (stride={round(hint)}?)")
            self.cue = cue
            self.cue_idx = np.minimum(_nearest(times * info.fps / stride), cue.num_frames - 1)
            self.cue_scale = np.array([info.width / cue.size[0], info.height / cue.size[1]])
        # letterbox
        w, h = size
        s = min(w / info.width, h / info.height)
        self.scale = s
        self.dw, self.dh = max(1, int(round(info.width * s))), max(1, int(round(info.height * s)))
        self.ox, self.oy = (w - self.dw) // 2, (h - self.dh) // 2
        self.stream = iter_frames(video, frames=np.unique(self.idx).tolist(), info=info)
        self.cur_index, self.cur = -1, None

    def frame(self, k: int) -> np.ndarray:
        want = int(self.idx[k])
        while self.cur_index < want:
            try:
                self.cur_index, self.cur = next(self.stream)
            except StopIteration:  # the container over-reported its count: hold the last frame
                self.cur_index = want
                break
        w, h = self.size
        panel = np.zeros((h, w, 3), np.uint8)
        if self.cur is not None:
            interp = cv2.INTER_AREA if self.scale < 1 else cv2.INTER_LINEAR
            panel[self.oy:self.oy + self.dh, self.ox:self.ox + self.dw] = cv2.resize(self.cur, (self.dw, self.dh),
                                                                                   interpolation=interp)
        if self.cue is not None:
            from .overlay import draw_cue_frame

            c = int(self.cue_idx[k])
            pix = self.cue.joints[c] * self.cue_scale * self.scale + [self.ox, self.oy]
            panel = draw_cue_frame(panel, pix, self.cue.mask[c])
        return panel


# ----------------------------------------------------------------------------------------------
# render
# ----------------------------------------------------------------------------------------------

def _check_size(size) -> tuple[int, int]:
    try:
        items = tuple(size)
    except TypeError:
        items = ()
    ok = len(items) == 2 and all(isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_))
                                 and 16 <= v <= 4096 for v in items)
    if not ok:
        raise PreviewError(f"size must be (width, height), two ints in [16, 4096], got {size!r}")
    return int(items[0]), int(items[1])


def _make_backend(backend: str, camera: FollowCamera, lengths: np.ndarray, points: np.ndarray):
    """(drawer, warning or None)."""
    global _fallback_warned
    if backend == "opencv":
        return OpenCVBody(camera, lengths), None
    try:
        return PyrenderBody(camera, lengths, points), None
    except Exception as exc:  # ImportError, OSError, RuntimeError, GL errors: no GL context
        reason = f"{type(exc).__name__}: {exc}".strip()
        if backend == "pyrender":
            raise PreviewError(f"backend='pyrender' cannot render ({reason}); install pyrender and "
                               f"PyOpenGL (`pip install pyrender`) and OSMesa (`apt install libosmesa6`), "
                               f"or use backend='opencv'") from exc
        msg = (f"motion preview: pyrender unavailable ({reason}); drawing with OpenCV instead "
               f"(install pyrender + PyOpenGL and OSMesa for shaded previews)")
        if not _fallback_warned:
            _fallback_warned = True
            warnings.warn(msg, RuntimeWarning, stacklevel=3)
        else:
            log.debug(msg)
        return OpenCVBody(camera, lengths), msg


def render(motion, path, *, video=None, cue=None, size=(480, 360), backend="auto", fps=None,
           stride=1, progress: Callable[[int], object] | None = None) -> dict:
    """Writes path (.mp4/.avi/.gif). video: the input clip path (side by side; cue: a Cue or .npz path to overlay).
    backend: "auto" | "pyrender" | "opencv". Returns {"path", "backend", "frames", "size", "fps", "warning"?}.

    ``size``: (width, height) of one panel (with ``video`` the output is two panels wide;
    rounded down to even numbers for .mp4/.avi);
    ``fps``: output frame rate (default: the motion's); ``stride``: the cue's stride (cue frame c
    is video frame c * stride); ``progress``: called with 1 after each frame. ``path`` is the file
    requested; an .mp4 falls back to MJPG .avi where mp4v is not available, and the returned
    ``path`` is the file written. See the module docstring for the time alignment.
    """
    from ..motion.motion import Motion

    if not isinstance(motion, Motion):
        raise PreviewError(f"render needs an anyact_runtime.motion.motion.Motion, got {type(motion).__name__}")
    rot = np.asarray(motion.rotations)
    if rot.ndim != 4 or rot.shape[0] < 1 or np.asarray(motion.root_positions).shape[0] != rot.shape[0]:
        raise PreviewError(f"the motion is empty or malformed (rotations {rot.shape}, root_positions "
                           f"{np.asarray(motion.root_positions).shape}); nothing to render")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise PreviewError(f"{path}: unsupported output extension {path.suffix or '(none)'!r}; "
                           f"use one of {', '.join(SUFFIXES)}")
    if not path.parent.is_dir():
        raise PreviewError(f"{path}: the output folder {path.parent} does not exist")
    if backend not in BACKENDS:
        raise PreviewError(f"backend must be one of {BACKENDS}, got {backend!r}")
    w, h = _check_size(size)
    if suffix != ".gif":  # video codecs want even sizes (mp4v silently crops odd ones)
        w, h = w - w % 2, h - h % 2
    if fps is None:
        fps = motion.fps
    if isinstance(fps, (bool, np.bool_)) or not isinstance(fps, numbers.Real) or not (math.isfinite(fps) and 0 < fps <= 240):
        raise PreviewError(f"fps must be a number in (0, 240], got {fps!r}")
    fps = float(fps)
    if isinstance(stride, (bool, np.bool_)) or not isinstance(stride, numbers.Integral) or stride < 1:
        raise PreviewError(f"stride must be a positive int (the cue's video stride), got {stride!r}")
    if progress is not None and not callable(progress):
        raise PreviewError(f"progress must be callable (called with 1 per frame), got {type(progress).__name__}")
    if cue is not None and video is None:
        raise PreviewError("a cue is drawn on its video: pass video= together with cue=")

    n = max(1, int(round(motion.num_frames / motion.fps * fps)))
    times = np.arange(n) / fps
    pts_all = body_points(motion)
    pts = sample_points(pts_all, motion.fps, times)
    clip = _ClipPanel(video, cue, times, int(stride), (w, h)) if video is not None else None
    camera = FollowCamera(pts, fps, (w, h))
    lengths = np.array([np.median(np.linalg.norm(pts_all[:, b] - pts_all[:, a], axis=1)) for _, a, b, _, _ in BONES])
    drawer, warning = _make_backend(backend, camera, lengths, pts)
    out_size = (2 * w, h) if clip is not None else (w, h)

    def frames() -> Iterator[np.ndarray]:
        for k in range(n):
            img = drawer.draw(k, pts[k])
            label(img, f"{times[k]:.2f} s")
            if clip is not None:
                img = np.concatenate([clip.frame(k), img], axis=1)
            yield img
            if progress is not None:
                progress(1)

    try:
        if suffix == ".gif":
            actual = _write_gif(path, frames(), fps, n)
        else:
            actual = _write_video(path, frames(), fps, out_size)
    finally:
        drawer.close()
    res = {"path": str(actual), "backend": drawer.name, "frames": n, "size": list(out_size), "fps": fps}
    if warning:
        res["warning"] = warning
    return res
