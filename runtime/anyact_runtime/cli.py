"""The `anyact` command line.

Exit codes: 0 success; 2 bad input (the message names what is wrong); 1 unexpected failure.
"""
from __future__ import annotations

import argparse
import io
import json
import sys
import tarfile
from pathlib import Path

import numpy as np

from .errors import AnyActError

DEMO_ARCHIVE = "data/mocap/bandai-namco/bandai-namco-research-motiondataset-1.tar.xz"
DEMO_TAKE = "dataset-1_walk_normal_001.bvh"


def cmd_metrics(args) -> dict:
    from .cue import Cue, normalized
    from .features import FPS
    from .metrics import compute_metrics
    from .motion import Motion

    motion = Motion.load_bvh(args.motion).resample(FPS)
    cue_joints = cue_mask = None
    if args.cue:
        cue_joints, cue_mask = normalized(Cue.load(args.cue))
        if len(cue_joints) != motion.num_frames:
            raise AnyActError(f"{args.cue}: the cue has {len(cue_joints)} frames at {FPS:g} fps but "
                              f"{args.motion} has {motion.num_frames}: JD needs the motion generated for this cue")
    return compute_metrics(motion.joints(), FPS, cue_joints, cue_mask)


DEMO_PROMPT = "a person walks forward"


def cmd_demo(args) -> dict:
    """The main job on the project's own default input (no ../shared needed): text -> BVH."""
    from .features import FPS
    from .generator import generate
    from .metrics import compute_metrics

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    motion = generate(text=DEMO_PROMPT, seconds=6.0, seed=0)
    path = out / "demo.bvh"
    motion.save_bvh(path)
    return {"prompt": DEMO_PROMPT, "seconds": motion.seconds, "frames": motion.num_frames, "written": str(path),
            "metrics": compute_metrics(motion.joints(), FPS)}


def cmd_roundtrip(args) -> dict:
    """The BVH round trip on one take read from ../shared (features decode exactly)."""
    from .bvh import parse_bvh
    from .features import FPS, features_to_motion, motion_start, motion_to_features
    from .motion import Motion

    archive = Path(args.shared) / DEMO_ARCHIVE
    if not archive.exists():
        raise AnyActError(f"{archive} not found: the demo reads one mocap take from ../shared (pass --shared)")
    with tarfile.open(archive, "r:xz") as tf:
        member = next((m for m in tf.getmembers() if m.name.endswith("/" + DEMO_TAKE)), None)
        if member is None:
            raise AnyActError(f"{archive} has no take {DEMO_TAKE}")
        text = io.TextIOWrapper(tf.extractfile(member), encoding="utf-8").read()
    src = Motion.from_bvh_data(parse_bvh(text, DEMO_TAKE), DEMO_TAKE).resample(FPS)
    feats = motion_to_features(src).astype(np.float32)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    back = features_to_motion(feats, FPS, start=motion_start(src))
    path = out / "roundtrip.bvh"
    back.save_bvh(path)
    again = Motion.load_bvh(path)
    err = float(np.abs(again.joints() - src.joints()).max())
    return {"take": DEMO_TAKE, "frames": src.num_frames, "fps": FPS, "feature_dim": int(feats.shape[1]),
            "max_joint_error_mm": round(err * 1000, 6), "written": str(path)}


def cmd_generate(args) -> dict:
    from .generator import generate

    text = None if args.unconditional else args.text
    if text is None and not args.unconditional:
        raise AnyActError("give --text \"...\" (or --unconditional to generate without text)")
    path = None
    if args.path:
        try:
            path = [[float(v) for v in p.split(",")] for p in args.path.split(";") if p.strip()]
        except ValueError:
            raise AnyActError(f"--path must look like \"x,z;x,z;...\" in metres, got {args.path!r}") from None
    motion = generate(text=text, seconds=args.seconds, seed=args.seed, cue=args.cue, steps=args.steps,
                      cond_scale=args.cond_scale, cue_scale=args.cue_scale, temperature=args.temperature,
                      jump_height=args.jump_height, arm_spread=args.arm_spread, path=path)
    motion.save_bvh(args.output)
    return {"output": str(args.output), "frames": motion.num_frames, "fps": motion.fps, "seconds": round(motion.seconds, 3),
            "text": text, "seed": args.seed, "cue": args.cue}


