"""`make bench`: the whole product call, video -> BVH, per stage, on 2 threads (torch-free).

A 10 s, 30 fps, 854x480 clip is rendered by the project's own code (the procedural figure of
:mod:`anyact_runtime.testing.synthetic`) into a temporary folder; then, for each extraction path
(tracking from keypoints on frame 0; the learned human head when models/vfe ships it), the
stages are timed one by one: video feature extraction (probe + decoding + tracking or the head
on every frame), text encoding, the cue-guided sampling loop (three rows u/t/tc), decoding to
features and the skeleton, BVH writing; then the same work as ONE ``generate(video=...)`` call,
which is the number held against the target (<= 5 s). Each figure is the best of ``--repeats``.

    python -m anyact_export.bench_e2e [--seconds 10] [--repeats 2] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np


def _best(fn, repeats):
    best, out = np.inf, None
    for _ in range(max(1, repeats)):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def bench(seconds: float = 10.0, fps: float = 30.0, size=(854, 480), repeats: int = 2, threads: int = 2) -> dict:
    import cv2

    from anyact_runtime.errors import AnyActError
    from anyact_runtime.generation.generator import SampleOptions, default_generator, generate
    from anyact_runtime.motion.features import FPS, features_to_motion
    from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
    from anyact_runtime.testing.synthetic import fit_camera, procedural_figure, render_clip
    from anyact_runtime.vfe.heads import HeadError, KeypointHead
    from anyact_runtime.vfe.router import extract_cue

    cv2.setNumThreads(threads)
    text = "a person does jumping jacks"
    frames = int(round(seconds * fps))
    gen = default_generator()
    gen.text_vector("warm up")
    res = {"clip": {"frames": frames, "fps": fps, "size": list(size)}, "threads": threads, "paths": {}}
    with tempfile.TemporaryDirectory(prefix="anyact_bench_e2e_") as tmp:
        joints = procedural_figure(frames, fps, seed=0)
        clip = render_clip(joints, Path(tmp) / "clip.mp4", camera=fit_camera(joints, size, fill=1.0), fps=fps, size=size)
        kp = {"frame": 0, "points": {n: list(clip.point(0, n)) for j, n in enumerate(CUE_JOINT_NAMES) if clip.visible[0, j]}}
        paths = {"track": {"keypoints": kp, "path": "auto"}}
        try:
            KeypointHead("human")
            paths["human head"] = {"keypoints": None, "path": "human"}
        except HeadError as e:
            res["heads"] = f"skipped: {e}"
        track_cue = None
        for name, kw in paths.items():
            try:
                t_vfe, (cue, _) = _best(lambda kw=kw: extract_cue(clip.path, kw["keypoints"], path=kw["path"]), repeats)
            except AnyActError as e:
                # the head ran on every frame but found no root on this (OpenCV-drawn) figure:
                # time the head stage alone and generate from the tracked cue
                from anyact_runtime.vfe.heads import detect_clip
                from anyact_runtime.vfe.video import iter_frames
                head = KeypointHead(kw["path"])
                t_vfe, _ = _best(lambda head=head: detect_clip(head, (f for _, f in iter_frames(clip.path)), fps), repeats)
                res.setdefault("notes", []).append(f"{name}: {str(e).split(':')[1].strip()} (head stage timed "
                                                   f"alone; generation from the tracked cue)")
                cue, kw = track_cue, {"keypoints": kp, "path": "auto"}
            track_cue = track_cue or cue
            t_text, vec = _best(lambda: gen.text_vector(text), repeats)
            feat = gen.cue_features(cue)
            opts = SampleOptions()
            t_loop, tokens = _best(lambda vec=vec, feat=feat, opts=opts:
                                   gen.sample_tokens_cue(vec, feat, np.random.default_rng(0).random, opts), repeats)
            t_dec, motion = _best(lambda tokens=tokens: features_to_motion(gen.decode(tokens), FPS), repeats)
            out = Path(tmp) / "out.bvh"
            t_bvh, _ = _best(lambda motion=motion, out=out: motion.save_bvh(out), repeats)
            t_call, m2 = _best(lambda kw=kw: generate(text=text, video=clip.path, keypoints=kw["keypoints"],
                                                      extract=kw["path"]), repeats)
            r = {"video_feature_extraction_s": t_vfe, "text_encoding_s": t_text, "cue_guided_sampling_s": t_loop,
                 "decode_s": t_dec, "bvh_write_s": t_bvh, "sum_of_stages_s": t_vfe + t_text + t_loop + t_dec + t_bvh,
                 "generate_call_s": t_call, "motion_frames": m2.num_frames, "target_s": 5.0}
            res["paths"][name] = r
            print(f"[{name}] {frames} frames {size[0]}x{size[1]} @ {fps:g} fps, {threads} threads, best of {repeats}")
            for k, v in r.items():
                if k.endswith("_s") and k != "target_s":
                    print(f"  {k:28s} {v * 1000:9.1f} ms")
            print(f"  generate(video=...) {t_call:.2f} s against the target <= 5 s: "
                  f"{'met' if t_call <= 5 else 'MISSED'}")
        for note in res.get("notes", []):
            print("  note:", note)
        # previews of the last motion, 480x360, per frame, each backend
        from anyact_runtime.render.preview import render
        res["preview_ms_per_frame"] = {}
        for backend in ("opencv", "pyrender"):
            try:
                t, r = _best(lambda backend=backend: render(m2, Path(tmp) / f"p_{backend}.mp4", backend=backend), 1)
            except Exception as e:  # no GL context here: say so, keep going
                res["preview_ms_per_frame"][backend] = f"unavailable: {e}"
                continue
            res["preview_ms_per_frame"][backend] = round(1000 * t / r["frames"], 1)
            print(f"[preview] {backend}: {1000 * t / r['frames']:.1f} ms per 480x360 frame "
                  f"({r['frames']} frames, setup included)")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    res = bench(args.seconds, repeats=args.repeats)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
