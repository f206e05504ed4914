"""Benchmark of path A of the Versatile Feature Extractor (keypoint tracking), torch-free.

Renders a synthetic clip (default 10 s, 30 fps, 854x480: the procedural jumping-jacks figure of
:func:`anyact_runtime.testing.synthetic.procedural_figure`, or a mocap take with ``--bvh``, filmed by a
subject-following camera) into a temporary directory, gives the tracker the true joints on the
keyframes, and prints, per keyframe setting, the accuracy on the points it reports valid (median
and mean pixel error, share within 5 px, max), the share of visible joints it reports valid, how
often it reports a hidden joint, and the tracking speed: output frames per second of wall time
for the whole :func:`~anyact_runtime.vfe.tracking.track_keypoints` call (probe, decoding, both
passes), with OpenCV on ``--threads`` (2) threads.

    python -m anyact_export.bench_vfe [--seconds 10] [--bvh TAKE.bvh] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["bench_tracking", "main"]


def _keyframes(clip, frames):
    from anyact_runtime.cue.keypoints import Keyframe
    from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
    return [Keyframe(int(f), {n: clip.point(int(f), n) for j, n in enumerate(CUE_JOINT_NAMES)
                              if clip.visible[int(f), j]}) for f in frames]


def bench_tracking(seconds: float = 10.0, fps: float = 30.0, size: tuple[int, int] = (854, 480),
                   threads: int = 2, keyframe_every_s: tuple[float | None, ...] = (None, 2.5),
                   bvh: str | Path | None = None, repeats: int = 2, seed: int = 0,
                   verbose: bool = True) -> dict:
    """Render the clip, track it and return (and print) the numbers; see the module docstring.

    ``keyframe_every_s``: one run per entry, ``None`` = a single keyframe on frame 0, ``x`` = a
    keyframe every ``x`` seconds (and on the last frame). Speed is the best of ``repeats`` runs.
    """
    import cv2

    from anyact_runtime.motion.motion import Motion
    from anyact_runtime.testing.synthetic import fit_camera, procedural_figure, render_clip
    from anyact_runtime.vfe.tracking import track_keypoints

    cv2.setNumThreads(int(threads))
    frames = int(round(seconds * fps))
    if bvh is not None:
        motion = Motion.load_bvh(bvh).resample(fps)
        joints = motion.joints()[:frames]
        source = f"bvh:{Path(bvh).name}"
        camera = fit_camera(joints, size, yaw_deg=30.0, pitch_deg=10.0, follow=True)
    else:
        joints = procedural_figure(frames, fps, seed=seed)
        source = "procedural jumping jacks"
        camera = fit_camera(joints, size, fill=1.0)
    results = {"clip": {"source": source, "frames": int(joints.shape[0]), "fps": fps, "size": list(size)},
               "threads": threads, "cpu_count": os.cpu_count(), "runs": []}
    with tempfile.TemporaryDirectory(prefix="anyact_bench_vfe_") as tmp:
        t0 = time.perf_counter()
        clip = render_clip(joints, Path(tmp) / "clip.mp4", camera=camera, fps=fps, size=size, seed=seed)
        results["clip"]["render_seconds"] = round(time.perf_counter() - t0, 2)
        results["clip"]["codec_file"] = clip.path.name
        n = clip.num_frames
        for every in keyframe_every_s:
            if every is None:
                kf_frames = [0]
            else:
                step = max(1, int(round(every * fps)))
                kf_frames = sorted(set(range(0, n, step)) | {n - 1})
            kfs = _keyframes(clip, kf_frames)
            best, cue, stats = np.inf, None, None
            for _ in range(max(1, repeats)):
                t0 = time.perf_counter()
                cue, stats = track_keypoints(clip.path, kfs, return_stats=True)
                best = min(best, time.perf_counter() - t0)
            err = np.linalg.norm(cue.joints - clip.joints, axis=-1)[cue.mask]
            run = {
                "keyframes": len(kf_frames),
                "median_px": round(float(np.median(err)), 3),
                "mean_px": round(float(err.mean()), 3),
                "within_5px": round(float((err < 5).mean()), 4),
                "max_px": round(float(err.max()), 2),
                "valid_share_of_visible": round(float(cue.mask[clip.visible].mean()), 4),
                "valid_while_hidden": int((cue.mask & ~clip.visible).sum()),
                "seconds": round(best, 3),
                "fps": round(n / best, 1),
                "buffer": stats.buffer,
            }
            results["runs"].append(run)
            if verbose:
                print(f"[{source}, {n} frames {size[0]}x{size[1]} @ {fps:g} fps, {threads} threads] "
                      f"{run['keyframes']} keyframe(s): median {run['median_px']:.2f} px, "
                      f"mean {run['mean_px']:.2f} px, {100 * run['within_5px']:.1f}% within 5 px, "
                      f"max {run['max_px']:.1f} px, {100 * run['valid_share_of_visible']:.1f}% of "
                      f"visible joints valid, {run['valid_while_hidden']} valid while hidden; "
                      f"{run['fps']:.0f} fps ({run['seconds']:.2f} s)")
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--bvh", default=None, help="render this mocap take instead of the procedural figure")
    ap.add_argument("--json", default=None, help="also write the results to this file")
    args = ap.parse_args(argv)
    res = bench_tracking(seconds=args.seconds, fps=args.fps, threads=args.threads, bvh=args.bvh,
                         repeats=args.repeats)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