def cmd_cue(args) -> dict:
    """Video (+ user keypoints) -> cue .npz by path A (tracking). The learned keypoint heads and
    the router are not built yet, so --keypoints is required for now."""
    from .tracking import track_keypoints

    if not args.keypoints:
        raise AnyActError("--keypoints KP.json is required: click any of the 10 joints on one frame "
                          "(schema: docs/keypoints.md); automatic keypoint heads are not available yet")
    cue, stats = track_keypoints(args.video, args.keypoints, stride=args.stride, return_stats=True)
    cue.save(args.output)
    from .skeleton import CUE_JOINT_NAMES
    res = {"output": str(args.output), "frames": cue.num_frames, "fps": cue.fps, "size": list(cue.size),
           "valid_share": {n: round(float(v), 3) for n, v in zip(CUE_JOINT_NAMES, cue.mask.mean(0))},
           "tracking_fps": round(float(stats.fps), 1)}
    if args.overlay:
        from .overlay import write_overlay
        res["overlay"] = str(write_overlay(args.video, cue, args.overlay, stride=args.stride))
    return res


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="anyact", description="AnyAct: any character's video -> a 3D human performance (BVH).",
                                 epilog="example:  anyact generate --text \"a person walks forward\" --seconds 4 --seed 0 -o walk.bvh")
    sub = ap.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", help="text -> motion BVH")
    g.add_argument("--text", help="the prompt, e.g. \"a person walks forward\"")
    g.add_argument("--unconditional", action="store_true", help="generate without text (explicit)")
    g.add_argument("--seconds", type=float, default=None, help="length in seconds (default: estimated from the text; max 10)")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--steps", type=int, default=10, help="masked decoding steps")
    g.add_argument("--cue", default=None, help="a cue .npz (from `anyact cue` or your own): the motion reenacts it; its length sets the motion's")
    g.add_argument("--cond-scale", type=float, default=4.0, help="text guidance scale")
    g.add_argument("--cue-scale", type=float, default=2.0, help="cue guidance scale (with --cue)")
    g.add_argument("--temperature", type=float, default=1.0)
    g.add_argument("--jump-height", type=float, default=None, help="edit: scale the root's height above the ground (factor)")
    g.add_argument("--arm-spread", type=float, default=None, help="edit: rotate both shoulders outward (degrees)")
    g.add_argument("--path", default=None, help="edit: planar waypoints \"x,z;x,z;...\" (m) the root follows (post-hoc)")
    g.add_argument("-o", "--output", required=True, help="output .bvh")
    g.set_defaults(func=cmd_generate)
    c = sub.add_parser("cue", help="video + clicked keypoints -> tracked sparse 2D cue (.npz)")
    c.add_argument("--video", required=True)
    c.add_argument("--keypoints", help="keypoint JSON (docs/keypoints.md)")
    c.add_argument("--stride", type=int, default=1, help="use every n-th frame")
    c.add_argument("--overlay", help="also write the video with the tracked points drawn on it")
    c.add_argument("-o", "--output", required=True, help="output cue .npz")
    c.set_defaults(func=cmd_cue)
    m = sub.add_parser("metrics", help="print motion metrics (and JD-Min against a cue) as one JSON object")
    m.add_argument("motion", help="a BVH file on the canonical skeleton")
    m.add_argument("--cue", help="a cue .npz (joints, mask, fps, size)")
    m.set_defaults(func=cmd_metrics)
    d = sub.add_parser("demo", help="run the main job on the shipped default input")
    d.add_argument("-o", "--output", default="demo_out")
    d.set_defaults(func=cmd_demo)
    r = sub.add_parser("roundtrip", help="BVH -> features -> BVH on one mocap take from ../shared")
    r.add_argument("--shared", default="../shared")
    r.add_argument("-o", "--output", default="demo_out")
    r.set_defaults(func=cmd_roundtrip)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result = args.func(args)
    except (AnyActError, ValueError) as e:  # bad input: the message names what is wrong
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # e.g. an output path that cannot be written
        print(f"error: {e.filename or ''}: {e.strerror or e}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
