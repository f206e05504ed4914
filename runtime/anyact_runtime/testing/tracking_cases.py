"""Hard synthetic tracking cases with known tracks, built on :mod:`anyact_runtime.testing.synthetic`.

Each case renders the procedural figure (:func:`~anyact_runtime.testing.synthetic.procedural_figure`)
and returns the :class:`~anyact_runtime.testing.synthetic.SyntheticClip` (ground truth: projected cue
joints, ``visible``, ``in_frame``):

* ``fast``: jumping jacks at 1.6 Hz, arms up to 170 degrees: wrists move ~20-30 px a frame;
* ``dark``: dark, nearly uniform footage (gamma 2.2 darkening to about a third, a 2 px blur,
  then sensor noise): little texture anywhere;
* ``blur``: real motion blur: rendered at 5x the frame rate and every 5 sub-frames averaged
  (ground truth: the middle sub-frame), at 1.2 Hz;
* ``crossing``: the figure filmed from 65 degrees to its side, so the near arm and leg sweep
  across the far ones (the far joints are hidden while covered).

Used by ``tests/test_tracking.py`` and ``python -m anyact_export.eval_tracking``.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..render.writers import open_writer
from .synthetic import SyntheticClip, fit_camera, procedural_figure, render_clip

CASES = ("fast", "dark", "blur", "crossing")
FPS = 30.0
SIZE = (640, 360)


def _rewrite(clip: SyntheticClip, fn, seed: int = 0) -> SyntheticClip:
    cap = cv2.VideoCapture(str(clip.path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    rng = np.random.default_rng(seed)
    out = clip.path.with_name(clip.path.stem + "_x" + clip.path.suffix)
    writer, out = open_writer(out, clip.fps, clip.size)
    for f in frames:
        writer.write(fn(f, rng))
    writer.release()
    clip.path.unlink()
    clip.path = out
    return clip


def hard_case(name: str, path: str | Path, frames: int = 60, seed: int = 0) -> SyntheticClip:
    """Render the hard case ``name`` (one of :data:`CASES`) to ``path``; ``frames`` at 30 fps."""
    path = Path(path)
    if name == "fast":
        j = procedural_figure(frames, FPS, rate_hz=1.6, arm_max_deg=170.0, seed=seed)
        return render_clip(j, path, camera=fit_camera(j, SIZE), fps=FPS, size=SIZE, seed=seed)
    if name == "dark":
        j = procedural_figure(frames, FPS, rate_hz=0.6, seed=seed)
        clip = render_clip(j, path, camera=fit_camera(j, SIZE), fps=FPS, size=SIZE, seed=seed, noise_sigma=0.0)

        def dark(f, rng):
            g = (f.astype(np.float32) / 255.0) ** 2.2 * 255.0 * 0.9
            g = cv2.GaussianBlur(g, (0, 0), 2.0) + rng.normal(0.0, 2.0, g.shape)
            return np.clip(g, 0, 255).astype(np.uint8)
        return _rewrite(clip, dark, seed)
    if name == "blur":
        sub = 5
        j = procedural_figure(frames * sub, FPS * sub, rate_hz=1.2, arm_max_deg=165.0, seed=seed)
        cam = fit_camera(j, SIZE)
        hi = render_clip(j, path.with_name(path.stem + "_hi.avi"), camera=cam, fps=FPS * sub, size=SIZE, seed=seed)
        cap = cv2.VideoCapture(str(hi.path))
        writer, out = open_writer(path, FPS, SIZE)
        acc, k = None, 0
        while True:
            ok, f = cap.read()
            if not ok:
                break
            acc = f.astype(np.float32) if acc is None else acc + f
            k += 1
            if k == sub:
                writer.write(np.clip(acc / sub + 0.5, 0, 255).astype(np.uint8))
                acc, k = None, 0
        cap.release()
        writer.release()
        hi.path.unlink()
        mid = np.arange(frames) * sub + sub // 2
        return SyntheticClip(path=out, joints=hi.joints[mid], visible=hi.visible[mid], in_frame=hi.in_frame[mid],
                             joints22=hi.joints22[mid], fps=FPS, size=SIZE, camera=cam)
    if name == "crossing":
        j = procedural_figure(frames, FPS, rate_hz=0.8, yaw_deg=5.0, seed=seed)
        return render_clip(j, path, camera=fit_camera(j, SIZE, yaw_deg=65.0), fps=FPS, size=SIZE, seed=seed)
    raise ValueError(f"unknown hard case {name!r}; expected one of {CASES}")
