"""`make bench`: per-stage latency of the shipped runtime path, torch eager side by side.

Base generator, one 10 s motion (50 tokens), 2 threads: text encoding, the guided sampling loop
(10 masked steps + 5 residual layers, conditional and unconditional rows batched), decoding,
BVH writing; and the same sampling loop in torch eager. With the shipped cue adapter
(models/condition), also the three-row cue-guided loop (u / t / tc batched in one run, 10 s cue)
beside its torch eager twin, and (``cue_variants``) the cue loop's two row layouts and best-of-K
sizes measured interleaved in one run: K = 1 and K = 4 candidates, each with the u/t rows on the
base graph + tc on the cue graph ("split", the default) and with all 3K rows in one cue-graph run
("batched"), printed as ratios (per-repeat ratios, median; the machine may be shared, so the
ratios are the numbers to read, not the absolute times). The eager models are built from the
shipped configuration with random weights (latency depends on the shapes, not the values, and
the trained torch checkpoints are not shipped). Median of `--repeats` runs; peak RSS at the end.
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from anyact_runtime.generation.generator import BaseGenerator, SampleOptions
from anyact_runtime.motion.features import FPS, features_to_motion
from anyact_training.models.generator import MaskTransformer, ResidualTransformer, TransformerConfig
from anyact_training.models.reference import reference_tokens


def _bench_cue(n: int) -> np.ndarray:
    """A (4N, 30) cue input: random joints, every mask flag on (latency depends on the shapes only)."""
    cue_feat = np.random.default_rng(1).standard_normal((4 * n, 30)).astype(np.float32)
    cue_feat[:, 20:] = 1.0  # mask flags
    return cue_feat


def timed(fn, repeats: int):
    ts, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts)), out


def cue_variants(gen: BaseGenerator, vec: np.ndarray, cue_feat: np.ndarray, opts: SampleOptions, repeats: int) -> dict:
    """The cue-guided loop (masked steps + residual layers) at K = 1 and K = 4 candidates, split
    and batched rows, interleaved (the order rotates every repeat); medians and ratios of
    per-repeat times. Also checks that both layouts give the same tokens."""
    from anyact_runtime.generation.generator import candidate_rngs

    def loop(k, split):
        return gen.sample_tokens_cue_batch(vec, cue_feat, [g.random for g in candidate_rngs(0, k)], opts, split=split)

    names = [(1, False), (1, True), (4, False), (4, True)]
    same = {k: bool((loop(k, False) == loop(k, True)).all()) for k in (1, 4)}  # also the warm-up
    ts: dict = {v: [] for v in names}
    for r in range(repeats):
        for v in names[r % len(names):] + names[:r % len(names)]:
            t = time.perf_counter()
            loop(*v)
            ts[v].append(time.perf_counter() - t)
    t = {v: np.asarray(x) for v, x in ts.items()}
    med = lambda x: float(np.median(x))  # noqa: E731
    tokens = gen.sample_tokens_cue_batch(vec, cue_feat, [g.random for g in candidate_rngs(0, 4)], opts)
    from anyact_runtime.motion.features import features_to_motion as f2m

    def rank():  # the best-of-4 choice after the loop: one decoder run for 4, FK, JD-Min of each
        from anyact_runtime.geometry.metrics import jd_min
        cj = cue_feat[:, :20].reshape(-1, 10, 2)
        cm = cue_feat[:, 20:] > 0.5
        return [jd_min(f2m(f, FPS).joints(), cj, cm)[0] for f in gen.decode_batch(tokens)]

    t_rank, _ = timed(rank, repeats)

    def refine():  # the cue-fit refinement (off by default) of one decoded motion against the cue
        from anyact_runtime.generation.refine import refine_to_cue
        cj = cue_feat[:, :20].reshape(-1, 10, 2)
        cm = cue_feat[:, 20:] > 0.5
        return refine_to_cue(one, cj, cm, 1.0)

    one = f2m(gen.decode_batch(tokens[:1])[0], FPS)
    t_refine, _ = timed(refine, repeats)

    def cleanup():  # the clean-up filter (on by default) of one decoded motion
        from anyact_runtime.generation.cleanup import clean_motion
        return clean_motion(one)

    t_cleanup, _ = timed(cleanup, repeats)
    return {"refine_s": t_refine, "refine_over_k1_batched": t_refine / med(t[1, False]), "repeats": repeats,
            "cleanup_s": t_cleanup, "cleanup_over_k1_batched": t_cleanup / med(t[1, False]),
            "same_tokens_split_vs_batched": same,
            "k1_batched_s": med(t[1, False]), "k1_split_s": med(t[1, True]),
            "k4_batched_s": med(t[4, False]), "k4_split_s": med(t[4, True]),
            "split_over_batched_k1": med(t[1, True] / t[1, False]), "split_over_batched_k4": med(t[4, True] / t[4, False]),
            "k4_over_k1_split": med(t[4, True] / t[1, True]), "k4_over_k1_batched": med(t[4, False] / t[1, False]),
            "k4_ranking_s": t_rank,
            "per_repeat_split_over_batched": {"k1": (t[1, True] / t[1, False]).round(4).tolist(),
                                              "k4": (t[4, True] / t[4, False]).round(4).tolist()}}


def print_cue_variants(v: dict, seconds: float) -> None:
    print(f"  cue loop variants, {seconds:g} s cue, interleaved, {v['repeats']} repeats (ratios = median of per-repeat ratios):")
    print(f"    K=1: batched 3 rows {v['k1_batched_s'] * 1000:8.1f} ms | split u,t base + tc cue {v['k1_split_s'] * 1000:8.1f} ms"
          f" | split/batched = {v['split_over_batched_k1']:.3f}")
    print(f"    K=4: batched 12 rows {v['k4_batched_s'] * 1000:7.1f} ms | split 8 base + 4 cue  {v['k4_split_s'] * 1000:8.1f} ms"
          f" | split/batched = {v['split_over_batched_k4']:.3f}")
    print(f"    K=4 / K=1: split {v['k4_over_k1_split']:.2f}x, batched {v['k4_over_k1_batched']:.2f}x; ranking the 4 "
          f"(decode + JD-Min) {v['k4_ranking_s'] * 1000:.1f} ms; same tokens split vs batched: "
          f"{v['same_tokens_split_vs_batched']}")
    print(f"    cue-fit refinement (refine=1, 3 passes) of one motion {v['refine_s'] * 1000:.1f} ms = "
          f"{v['refine_over_k1_batched']:.2f}x the K=1 loop")
    print(f"    clean-up filter (sigma 0.75, feet held) of one motion {v['cleanup_s'] * 1000:.1f} ms = "
          f"{v['cleanup_over_k1_batched']:.3f}x the K=1 loop")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", default=None)
    ap.add_argument("--cue-variants-only", action="store_true",
                    help="only the cue loop's K=1/K=4 x split/batched comparison (no torch twins)")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    gen = BaseGenerator()
    n = gen.tokens_for_seconds(args.seconds)
    opts = SampleOptions()
    if args.cue_variants_only:
        if gen.cue is None:
            print(f"no cue adapter in {gen.cue_dir} (run `make export-condition`)", file=sys.stderr)
            return 1
        v = cue_variants(gen, gen.text_vector("a person walks forward and waves the right hand"), _bench_cue(n), opts,
                         args.repeats)
        print_cue_variants(v, args.seconds)
        if args.json:
            Path(args.json).write_text(json.dumps({"motion_seconds": args.seconds, "tokens": n, "threads": 2,
                                                   "cue_variants": v}, indent=1))
        return 0
    gen.text_vector("warm up")
    t_text, vec = timed(lambda: gen.text_vector("a person walks forward and waves the right hand"), args.repeats)
    rng = np.random.default_rng(0)
    gen.sample_tokens(vec, n, rng.random, opts)  # warm-up
    t_loop, tokens = timed(lambda: gen.sample_tokens(vec, n, np.random.default_rng(0).random, opts), args.repeats)
    base_only = SampleOptions(residual_layers=0)
    t_loop_base, _ = timed(lambda: gen.sample_tokens(vec, n, np.random.default_rng(0).random, base_only), args.repeats)
    t_dec, feats = timed(lambda: gen.decode(tokens), args.repeats)
    motion = features_to_motion(feats, FPS)
    tmp = Path(tempfile.mkdtemp()) / "bench.bvh"
    t_bvh, _ = timed(lambda: motion.save_bvh(tmp), args.repeats)
    c = TransformerConfig(**gen.card.raw["config"]["transformer"])
    mask, res = MaskTransformer(c).eval(), ResidualTransformer(c).eval()
    layers = gen.default_residual_layers

    def eager(nl):
        return reference_tokens(mask, res, vec, n, np.random.default_rng(0).random, steps=opts.steps, residual_layers=nl)

    eager(layers)  # warm-up
    t_eager, _ = timed(lambda: eager(layers), args.repeats)
    t_eager_base, _ = timed(lambda: eager(0), args.repeats)
    cue_res = {}
    if gen.cue is not None:
        from anyact_training.adapters.adapter import Adapter
        cue_feat = _bench_cue(n)
        gen.sample_tokens_cue(vec, cue_feat, np.random.default_rng(0).random, opts)  # warm-up
        t_cue, _ = timed(lambda: gen.sample_tokens_cue(vec, cue_feat, np.random.default_rng(0).random, opts), args.repeats)
        adapter = Adapter(mask, "local2d").eval()

        def eager_cue():
            return reference_tokens(mask, res, vec, n, np.random.default_rng(0).random, steps=opts.steps,
                                    residual_layers=layers, adapter=adapter, cue=cue_feat)

        eager_cue()
        t_cue_eager, _ = timed(eager_cue, args.repeats)
        cue_res = {"cue_loop_onnx_s": t_cue, "cue_loop_torch_eager_s": t_cue_eager, "cue_eager_over_onnx": t_cue_eager / t_cue,
                   "cue_rows_split": gen.split_cue_rows and gen.split_rows_match(),
                   "cue_variants": cue_variants(gen, vec, cue_feat, opts, args.repeats)}
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    res_ = {"motion_seconds": args.seconds, "tokens": n, "threads": 2,
            "text_encode_s": t_text, "sampling_loop_onnx_s": t_loop, "decode_s": t_dec, "bvh_write_s": t_bvh,
            "total_onnx_s": t_text + t_loop + t_dec + t_bvh, "sampling_loop_torch_eager_s": t_eager,
            "eager_over_onnx": t_eager / t_loop, "residual_layers_default": layers,
            "sampling_loop_base_layer_only_onnx_s": t_loop_base, "sampling_loop_base_layer_only_eager_s": t_eager_base,
            "peak_rss_mb": rss_mb, **cue_res,
            "targets": {"sampling_loop_onnx_s": "<= 0.3", "eager_over_onnx": ">= 2", "cue_loop_onnx_s": "<= 0.5"}}
    print(f"base generator, {args.seconds:g} s motion ({n} tokens), 2 threads, median of {args.repeats}; "
          f"default sampling = 10 masked steps + {layers} residual layers")
    print(f"  text encoding          {t_text * 1000:8.1f} ms")
    print(f"  sampling loop (ONNX)   {t_loop * 1000:8.1f} ms   target <= 300 ms")
    print(f"  sampling loop (eager)  {t_eager * 1000:8.1f} ms   ratio eager/ONNX = {t_eager / t_loop:.2f}x (target >= 2x)")
    print(f"  base layer only (residual_layers=0): ONNX {t_loop_base * 1000:.1f} ms, eager "
          f"{t_eager_base * 1000:.1f} ms, ratio {t_eager_base / t_loop_base:.2f}x")
    if cue_res:
        layout = "u,t on base + tc on cue graph" if cue_res["cue_rows_split"] else "3 rows u/t/tc batched"
        print(f"  cue-guided loop, {layout} (ONNX) {t_cue * 1000:8.1f} ms   target <= 500 ms")
        print(f"  cue-guided loop (eager)               {t_cue_eager * 1000:8.1f} ms   ratio eager/ONNX = "
              f"{t_cue_eager / t_cue:.2f}x")
        print_cue_variants(cue_res["cue_variants"], args.seconds)
    else:
        print(f"  cue-guided loop: no cue adapter in {gen.cue_dir} (run `make export-condition`)")
    print(f"  decoding               {t_dec * 1000:8.1f} ms")
    print(f"  BVH writing            {t_bvh * 1000:8.1f} ms")
    print(f"  total (ONNX path)      {res_['total_onnx_s'] * 1000:8.1f} ms")
    print(f"  peak RSS               {rss_mb:8.1f} MB")
    if args.json:
        Path(args.json).write_text(json.dumps(res_, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
