"""The `anyact` command line (`anyact --help` shows a worked example).

Exit codes: 0 success; 2 bad input (the message names what is wrong); 1 unexpected failure.
``--json`` prints the result as one JSON object on stdout; ``--quiet`` hides the progress bars.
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
from .resources import examples_dir

DEMO_ARCHIVE = "data/mocap/bandai-namco/bandai-namco-research-motiondataset-1.tar.xz"
DEMO_TAKE = "dataset-1_walk_normal_001.bvh"


def cmd_metrics(args) -> dict:
    from .cue.cue import Cue, normalized
    from .geometry.metrics import compute_metrics
    from .motion.features import FPS
    from .motion.motion import Motion

    motion = Motion.load_bvh(args.motion).resample(FPS)
    cue_joints = cue_mask = None
    if args.cue:
        cue_joints, cue_mask = normalized(Cue.load(args.cue))
        if len(cue_joints) != motion.num_frames:
            raise AnyActError(f"{args.cue}: the cue has {len(cue_joints)} frames at {FPS:g} fps but "
                              f"{args.motion} has {motion.num_frames}: JD needs the motion generated for this cue")
    return compute_metrics(motion.joints(), FPS, cue_joints, cue_mask)


DEMO_PROMPT = "a person hops forward"
DEMO_CLIP = "demo_kangaroo.mp4"
DEMO_KEYPOINTS = "demo_kangaroo_keypoints.json"


def cmd_demo(args) -> dict:
    """The main job on the project's own default input (no ../shared needed): a procedurally
    animated kangaroo-like rig rendered by our code + its keypoint file -> tracked cue ->
    cue-guided generation -> BVH, a side-by-side preview and the metrics."""
    from .cue.cue import normalized
    from .generation.generator import generate
    from .geometry.metrics import compute_metrics
    from .motion.features import FPS

    ex = examples_dir()
    clip, kp = ex / DEMO_CLIP, ex / DEMO_KEYPOINTS
    if not clip.is_file() or not kp.is_file():
        raise AnyActError(f"the demo input is missing: {clip} and {kp} (regenerate with `make demo-clip`)")
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    info: dict = {}
    progress = _progress(args)
    motion = generate(text=DEMO_PROMPT, video=clip, keypoints=kp, seed=0, info=info, progress=progress)
    path = out / "demo.bvh"
    motion.save_bvh(path)
    cue = info["cue"]
    cue.save(out / "demo_cue.npz")
    from .render.preview import render
    with progress.stage("preview", motion.num_frames) as tick:
        preview = render(motion, out / "demo_preview.mp4", video=clip, cue=cue, progress=tick)
    cj, cm = normalized(cue)
    return {"input": str(clip), "keypoints": str(kp), "prompt": DEMO_PROMPT, "seconds": motion.seconds,
            "frames": motion.num_frames, "written": str(path), "cue": str(out / "demo_cue.npz"),
            "preview": preview, "extraction": {k: v for k, v in info.items() if k != "cue"},
            "metrics": compute_metrics(motion.joints(), FPS, cj, cm)}


def cmd_roundtrip(args) -> dict:
    """The BVH round trip on one take read from ../shared (features decode exactly)."""
    from .motion.bvh import parse_bvh
    from .motion.features import FPS, features_to_motion, motion_start, motion_to_features
    from .motion.motion import Motion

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


def _progress(args):
    from .progress import Progress
    return Progress(enabled=not (args.quiet or args.json))


def cmd_generate(args) -> dict:
    from .generation.generator import generate

    text = None if args.unconditional else args.text
    if text is None and not args.unconditional:
        raise AnyActError("give --text \"...\" (or --unconditional to generate without text)")
    if args.keypoints and not args.video:
        raise AnyActError("--keypoints needs --video: the points are clicked on the video's frames")
    path = None
    if args.path:
        try:
            path = [[float(v) for v in p.split(",")] for p in args.path.split(";") if p.strip()]
        except ValueError:
            raise AnyActError(f"--path must look like \"x,z;x,z;...\" in metres, got {args.path!r}") from None
    info: dict = {}
    motion = generate(text=text, seconds=args.seconds, seed=args.seed, cue=args.cue, video=args.video,
                      keypoints=args.keypoints, stride=args.stride, extract=args.extract, info=info,
                      start=args.start, end=args.end, allow_sparse=args.allow_sparse, reanchor=args.reanchor,
                      progress=_progress(args), steps=args.steps, cond_scale=args.cond_scale,
                      cue_scale=args.cue_scale, temperature=args.temperature, candidates=args.candidates, refine=args.refine,
                      cleanup=args.cleanup, cue_first=args.cue_first,
                      jump_height=args.jump_height, arm_spread=args.arm_spread, path=path)
    motion.save_bvh(args.output)
    res = {"output": str(args.output), "frames": motion.num_frames, "fps": motion.fps, "seconds": round(motion.seconds, 3),
           "text": text, "seed": args.seed, "cue": args.cue}
    if args.video:
        res["video"] = args.video
        res["extraction"] = {k: v for k, v in info.items() if k not in ("cue", "candidates", "refine", "cleanup")}
        if args.save_cue:
            info["cue"].save(args.save_cue)
            res["cue"] = args.save_cue
    if "candidates" in info:  # best-of-K: every candidate's JD-Min against the cue, the chosen index
        res["candidates"] = info["candidates"]
        res["jd_min"] = info["candidates"]["jd_min"][info["candidates"]["chosen"]]
    if "refine" in info:  # the cue-fit post-process: JD-Min before it (learned) and of what was written
        res["refine"] = info["refine"]
        res["jd_min"] = info["refine"]["jd_min_after"]
    if "cleanup" in info:  # the clean-up filter: jitter before/after
        res["cleanup"] = info["cleanup"]
    if args.preview:
        from .render.preview import render
        cue = info.get("cue") if args.video else args.cue
        with _progress(args).stage("preview", motion.num_frames) as tick:
            res["preview"] = render(motion, args.preview, video=args.video, cue=cue, stride=args.stride, progress=tick)
    return res


def cmd_cue(args) -> dict:
    """Video (+ user keypoints) -> cue .npz: tracked keypoints (path A) or a learned head (path B)."""
    from .vfe.router import extract_cue

    cue, info = extract_cue(args.video, args.keypoints, path=args.extract, stride=args.stride, progress=_progress(args),
                            start=args.start, end=args.end, allow_sparse=args.allow_sparse, reanchor=args.reanchor)
    cue.save(args.output)
    res = {"output": str(args.output), "frames": cue.num_frames, "fps": cue.fps, "size": list(cue.size), **info}
    if args.overlay:
        from .render.overlay import write_overlay
        res["overlay"] = str(write_overlay(args.video, cue, args.overlay, stride=args.stride))
    return res


EPILOG = """worked example (a clip of any character -> a human BVH):
  anyact cue --video hop.mp4 --keypoints hop_keypoints.json -o hop_cue.npz --overlay check.mp4
  anyact generate --video hop.mp4 --keypoints hop_keypoints.json --text "a person hops forward" \\
      --seed 0 -o hop.bvh --preview hop_preview.mp4
  anyact generate --text "a person walks forward" --seconds 4 -o walk.bvh --json

