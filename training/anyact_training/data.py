"""`make data`: Bandai-Namco BVH archives -> canonical 20 fps features, split by take, captions.

    python -m anyact_training.data --shared ../shared --out data

Writes (all git-ignored, nothing here is ever committed):
  data/raw/...                          unpacked archives
  data/processed/{train,val,test}.npz   features (N, 257) float32 concatenated per split, with
                                        starts/lengths/names per take
  data/processed/stats.npz              per-dimension mean / std over the train split
  data/processed/manifest.json          every take: labels, split, frames, captions; every
                                        rejected file with its reason; counts and hours per split
Bad files (truncated, unknown joint, zero frames, NaN, unlabelled, too short) are reported by
name and reason, counted, and listed in the manifest — never silently dropped.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import random
import re
import sys
import tarfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from anyact_runtime.errors import AnyActError
from anyact_runtime.features import FEATURE_DIM, FPS, motion_to_features
from anyact_runtime.motion import Motion

from .captions import CONTENT, STYLE, captions

ARCHIVES = ("bandai-namco-research-motiondataset-1.tar.xz", "bandai-namco-research-motiondataset-2.tar.xz")
MIN_FRAMES = 8  # at 20 fps: shorter takes cannot make a single training window
SPLIT_FRACTIONS = {"val": 0.1, "test": 0.1}
_NAME = re.compile(r"^(dataset-\d+)_(.+)_(\d+)\.bvh$")


@dataclass
class Take:
    file: str
    dataset: str
    content: str
    style: str
    features: np.ndarray


def parse_labels(path: Path) -> tuple[str, str, str]:
    """(dataset, content, style) from the file name, cross-checked with the JSON beside it."""
    m = _NAME.match(path.name)
    if not m:
        raise AnyActError(f"file name does not follow dataset-N_<content>_<style>_NNN.bvh")
    dataset, middle = m.group(1), m.group(2)
    matches = [c for c in CONTENT if middle.startswith(c + "_") and middle[len(c) + 1:] in STYLE]
    if len(matches) != 1:
        raise AnyActError(f"cannot split {middle!r} into a known content and style")
    content = matches[0]
    style = middle[len(content) + 1:]
    js = path.with_suffix(".json")
    if js.exists():
        cfg = path.parent.parent / "cfg"
        try:
            lab = json.loads(js.read_text())
            contents = (cfg / "content_label.txt").read_text().split()
            styles = (cfg / "style_label.txt").read_text().split()
            jc, jst = contents[lab["content"]], styles[lab["style"]]
        except (OSError, ValueError, KeyError, IndexError, TypeError) as e:
            raise AnyActError(f"unreadable label JSON {js.name}: {e}") from e
        if jc != f"{dataset}_{content}" or jst != f"{dataset}_{style}":
            raise AnyActError(f"label JSON says {jc}/{jst}, file name says {content}/{style}")
    return dataset, content, style


def process_file(path: str) -> tuple[str, Take | None, str | None]:
    """Parse one take. Returns (path, take, None) or (path, None, reason)."""
    p = Path(path)
    try:
        dataset, content, style = parse_labels(p)
        motion = Motion.load_bvh(p).resample(FPS)
        if motion.num_frames < MIN_FRAMES:
            raise AnyActError(f"too short: {motion.num_frames} frames at {FPS:g} fps (< {MIN_FRAMES})")
        feats = motion_to_features(motion).astype(np.float32)
        if not np.isfinite(feats).all():
            raise AnyActError("features contain NaN or inf")
        return path, Take(p.name, dataset, content, style, feats), None
    except (AnyActError, ValueError) as e:
        msg = str(e)
        prefix = f"{p}: "
        return path, None, msg[len(prefix):] if msg.startswith(prefix) else msg


def unpack(shared: Path, raw: Path) -> list[Path]:
    src = shared / "data" / "mocap" / "bandai-namco"
    if not src.is_dir():
        raise SystemExit(f"error: {src} not found: `make data` needs the shared mocap archives beside the project")
    raw.mkdir(parents=True, exist_ok=True)
    for name in ARCHIVES:
        archive = src / name
        if not archive.exists():
            raise SystemExit(f"error: archive {archive} is missing")
        stamp = raw / (name + ".unpacked")
        digest = hashlib.sha256(archive.read_bytes()).hexdigest()
        if stamp.exists() and stamp.read_text().strip() == digest:
            continue
        print(f"unpacking {name} ...", flush=True)
        with tarfile.open(archive, "r:xz") as tf:
            tf.extractall(raw, filter="data")
        stamp.write_text(digest)
    return sorted(raw.rglob("*.bvh"))


def split_takes(takes: list[Take], seed: int) -> dict[str, str]:
    """Seeded split by take, stratified by (dataset, content): ~80/10/10, >= 1 val and test each
    for groups of >= 3 takes."""
    groups: dict[tuple[str, str], list[str]] = {}
    for t in takes:
        groups.setdefault((t.dataset, t.content), []).append(t.file)
    rng = random.Random(seed)
    out: dict[str, str] = {}
    for key in sorted(groups):
        files = sorted(groups[key])
        rng.shuffle(files)
        n = len(files)
        n_val = max(1, round(n * SPLIT_FRACTIONS["val"])) if n >= 3 else 0
        n_test = max(1, round(n * SPLIT_FRACTIONS["test"])) if n >= 3 else 0
        for i, f in enumerate(files):
            out[f] = "val" if i < n_val else "test" if i < n_val + n_test else "train"
    return out


def build(files: list[Path], out: Path, seed: int = 0, workers: int = 2, log=print) -> dict:
    """Process `files` into `out` (processed folder). Returns the manifest."""
    t0 = time.time()
    out.mkdir(parents=True, exist_ok=True)
    takes: list[Take] = []
    rejected: list[dict] = []
    paths = [str(f) for f in files]
    if workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            results = list(ex.map(process_file, paths, chunksize=16))
    else:
        results = [process_file(p) for p in paths]
    for path, take, reason in results:
        if take is None:
            rejected.append({"file": Path(path).name, "reason": reason})
            log(f"rejected {Path(path).name}: {reason}")
        else:
            takes.append(take)
    if not takes:
        raise SystemExit(f"error: none of the {len(files)} files could be used")
    split = split_takes(takes, seed)
    manifest_takes = []
    summary = {}
    for name in ("train", "val", "test"):
        sel = [t for t in takes if split[t.file] == name]
        lengths = np.array([len(t.features) for t in sel], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64) if len(sel) else np.zeros(0, np.int64)
        feats = np.concatenate([t.features for t in sel]) if sel else np.zeros((0, FEATURE_DIM), np.float32)
        np.savez(out / f"{name}.npz", features=feats, starts=starts, lengths=lengths,
                 names=np.array([t.file for t in sel]))
        summary[name] = {"takes": len(sel), "frames": int(lengths.sum()), "hours": round(float(lengths.sum()) / FPS / 3600, 3)}
        if name == "train":
            mean = feats.mean(0)
            std = np.maximum(feats.std(0), 1e-3)
            np.savez(out / "stats.npz", mean=mean.astype(np.float32), std=std.astype(np.float32))
        for t, n in zip(sel, lengths):
            manifest_takes.append({"file": t.file, "dataset": t.dataset, "content": t.content, "style": t.style,
                                   "split": name, "frames": int(n), "seconds": round(int(n) / FPS, 3),
                                   "captions": captions(t.content, t.style)})
    manifest = {"fps": FPS, "feature_dim": FEATURE_DIM, "seed": seed, "files_seen": len(files),
                "takes_used": len(takes), "rejected_count": len(rejected), "rejected": rejected,
                "splits": summary, "takes": manifest_takes}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    log(f"{len(files)} files: {len(takes)} takes used, {len(rejected)} rejected ({time.time() - t0:.0f} s)")
    for name, s in summary.items():
        log(f"  {name:5s}: {s['takes']:5d} takes  {s['frames']:7d} frames  {s['hours']:.3f} h")
    return manifest


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=Path("../shared"))
    ap.add_argument("--out", type=Path, default=Path("data"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    files = unpack(args.shared, args.out / "raw")
    build(files, args.out / "processed", seed=args.seed, workers=args.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
