"""`make bench`: what re-anchoring costs on real footage, measured side by side (torch-free).

For each shared clip of the reference set (``../shared/data/videos``; skipped when absent), the
product call ``extract_cue(video, keypoints, reanchor=...)`` from the reference's frame-0 points
is timed with re-anchoring off and on, alternately, ``--repeats`` times each; the best of each
and their ratio are printed, with the detector re-anchoring used (BlazePose, the animal head, or
none: then only the refused keyframe checks are paid).

    python -m anyact_export.bench_reanchor [--shared ../shared] [--repeats 3] [--clip NAME ...] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from .eval_vfe import REFERENCE, load_reference, reference_clips, reference_keyframes

__all__ = ["bench_reanchor", "finish", "clip_bench_parser", "save_json", "main"]


def bench_reanchor(shared: Path, repeats: int = 3, clips=None, threads: int = 2, log=print) -> dict:
    import cv2

    from anyact_runtime.vfe.router import extract_cue

    cv2.setNumThreads(threads)
    ref = load_reference(REFERENCE)
    out = {"threads": threads, "repeats": repeats, "clips": {}}
    for clip, c, video in reference_clips(shared, ref, clips):
        first = next(a for a in c["annotated"] if a["points"])
        kp = reference_keyframes(c, [first["frame"]])
        best = {False: float("inf"), True: float("inf")}
        used = None
        for _ in range(max(1, repeats)):
            for on in (False, True):
                t = time.perf_counter()
                _, info = extract_cue(video, kp, max_seconds=None, allow_sparse=True, reanchor=on)
                best[on] = min(best[on], time.perf_counter() - t)
                if on:
                    r = info["reanchor"]
                    used = r["detector"] if r["used"] else "none"
        row = {"off_s": round(best[False], 3), "on_s": round(best[True], 3),
               "ratio": round(best[True] / best[False], 2), "detector": used}
        out["clips"][clip] = row
        log(f"{clip:24s} reanchor off {row['off_s']:6.2f} s, on {row['on_s']:6.2f} s: x{row['ratio']:.2f} "
            f"(detector used: {used})")
    return finish(out, shared, log)


def finish(out: dict, shared: Path, log=print) -> dict:
    """Says so when no reference clip was found under ``shared``; returns ``out``."""
    if not out["clips"]:
        log(f"no reference clip under {shared / 'data' / 'videos'}: nothing timed")
    return out


def clip_bench_parser(doc: str, repeats: int) -> argparse.ArgumentParser:
    """The arguments every bench over the reference clips takes: --shared, --repeats, --threads,
    --clip (repeatable) and --json."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--shared", default="../shared")
    ap.add_argument("--repeats", type=int, default=repeats)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--clip", action="append", default=None, help="only these clips (file names)")
    ap.add_argument("--json", default=None)
    return ap


def save_json(res: dict, path: str | None) -> None:
    if path:
        Path(path).write_text(json.dumps(res, indent=1) + "\n")


def main(argv=None) -> int:
    args = clip_bench_parser(__doc__, repeats=3).parse_args(argv)
    save_json(bench_reanchor(Path(args.shared), args.repeats, args.clip, args.threads), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