keypoints JSON: {"frame": 0, "points": {"root": [x, y], "head": [x, y], ...}} with any of
root, head, l_elbow, l_wrist, r_elbow, r_wrist, l_knee, l_ankle, r_knee, r_ankle (docs/keypoints.md);
without --keypoints a learned head (human or animal) is chosen automatically.

exit codes: 0 success; 2 bad input (the message names what is wrong); 1 unexpected failure.
--json prints one JSON object on stdout (and no progress bars); --quiet hides progress bars."""


def _stretch_args(p) -> None:
    p.add_argument("--start", type=float, default=None, help="with --video: start of the stretch to use (seconds)")
    p.add_argument("--end", type=float, default=None, help="with --video: end of the stretch to use (seconds)")
    p.add_argument("--allow-sparse", action="store_true",
                   help="with --video: go on even if less than 60%% of the extracted cue is valid")
    p.add_argument("--reanchor", action="store_true",
                   help="with --video and --keypoints: let BlazePose re-anchor the tracks where it agrees with the "
                        "clicks (a person: far more accurate, about 3x the extraction time), else let the animal "
                        "head fill in the tracks' weak parts where it agrees (a dog: about 2.4x the time)")


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--quiet", action="store_true", help="no progress bars")
    common.add_argument("--json", action="store_true", help="print the result as one JSON object (for scripts)")
    ap = argparse.ArgumentParser(prog="anyact", description="AnyAct: any character's video -> a 3D human performance (BVH).",
                                 epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    g = sub.add_parser("generate", parents=[common], help="text (+ a video or cue) -> motion BVH",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    g.add_argument("--text", help="the prompt, e.g. \"a person walks forward\"")
    g.add_argument("--unconditional", action="store_true", help="generate without text (explicit)")
    g.add_argument("--seconds", type=float, default=None, help="length in seconds (default: estimated from the text; max 10)")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--steps", type=int, default=10, help="masked decoding steps")
    g.add_argument("--video", default=None, help="a clip of any character: the motion reenacts it (its length sets the motion's)")
    g.add_argument("--keypoints", default=None, help="with --video: clicked keypoint JSON to track (docs/keypoints.md)")
    g.add_argument("--extract", default="auto", choices=["auto", "track", "human", "animal"],
                   help="with --video: the extraction path (auto: keypoints -> tracking, else the router)")
    g.add_argument("--stride", type=int, default=1, help="with --video: use every n-th frame")
    _stretch_args(g)
    g.add_argument("--save-cue", default=None, help="with --video: also write the extracted cue .npz")
    g.add_argument("--cue", default=None,
                   help="a cue .npz (from `anyact cue` or your own): the motion reenacts it; its length sets the motion's")
    g.add_argument("--cond-scale", type=float, default=4.0, help="text guidance scale")
    g.add_argument("--cue-scale", type=float, default=2.0, help="cue guidance scale (with --cue or --video)")
    g.add_argument("--cue-first", action="store_true",
                   help="with --cue or --video: cue-first guidance, u + cue_scale (uc - u) + cond_scale (tc - uc) "
                        "(uc: the cue without text) instead of the method's text-first order; better with a generic "
                        "prompt, worse with a descriptive one (README, issue 10, session 11)")
    g.add_argument("--temperature", type=float, default=1.0)
    g.add_argument("--refine", type=float, default=None,
                   help="cue-fit refinement strength 0..1 (with --cue or --video; default 1): after generation, "
                        "bend the head and limbs towards the cue in its best view, planted feet kept (a geometric "
                        "post-process; --refine 0 gives the learned result alone; JD-Min before/after in the output)")
    g.add_argument("--cleanup", type=float, default=None,
                   help="clean-up filter sigma in frames, 0..5 (default 0.75; 0: off): after generation (and the "
                        "refinement), low-pass the joint rotations and root, planted feet kept where they were "
                        "(a geometric post-process; jitter before/after in the output)")
    g.add_argument("--candidates", type=int, default=1,
                   help="best-of-K (1..16, with --cue or --video): draw K candidates in the same model runs and keep "
                        "the one closest to the cue (lowest JD-Min); candidate 0 is the plain --seed draw")
    g.add_argument("--jump-height", type=float, default=None, help="edit: scale the root's height above the ground (factor)")
    g.add_argument("--arm-spread", type=float, default=None, help="edit: rotate both shoulders outward (degrees)")
    g.add_argument("--path", default=None, help="edit: planar waypoints \"x,z;x,z;...\" (m) the root follows (post-hoc)")
    g.add_argument("--preview", default=None, help="also render a preview (.mp4 or .gif; side by side with --video)")
    g.add_argument("-o", "--output", required=True, help="output .bvh")
    g.set_defaults(func=cmd_generate)
    c = sub.add_parser("cue", parents=[common], help="video (+ clicked keypoints) -> sparse 2D cue (.npz)")
    c.add_argument("--video", required=True)
    c.add_argument("--keypoints", help="keypoint JSON (docs/keypoints.md); without it a learned head is chosen")
    c.add_argument("--extract", default="auto", choices=["auto", "track", "human", "animal"])
    c.add_argument("--stride", type=int, default=1, help="use every n-th frame")
    _stretch_args(c)
    c.add_argument("--overlay", help="also write the video with the cue drawn on it")
    c.add_argument("-o", "--output", required=True, help="output cue .npz")
    c.set_defaults(func=cmd_cue)
    m = sub.add_parser("metrics", parents=[common], help="print motion metrics (and JD-Min against a cue)")
    m.add_argument("motion", help="a BVH file on the canonical skeleton")
    m.add_argument("--cue", help="a cue .npz (joints, mask, fps, size)")
    m.set_defaults(func=cmd_metrics)
    d = sub.add_parser("demo", parents=[common], help="run the main job on the shipped default input")
    d.add_argument("-o", "--output", default="demo_out")
    d.set_defaults(func=cmd_demo)
    r = sub.add_parser("roundtrip", parents=[common], help="BVH -> features -> BVH on one mocap take from ../shared")
    r.add_argument("--shared", default="../shared")
    r.add_argument("-o", "--output", default="demo_out")
    r.set_defaults(func=cmd_roundtrip)
    try:
        from .server import add_cli
    except ImportError:
        pass
    else:
        add_cli(sub, parents=[common])
    from .batch import add_cli as add_batch_cli
    add_batch_cli(sub, parents=[common])
    return ap


def _print_human(result: dict, indent: str = "") -> None:
    for k, v in result.items():
        if isinstance(v, dict) and v and len(json.dumps(v)) > 70:
            print(f"{indent}{k}:")
            _print_human(v, indent + "  ")
        else:
            print(f"{indent}{k}: {json.dumps(v) if isinstance(v, (dict, list)) else v}")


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
    if result is not None:
        if args.json:
            print(json.dumps(result, indent=1))
        else:
            _print_human(result)
    return getattr(args, "_exit_code", 0)


if __name__ == "__main__":
    sys.exit(main())
