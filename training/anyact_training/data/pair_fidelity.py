"""Does a training pair's token target express its cue? Per take of a `make adapter-data` build.

    python -m anyact_training.data.pair_fidelity --tokens data/adapter   # -> data/adapter/fidelity.npz

The adapters learn "cue -> the base's tokens of the same motion". The base's vocabulary (the
encoder trained against the frozen decoder) cannot say everything the cue shows: sped-up copies of
the time-warp augmentation and fast procedural families come back damped. A pair whose tokens
decode to a slower, smaller motion than its cue teaches the adapter to answer a fast cue with a
slow motion. For every take this decodes its base tokens with the frozen decoder, brings the motion
to the local 3D cue layout (root-anchored, normalised: `normalize_local_3d`), and compares it with
the take's own local3d condition:

  err   (T,) float32   mean over frames and the 9 non-root cue joints of the L2 distance (cue units)
  keep  (T,) float32   power above 1 Hz of the decoded cue joints / that of the condition's (the
                       spectrum of geometry.metrics' dominant_frequency; 1.0 when the condition
                       has no such power): how much of the fast motion the tokens keep
  fast  (T,) float32   the condition's share of its power above 1 Hz (how much fast motion the
                       cue has: keep means little where this is small)

`train_adapters --min-beat-keep K` draws random batches only from takes with keep >= K.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from anyact_runtime.cue.cue import normalize_local_3d
from anyact_runtime.cue.layout import LOCAL3D_DIM, NUM_CUE_JOINTS
from anyact_runtime.geometry.metrics import power_spectrum
from anyact_runtime.motion.features import FPS, features_to_motion
from anyact_runtime.motion.skeleton import CUE_JOINT_INDICES
from anyact_runtime.sessions import session

from ..errors import TrainingError, run_main

FAST_HZ = 1.0  # "fast motion": the band above this (hops 2 Hz, flaps 1.5 Hz, a run's steps)
MIN_POWER = 1e-6  # below this the condition has no fast motion to keep


def fast_power(x: np.ndarray, fps: float = FPS, lo_hz: float = FAST_HZ) -> tuple[float, float]:
    """(power above ``lo_hz``, all power) of the mean-removed, Hann-windowed channels of ``x``
    (F, K), summed (takes shorter than 8 frames have none)."""
    if len(x) < 8:
        return 0.0, 0.0
    freqs, power = power_spectrum(x, fps)
    return float(power[freqs >= lo_hz].sum()), float(power.sum())


def pair_fidelity(decoded_joints: np.ndarray, local3d: np.ndarray) -> tuple[float, float, float]:
    """(err, keep, fast) of one pair: decoded (F, 22, 3) joints against the take's (F, 40) local3d
    rows; ``fast`` = the condition's share of its power above FAST_HZ (how much fast motion there
    is to keep)."""
    f = min(len(decoded_joints), len(local3d))
    if f < 1:
        raise ValueError("pair_fidelity: empty take")
    got, _ = normalize_local_3d(decoded_joints[:f, list(CUE_JOINT_INDICES)])
    want = np.asarray(local3d[:f, : 3 * NUM_CUE_JOINTS], np.float64).reshape(f, NUM_CUE_JOINTS, 3)
    err = float(np.linalg.norm(got[:, 1:] - want[:, 1:], axis=-1).mean())
    ref, total = fast_power(want[:, 1:].reshape(f, -1))
    keep = 1.0 if ref < MIN_POWER else fast_power(got[:, 1:].reshape(f, -1))[0] / ref
    return err, float(keep), (ref / total if total > 0 else 0.0)


def measure(tokens_dir: Path, decoder_graph: Path, split: str = "train", limit: int | None = None) -> dict:
    path = tokens_dir / f"{split}.npz"
    if not path.is_file():
        raise TrainingError(f"--tokens {tokens_dir}: no {split}.npz (is it `make adapter-data`'s output?)")
    with np.load(path) as z:  # read every array once (indexing an NpzFile re-reads the array)
        d = {k: z[k] for k in ("tokens", "lengths", "starts", "fstarts", "names", "sources", "local3d")}
    if d["local3d"].shape[1] != LOCAL3D_DIM:
        raise TrainingError(f"{path}: local3d has {d['local3d'].shape[1]} columns, expected {LOCAL3D_DIM}")
    dec = session(decoder_graph)
    n = len(d["lengths"]) if limit is None else min(limit, len(d["lengths"]))
    err, keep, fast = np.zeros(n, np.float32), np.zeros(n, np.float32), np.zeros(n, np.float32)
    for i in range(n):
        s, k, fs = int(d["starts"][i]), int(d["lengths"][i]), int(d["fstarts"][i])
        tok = d["tokens"][s:s + k].astype(np.int64)
        feats = dec.run(None, {"tokens": tok[None]})[0][0]
        joints = features_to_motion(feats.astype(np.float64), FPS).joints()
        err[i], keep[i], fast[i] = pair_fidelity(joints, d["local3d"][fs:fs + 4 * k])
    return {"names": np.asarray(d["names"][:n]), "sources": np.asarray(d["sources"][:n]), "err": err, "keep": keep,
            "fast": fast}


def summarize(res: dict) -> dict:
    """Median err / keep and the share of takes with keep < 0.5, per group (source; augmented or not)."""
    groups: dict[str, list[int]] = {}
    for i, (name, src) in enumerate(zip(res["names"], res["sources"])):
        groups.setdefault(f"{src}{' (augmented)' if '#aug' in str(name) else ''}", []).append(i)
    return {g: {"takes": len(ix), "err_median": round(float(np.median(res["err"][ix])), 4),
                "keep_median": round(float(np.median(res["keep"][ix])), 3),
                "keep_below_0.5": round(float(np.mean(res["keep"][ix] < 0.5)), 3)} for g, ix in sorted(groups.items())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tokens", type=Path, default=Path("data/adapter"), help="`make adapter-data`'s output")
    ap.add_argument("--decoder", type=Path, default=Path("models/base/decoder.onnx"), help="the frozen decoder")
    ap.add_argument("--split", default="train", choices=["train", "val", "test"])
    ap.add_argument("--limit", type=int, default=None, help="first N takes only (a quick look)")
    args = ap.parse_args(argv)
    t0 = time.time()
    res = measure(args.tokens, args.decoder, args.split, args.limit)
    out = args.tokens / ("fidelity.npz" if args.split == "train" else f"fidelity_{args.split}.npz")
    np.savez(out, **res)
    summary = {"decoder": str(args.decoder), "split": args.split, "groups": summarize(res), "seconds": round(time.time() - t0, 1)}
    (out.with_suffix(".json")).write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
