"""`make eval-real-motion`: the whole product on real footage, scored against what the character did.

The other evaluations score the generated motion against a cue we made ourselves (projected mocap
or authored cues) or score the cue alone (`make eval-vfe-real`). Here the input is what a user
gives: a real clip of ``../shared/data/videos`` and clicked keypoints on its first annotated frame
(the reference set's points, as a user would click them) or on every whole second. The output
motion is scored against the by-eye reference of the same clip (``examples/reference/``), which
says where the character's joints really were, twice a second:

* ``reference cue``: the annotated joints put on the motion's 20 fps frames (annotated frame
  ``f`` at ``f / fps`` s goes to the nearest motion frame; every other frame is masked), minus the
  frames whose points were given as keyframes; JD-Min (the 100-view metric of
  :func:`~anyact_runtime.geometry.metrics.jd_min`) of each motion against it;
* rows, each over ``--seeds`` seeds, with the same prompt (``--prompt``, default the neutral "a
  person moves": a user has no caption of their clip) and the same length:
  ``text-only`` (no cue, raw) and ``text-only + clean-up`` (the default post-process);
  ``cue, learned`` (the extracted cue, ``refine=0, cleanup=0``: what the adapter does alone) and
  ``cue, product`` (the defaults: cue-fit refinement and clean-up);
  the ratio of each cue row to its text-only row (learned / raw, product / cleaned);
  JD-Min against the *extracted* cue too (how closely the motion follows its own input), and jitter;
* the extracted cue itself: ``extract_cue(video, keypoints, reanchor=True)`` (the re-anchoring of
  `make eval-vfe-real`), clipped to the first ``--max-seconds`` (10: text-only length's limit).

Limits, stated: the reference is sampled at 2 Hz, so it scores the pose over time, not rhythm;
on the swap-tolerant clips (dogs, birds: a viewer cannot tell the sides apart) the labels come
from the same by-eye annotations as the clicks, so they are consistent, not necessarily right.

    python -m anyact_export.eval_real_motion [--shared ../shared] [--seeds 3] [--out results/real_motion.md]
        [--graph DIR --label NAME]    # a candidate cue graph's folder instead of models/condition
        [--cue-scale S]               # the cue guidance scale of the cue rows (the runtime's default 2)
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from .eval_vfe import REFERENCE, load_reference, reference_clips, reference_keyframes, whole_second_frames

__all__ = ["reference_cue", "evaluate", "markdown", "main"]

NEUTRAL = "a person moves"


def reference_cue(clip_ref: dict, num_frames: int, motion_fps: float, skip_frames=(), first_frame: int = 0):
    """The reference's annotated joints on ``num_frames`` motion frames at ``motion_fps`` ->
    ``(joints (F, 10, 2), mask (F, 10))`` in video pixels. Video frame ``f`` (at the clip's fps,
    counted from ``first_frame``) goes to motion frame ``round((f - first_frame) / fps * motion_fps)``;
    annotations in ``skip_frames`` (the keyframes) or past the motion are left out."""
    from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
    joints = np.zeros((num_frames, len(CUE_JOINT_NAMES), 2), np.float32)
    mask = np.zeros((num_frames, len(CUE_JOINT_NAMES)), bool)
    skip = set(skip_frames)
    for a in clip_ref["annotated"]:
        if not a["points"] or a["frame"] in skip or a["frame"] < first_frame:
            continue
        k = int(round((a["frame"] - first_frame) / clip_ref["fps"] * motion_fps))
        if k >= num_frames:
            continue
        for n, p in a["points"].items():
            j = CUE_JOINT_NAMES.index(n)
            joints[k, j], mask[k, j] = p, True
    return joints, mask


def _stats(xs) -> dict:
    xs = np.asarray(xs, float)
    return {"mean": round(float(xs.mean()), 4), "values": [round(float(x), 4) for x in xs]}


def evaluate(shared: Path, seeds: int = 3, prompt: str = NEUTRAL, max_seconds: float = 10.0, clips=None,
             log=print, graph: Path | None = None, cue_scale: float | None = None,
             cond_scale: float | None = None, cue_first: bool = False) -> dict:
    """Every clip of the reference set found under ``shared`` (or those in ``clips``); ``graph``: a
    cue graph's folder to generate with instead of the shipped ``models/condition``; ``cue_scale``:
    the cue rows' guidance scale (None: the runtime's default)."""
    scale = {k: float(v) for k, v in (("cue_scale", cue_scale), ("cond_scale", cond_scale)) if v is not None}
    if cue_first:
        scale["cue_first"] = True
    text = prompt or None  # an empty prompt: no text (generate(text=None))
    from anyact_runtime.cue.cue import resample_cue
    from anyact_runtime.generation.generator import default_generator, generate
    from anyact_runtime.geometry.metrics import jd_min, jitter
    from anyact_runtime.motion.features import FPS
    from anyact_runtime.vfe.router import extract_cue

    if graph is not None:
        if not (Path(graph) / "mask_transformer_cue.onnx").is_file():
            raise SystemExit(f"--graph {graph}: no mask_transformer_cue.onnx in it")
        default_generator(reload=True, cue_model_dir=graph)
    ref = load_reference(REFERENCE)
    out = {}
    for clip, c, video in reference_clips(shared, ref, clips):
        ann = [a for a in c["annotated"] if a["points"]]
        by = {a["frame"]: a for a in ann}
        end = min(max_seconds, c["frames_in_clip"] / c["fps"])
        settings = {"frame-0 keypoints": [ann[0]["frame"]],
                    "keyframes every 1 s": [f for f in whole_second_frames(c) if f / c["fps"] < end]}
        res = {"character": c["character"], "seconds": round(end, 2), "settings": {}}
        for label, frames in settings.items():
            t0 = time.perf_counter()
            kp = reference_keyframes(c, frames)
            cue, info = extract_cue(video, kp, max_seconds=None, end=end, allow_sparse=True, reanchor=True)
            t_cue = time.perf_counter() - t0
            r = info.get("reanchor") or {}
            rows = {k: {"jd_ref": [], "jd_cue": [], "jitter": []} for k in
                    ("text-only", "text-only + clean-up", "cue, learned", "cue, product")}
            ej, em = resample_cue(cue.joints, cue.mask, cue.fps, FPS)  # the extracted cue on the motion's frames
            ref_cues = {}  # motion length -> the reference on those frames
            for seed in range(seeds):
                motions = {
                    "cue, learned": generate(text=text, cue=cue, seed=seed, refine=0, cleanup=0, **scale),
                    "cue, product": generate(text=text, cue=cue, seed=seed, **scale),
                }
                f = motions["cue, learned"].num_frames
                motions["text-only"] = generate(text=text, seconds=f / FPS, seed=seed, cleanup=0)
                motions["text-only + clean-up"] = generate(text=text, seconds=f / FPS, seed=seed)
                if f not in ref_cues:
                    ref_cues[f] = reference_cue(c, f, FPS, skip_frames=frames)
                rj, rm = ref_cues[f]
                n_ref = int(rm.any(1).sum())
                for name, m in motions.items():
                    j = m.joints()
                    k = min(len(j), f)  # a text-only length may round to another token count
                    rows[name]["jd_ref"].append(jd_min(j[:k], rj[:k], rm[:k])[0])
                    k = min(len(ej), len(j))
                    rows[name]["jd_cue"].append(jd_min(j[:k], ej[:k], em[:k])[0])
                    rows[name]["jitter"].append(jitter(j, FPS))
            summary = {k: {m: _stats(v) for m, v in row.items()} for k, row in rows.items()}
            summary["cue, learned"]["ratio_ref"] = round(summary["cue, learned"]["jd_ref"]["mean"]
                                                         / summary["text-only"]["jd_ref"]["mean"], 3)
            summary["cue, product"]["ratio_ref"] = round(summary["cue, product"]["jd_ref"]["mean"]
                                                         / summary["text-only + clean-up"]["jd_ref"]["mean"], 3)
            given = sorted({n for f in frames for n in by[f]["points"]})
            valid = float(np.mean([info["valid_share"][n] for n in given]))  # of the joints the clicks give
            res["settings"][label] = {"keyframes": frames, "reference_frames": n_ref, "cue_seconds": round(t_cue, 1),
                                      "reanchor": r["detector"] if r.get("used") else "none",
                                      "cue_valid_share": round(valid, 3), "rows": summary}
            log(f"{clip} [{label}] reference frames {n_ref}; JD-Min to the reference: "
                + ", ".join(f"{k} {v['jd_ref']['mean']:.3f}" for k, v in summary.items())
                + f"; ratios learned {summary['cue, learned']['ratio_ref']}, product {summary['cue, product']['ratio_ref']}")
        out[clip] = res
    return out


def markdown(res: dict, seeds: int, prompt: str, command: str, label: str = "shipped graphs") -> str:
    from .eval_vfe import provenance
    lines = [f"# The whole product on real footage, against the by-eye reference ({label})", "",
             f"Command: `{command}` (`export/anyact_export/eval_real_motion.py`; what each row is, in its docstring). "
             f"Prompt {repr(prompt) if prompt else 'none (no text)'} for every row, {seeds} seeds, the motion as long "
             "as the cue (at most 10 s of each clip). "
             "JD-Min to the reference: the generated motion against the annotated joints of the clip (2 Hz, "
             "keyframe frames left out); lower is closer. Ratio: a cue row over its text-only row "
             "(learned / text-only raw, product / text-only cleaned); below 1 means the cue brought the "
             "motion closer to what the character did.", "", f"Measured with {provenance()}.", "",
             "| clip | keypoints | cue: re-anchored on, valid share | reference frames | JD-Min to the reference: "
             "text-only / + clean-up | cue, learned (ratio) | cue, product (ratio) | JD-Min to its own cue: learned / "
             "product | jitter m/s³: text-only / learned / product |",
             "|---|---|---|---|---|---|---|---|---|"]
    for clip, r in res.items():
        for label, s in r["settings"].items():
            rw = s["rows"]

            def m(row, key, rw=rw):
                return rw[row][key]["mean"]
            lines.append(
                f"| {clip} | {label} | {s['reanchor']}, {s['cue_valid_share']:.2f} | {s['reference_frames']} | "
                f"{m('text-only', 'jd_ref'):.3f} / {m('text-only + clean-up', 'jd_ref'):.3f} | "
                f"{m('cue, learned', 'jd_ref'):.3f} ({rw['cue, learned']['ratio_ref']:.2f}) | "
                f"{m('cue, product', 'jd_ref'):.3f} ({rw['cue, product']['ratio_ref']:.2f}) | "
                f"{m('cue, learned', 'jd_cue'):.3f} / {m('cue, product', 'jd_cue'):.3f} | "
                f"{m('text-only', 'jitter'):.0f} / {m('cue, learned', 'jitter'):.0f} / {m('cue, product', 'jitter'):.0f} |")
    ratios = {k: [s["rows"][k]["ratio_ref"] for r in res.values() for s in r["settings"].values()]
              for k in ("cue, learned", "cue, product")}
    if ratios["cue, learned"]:
        lines += ["", "Median ratio over clips and keypoint settings: learned "
                  f"{np.median(ratios['cue, learned']):.3f}, product {np.median(ratios['cue, product']):.3f}."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default="../shared")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--prompt", default=NEUTRAL, help="the prompt of every row ('': no text)")
    ap.add_argument("--max-seconds", type=float, default=10.0)
    ap.add_argument("--clip", action="append", default=None, help="only these clips (file names)")
    ap.add_argument("--out", default="results/real_motion.md")
    ap.add_argument("--json", default=None)
    ap.add_argument("--graph", type=Path, default=None, help="a cue graph's folder (default: models/condition)")
    ap.add_argument("--label", default=None, help="what --graph is, for the title")
    ap.add_argument("--cue-scale", type=float, default=None, help="cue guidance scale of the cue rows (default: the runtime's)")
    ap.add_argument("--cond-scale", type=float, default=None, help="text guidance scale of the cue rows (default: the runtime's)")
    ap.add_argument("--cue-first", action="store_true", help="cue-first guidance of the cue rows (generate(cue_first=True))")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit("--seeds must be at least 1")
    res = evaluate(Path(args.shared), args.seeds, args.prompt, args.max_seconds, args.clip, graph=args.graph,
                   cue_scale=args.cue_scale, cond_scale=args.cond_scale, cue_first=args.cue_first)
    if not res:
        raise SystemExit(f"no reference clip under {Path(args.shared) / 'data' / 'videos'}")
    plain = (args.prompt == NEUTRAL and args.seeds == 3 and args.graph is None and args.cue_scale is None
             and args.cond_scale is None and not args.cue_first)
    cmd = "make eval-real-motion" if plain else \
        f"python -m anyact_export.eval_real_motion --seeds {args.seeds} --prompt {args.prompt!r}" + \
        (f" --graph {args.graph}" if args.graph else "") + (f" --cue-scale {args.cue_scale:g}" if args.cue_scale else "") + \
        (f" --cond-scale {args.cond_scale:g}" if args.cond_scale is not None else "") + (" --cue-first" if args.cue_first else "")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    label = args.label or (f"cue graph {args.graph}" if args.graph else "shipped graphs") + \
        (f", cue scale {args.cue_scale:g}" if args.cue_scale is not None else "")
    Path(args.out).write_text(markdown(res, args.seeds, args.prompt, cmd, label))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
