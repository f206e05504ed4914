"""`make eval-ood`: the cue adapter on out-of-distribution motion (issue 10, section 4).

Three parts, each reported per *family* and per method (a labelled run of a cue graph):

(i) **HDM05 cut actions** (evaluation only, CC BY-SA 3.0; Müller et al. 2007, "Documentation
    Mocap Database HDM05", CG-2007-2, Universität Bonn), read by ``anyact_training.data.ood_data.
    load_hdm05`` from ``make ood-data`` output. Per class (= family) up to ``--takes`` takes
    (seeded, spread over the actors), each clipped to <= 10 s and filmed by ``--cameras`` seeded
    random cameras (``project_cue`` with the training augmentation off, as ``make eval`` makes
    its test cues), each generated with a neutral prompt ("a person moves") and a descriptive
    prompt of the class (:data:`HDM05_PROMPTS`).
(ii) **Leave-content-out**: an adapter graph trained without one content group
    (``--graph-loco PATH --loco-content wave``) on cues of the Bandai test takes of that group
    (``data/processed``), beside the shipped graph on the same cues. Without ``--graph-loco``
    the section says "not run".
(iii) **Authored non-human-like cues** with known frequencies, built directly as parametric 3D
    stick figures on our skeleton (no mocap) and filmed by fixed cameras of the same camera
    model (side / front / three-quarter view), in three proportions (human, short forelimbs,
    long neck): two-footed hops, arm flaps, a four-beat gallop, a head bob, a sit-down
    (:data:`AUTHORED`). Each with the neutral and a descriptive prompt.

Metrics per family (``seeds`` seeds per case; the text-only reference uses the same prompt, the
same length and the same seeds): JD-Min ratio = mean JD-Min with the cue / mean JD-Min of the
text-only motion against the same cue (100 views); the rhythm share = share of generations of
the periodic cases whose dominant frequency (generated sparse joints, root-relative, in the best
JD view, as in ``eval_condition``) is within 10% of the case's known frequency (authored cases
only: the HDM05 cuts are single repetitions, too short for ``dominant_frequency``); R-Jitter and
R-FSR (cue / text-only); foot-floor penetration = mean over frames of the depth below the floor
of the lowest foot joint (cm). Summary: median over the HDM05 families of the ratio (neutral and
descriptive prompt separately), the authored median ratio, the authored rhythm share.

Runs are stored in the ``.json`` beside ``--out`` keyed by ``--label``; every stored label is
rendered into the markdown, so earlier runs ("before") stay beside the new one. Re-running a
label replaces it. Needs numpy + onnxruntime only (no torch). With ``ANYACT_THREADS=N`` (or
``--threads N``) onnxruntime sessions get N intra-op threads.

    python -m anyact_training.eval.ood --out results/condition_ood.md --label shipped-2026-12
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from anyact_runtime import sessions
from anyact_runtime.errors import AnyActError
from anyact_runtime.motion.features import FPS

from .ood_cases import AUTHORED, PROPORTIONS, VIEW_PITCH_DEG, VIEWS
from .ood_protocol import HDM05_PROMPTS, MAX_SECONDS, MIN_RHYTHM_HZ, hdm05_family, summarize
from .ood_report import clean, load_store, render_markdown, unclean
from .ood_runs import Generator, check_cue_graph, load_hdm05_takes, run_authored, run_hdm05, run_loco, runtime_supports_candidates

# ==============================================================================================
# CLI
# ==============================================================================================

PARTS = ("hdm05", "authored", "loco")


def _csv(value: str | None, known, what: str, ap) -> list[str] | None:
    if value is None:
        return None
    items = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in known]
    if bad or not items:
        ap.error(f"unknown {what} {', '.join(map(repr, bad)) or repr(value)}; choose from {', '.join(known)}")
    return items


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m anyact_training.eval.ood", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("results/condition_ood.md"), help="markdown path; the .json goes beside it")
    ap.add_argument("--label", default="current", help="the name of this run's column (default: current)")
    ap.add_argument("--graph", type=Path, default=None,
                    help="cue graph to evaluate (.onnx or its folder; default: models/condition)")
    ap.add_argument("--candidates", type=int, default=None,
                    help="best-of-K: passed to generate(candidates=K) if the runtime has it")
    ap.add_argument("--cue-scale", type=float, default=None, help="passed to generate(cue_scale=...) (runtime default 2)")
    ap.add_argument("--cue-first", action="store_true",
                    help="cue-first guidance of the cue-guided generate(cue_first=True): "
                         "u + cue_scale (uc - u) + cond_scale (tc - uc)")
    ap.add_argument("--cond-scale", type=float, default=None,
                    help="passed to the cue-guided generate(cond_scale=...) (text-only keeps the runtime default)")
    ap.add_argument("--refine", type=float, default=0.0,
                    help="cue-fit refinement strength in (0, 1] applied after generation (a post-process: give "
                         "the run its own --label); 0: off")
    ap.add_argument("--cleanup", type=float, default=0.0,
                    help="clean-up filter sigma in frames applied to the cue-guided and the text-only motions alike "
                         "(a post-process: give the run its own --label); 0: off")
    ap.add_argument("--parts", default=None,
                    help=f"comma-separated subset of {','.join(PARTS)} (default: all; loco runs only with --graph-loco)")
    fam_names = [v[0] for v in HDM05_PROMPTS.values()] + list(AUTHORED)
    ap.add_argument("--families", default=None, help="comma-separated subset of families: " + ", ".join(fam_names))
    ap.add_argument("--hdm05", type=Path, default=Path("data/ood/hdm05"), help="`make ood-data` output")
    ap.add_argument("--data", type=Path, default=Path("data/processed"), help="`make data` output (leave-content-out)")
    ap.add_argument("--takes", type=int, default=None, help="HDM05 takes per class (default 4; --quick 1)")
    ap.add_argument("--cameras", type=int, default=None, help="cameras per HDM05 take (default 2; --quick 1)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per case (default 3; --quick 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--views", default=None, help=f"authored views (default all: {','.join(VIEWS)}; --quick side)")
    ap.add_argument("--proportions", default=None,
                    help=f"authored proportions (default all: {','.join(PROPORTIONS)}; --quick human)")
    ap.add_argument("--authored-seconds", type=float, default=None, help="authored cue length (default 8; --quick 7)")
    ap.add_argument("--graph-loco", type=Path, default=None, help="leave-content-out cue graph (.onnx or its folder)")
    ap.add_argument("--loco-content", default="wave", help="the content group left out (prefix of the manifest's content names)")
    ap.add_argument("--loco-takes", type=int, default=None, help="test takes of that group (default 12; --quick 2)")
    ap.add_argument("--threads", type=int, default=None,
                    help="onnxruntime intra-op threads (default: $ANYACT_THREADS, else the runtime's 2)")
    ap.add_argument("--quick", action="store_true",
                    help="a small run for tests: 1 seed, 1 take, 1 camera, side view, human proportions")
    args = ap.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)

    q = args.quick
    defaults = dict(takes=(1, 4), cameras=(1, 2), seeds=(1, 3), loco_takes=(2, 12), authored_seconds=(7.0, 8.0))
    for name, (quick, full) in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, quick if q else full)
    for name in ("takes", "cameras", "seeds", "loco_takes"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not (2 * 1 / MIN_RHYTHM_HZ <= args.authored_seconds <= MAX_SECONDS):
        ap.error(f"--authored-seconds must be in [{2 / MIN_RHYTHM_HZ:.2f}, {MAX_SECONDS:g}] (two periods of "
                 f"{MIN_RHYTHM_HZ} Hz for the rhythm check, at most the model's {MAX_SECONDS:g} s), got {args.authored_seconds}")
    if args.seed < 0:
        ap.error(f"--seed must be >= 0, got {args.seed}")
    args.seed_list = [args.seed * 1000 + k for k in range(args.seeds)]
    label = args.label.strip()
    if not label or any(c in label for c in "|`\n\r"):
        ap.error(f"--label must be a non-empty name without '|', '`' or newlines, got {args.label!r}")
    args.label = label
    if args.out.suffix != ".md":
        ap.error(f"--out must be a .md path (the .json is written beside it), got {args.out}")
    args.parts = _csv(args.parts, PARTS, "part", ap) or list(PARTS)
    args.families = _csv(args.families, fam_names, "family", ap)
    args.views = _csv(args.views, list(VIEWS), "view", ap) or (["side"] if q else list(VIEWS))
    args.proportions = _csv(args.proportions, list(PROPORTIONS), "proportions", ap) or (["human"] if q else list(PROPORTIONS))
    if args.families:
        hdm = [f for f in args.families if f not in AUTHORED]
        if not hdm and "hdm05" in args.parts and args.parts != list(PARTS):
            ap.error("--families names no HDM05 family but --parts asks for hdm05")
    threads = args.threads
    if threads is None and os.environ.get("ANYACT_THREADS"):
        try:
            threads = int(os.environ["ANYACT_THREADS"])
        except ValueError:
            ap.error(f"ANYACT_THREADS must be an integer, got {os.environ['ANYACT_THREADS']!r}")
    if threads is not None and threads < 1:
        ap.error(f"threads must be >= 1, got {threads}")
    args.threads = threads
    if args.candidates is not None:
        if args.candidates < 1:
            ap.error(f"--candidates must be >= 1, got {args.candidates}")
        if not runtime_supports_candidates():
            ap.error("--candidates: this runtime's generate() has no candidates= parameter (best-of-K is not "
                     "available); drop --candidates")
    if not (np.isfinite(args.refine) and 0.0 <= args.refine <= 1.0):
        ap.error(f"--refine must be a strength in [0, 1], got {args.refine}")
    if not (np.isfinite(args.cleanup) and 0.0 <= args.cleanup <= 5.0):
        ap.error(f"--cleanup must be a sigma in [0, 5] frames, got {args.cleanup}")
    for name in ("cue_scale", "cond_scale"):
        v = getattr(args, name)
        if v is not None and not (np.isfinite(v) and v >= 0):
            ap.error(f"--{name.replace('_', '-')} must be a finite number >= 0, got {v}")
    if args.threads is not None:
        # the runtime reads this when it creates a session (sessions.py); sessions made before keep theirs
        sessions.INTRA_OP_THREADS = args.threads
    for name in ("graph", "graph_loco"):
        path = getattr(args, name)
        if path is not None:
            try:
                setattr(args, name, check_cue_graph(path))
            except (ValueError, AnyActError) as e:
                ap.error(f"--{name.replace('_', '-')}: {e}")
    return args


def main(argv=None, hdm05_loader: Callable[[Path], list[dict]] | None = None, log=None) -> int:
    """``hdm05_loader`` replaces ``ood_data.load_hdm05`` (tests)."""
    args = parse_args(argv)
    log = log or (lambda msg: print(msg, flush=True))
    json_path = args.out.with_suffix(".json")
    try:
        store = load_store(json_path)
    except ValueError as e:
        print(f"eval_ood: error: {e}", file=sys.stderr)
        return 2
    options = {}
    if args.candidates is not None:
        options["candidates"] = args.candidates
    for name in ("cue_scale", "cond_scale"):
        if getattr(args, name) is not None:
            options[name] = getattr(args, name)
    if args.cue_first:
        options["cue_first"] = True

    takes = None
    if "hdm05" in args.parts and (not args.families or any(f not in AUTHORED for f in args.families)):
        try:
            takes = (hdm05_loader or load_hdm05_takes)(args.hdm05)
        except ValueError as e:
            print(f"eval_ood: error: {e}", file=sys.stderr)
            return 2
        if not takes:
            print(f"eval_ood: error: no HDM05 take in {args.hdm05}", file=sys.stderr)
            return 2
        try:
            for t in takes:
                hdm05_family(t["cls"])
        except ValueError as e:
            print(f"eval_ood: error: {e}", file=sys.stderr)
            return 2

    t0, c0 = time.perf_counter(), time.process_time()
    gen = Generator(options, refine=args.refine, cleanup=args.cleanup)
    families, cases, not_run, notes = [], [], {}, []
    with gen.graph(args.graph):
        if takes is not None:
            fam, cas, more = run_hdm05(gen, takes, args, log)
            families += fam
            cases += cas
            notes += more
            notes.append(f"HDM05: {len({c['take'] for c in cas})} takes, {args.cameras} camera(s) each, "
                         f"{len(args.seed_list)} seed(s), clipped to {MAX_SECONDS:g} s; no rhythm check (single repetitions, "
                         f"shorter than two periods of {MIN_RHYTHM_HZ} Hz).")
        elif "hdm05" in args.parts:
            not_run["HDM05"] = "no HDM05 family among --families"
        else:
            not_run["HDM05"] = "not asked for (--parts)"
        if "authored" in args.parts and (not args.families or any(f in AUTHORED for f in args.families)):
            fam, cas = run_authored(gen, args, log)
            families += fam
            cases += cas
            notes.append(f"Authored: views {', '.join(args.views)} (pitch {VIEW_PITCH_DEG:g} deg, 4 m, fov 55 deg), "
                         f"proportions {', '.join(args.proportions)}, {args.authored_seconds:g} s each, "
                         f"{len(args.seed_list)} seed(s); frequencies drawn per case from each family's range.")
        else:
            not_run["Authored"] = "not asked for (--parts / --families)"
    if "loco" in args.parts and args.graph_loco is not None:
        try:
            loco = run_loco(gen, args, log)
        except ValueError as e:
            print(f"eval_ood: error: {e}", file=sys.stderr)
            return 2
    else:
        reason = "no --graph-loco given (the leave-content-out graph is trained separately)" \
            if args.graph_loco is None else "not asked for (--parts)"
        loco = {"status": "not run", "reason": reason}
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    timing = dict(gen.timing)
    if timing["cue_calls"]:
        timing["cue_s_per_10s_motion"] = timing["cue_s"] / (timing["cue_frames"] / FPS) * 10.0
    run = {
        "command": "python -m anyact_training.eval.ood " + " ".join(shlex.quote(a) for a in args.argv),
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "graph": str(args.graph) if args.graph else "models/condition (shipped)",
        "options": options, "refine": args.refine, "cleanup": args.cleanup, "threads": args.threads or sessions.INTRA_OP_THREADS,
        "seeds": args.seed_list, "wall_s": wall, "cpu_s": cpu, "timing": timing, "notes": notes, "not_run": not_run,
        "families": families, "summary": summarize(families), "loco": loco, "cases": cases,
    }
    store["runs"][args.label] = clean(run)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(store, indent=1) + "\n")
    md = render_markdown(unclean(store))
    args.out.write_text(md)
    log(md)
    log(f"wrote {args.out} and {json_path} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
