"""`make bench`: what the keypoint heads' periodic search costs on real footage, side by side.

For each shared clip of the reference set (``../shared/data/videos``; skipped when absent), a
head (``--kind``, default the animal head) runs over the whole clip with
:func:`~anyact_runtime.vfe.heads.detect_clip`, as ``extract_cue(video, path=...)`` runs it, in
three settings, alternately, ``--repeats`` times each: following its crop only (the search runs
when the crop loses the character), also searching every
:data:`~anyact_runtime.vfe.heads.RESEARCH_SECONDS`, and that with the flip test (each crop's
heatmaps averaged with its mirror image's, :data:`~anyact_runtime.vfe.heads.FLIP_TEST`; the animal
head's default in the product). The first two run without the flip test. The best time of each, its frames
per second and the ratios (search / follow, flip test / search) are printed.

    python -m anyact_export.bench_heads [--shared ../shared] [--kind animal] [--repeats 2] [--clip NAME ...] [--json out.json]
"""
from __future__ import annotations

import time
from pathlib import Path

from .bench_reanchor import clip_bench_parser, finish, save_json
from .eval_vfe import REFERENCE, load_reference, reference_clips

__all__ = ["bench_heads", "main"]


def bench_heads(shared: Path, kind: str = "animal", repeats: int = 2, clips=None, threads: int = 2, log=print) -> dict:
    import cv2

    from anyact_runtime.vfe.heads import RESEARCH_SECONDS, KeypointHead, detect_clip
    from anyact_runtime.vfe.video import iter_frames, probe

    cv2.setNumThreads(threads)
    plain, flipped = KeypointHead(kind, flip_test=False), KeypointHead(kind, flip_test=True)
    ref = load_reference(REFERENCE)
    out = {"kind": kind, "threads": threads, "repeats": repeats, "research_seconds": RESEARCH_SECONDS, "clips": {}}
    for clip, _, video in reference_clips(shared, ref, clips):
        info = probe(video, max_seconds=None)
        frames = [f for _, f in iter_frames(video, max_seconds=None, info=info)]  # decoded once, outside the timing
        settings = {"follow": (plain, None), "search": (plain, RESEARCH_SECONDS), "flip": (flipped, RESEARCH_SECONDS)}
        best = dict.fromkeys(settings, float("inf"))
        for _ in range(max(1, repeats)):
            for name, (head, every) in settings.items():
                t = time.perf_counter()
                detect_clip(head, frames, info.fps, research_seconds=every)
                best[name] = min(best[name], time.perf_counter() - t)
        row = {"frames": len(frames), **{f"{k}_s": round(v, 3) for k, v in best.items()},
               **{f"{k}_fps": round(len(frames) / v, 1) for k, v in best.items()},
               "ratio": round(best["search"] / best["follow"], 2), "flip_ratio": round(best["flip"] / best["search"], 2)}
        out["clips"][clip] = row
        log(f"{clip:24s} {kind} head, {len(frames)} frames: crop followed {row['follow_fps']:6.1f} fps; searching every "
            f"{RESEARCH_SECONDS} s {row['search_fps']:6.1f} fps (x{row['ratio']:.2f}); with the flip test "
            f"{row['flip_fps']:6.1f} fps (x{row['flip_ratio']:.2f})")
    return finish(out, shared, log)


def main(argv=None) -> int:
    ap = clip_bench_parser(__doc__, repeats=2)
    ap.add_argument("--kind", choices=("human", "animal"), default="animal")
    args = ap.parse_args(argv)
    save_json(bench_heads(Path(args.shared), args.kind, args.repeats, args.clip, args.threads), args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
