"""`make data`: the mocap sources -> canonical 20 fps features, split by take, captions.

    python -m anyact_training.data.build --shared ../shared --out data [--sources bandai,cmu]

Sources (:data:`SOURCES`; each take's manifest entry names its ``source``):
  bandai  Bandai-Namco Research Motion Dataset 1 + 2, BVH on our skeleton; captions from the
          content x style labels.
  cmu     CMU Graphics Lab subjects 1-7 (Reallusion CC_Base BVH), retargeted onto our skeleton
          (``retarget.py``) and written as BVH to data/raw/cmu-retargeted/cmu_SS_TT.bvh; captions
          from the trial descriptions in cmu-index.csv (``captions.cmu_captions``).
A further source is one more entry of SOURCES: ``Source(name, collect, load)`` (see :class:`Source`;
``take_from_motion`` turns a Motion into a Take).

Writes (all git-ignored, nothing here is ever committed):
  data/raw/...                          unpacked archives (+ the retargeted CMU takes)
  data/processed/{train,val,test}.npz   features (N, 257) float32 concatenated per split, with
                                        starts/lengths/names per take
  data/processed/stats.npz              per-dimension mean / std over the train split
  data/processed/manifest.json          every take: source, labels, split, frames, captions; every
                                        rejected file with its reason; counts and hours per split,
                                        and per source per split
Bad files (truncated, unknown joint, zero frames, NaN, unlabelled, too short, corrupt frames) are
reported by name and reason, counted, and listed in the manifest — never silently dropped.
Splits are by take, per source: the Bandai split is the one it always had (same seed stream,
stratified by dataset x content); the CMU split is stratified by description group.
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import json
import random
import re
import sys
import tarfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache, partial
from pathlib import Path
from typing import Any

import numpy as np

from anyact_runtime.errors import AnyActError
from anyact_runtime.motion.features import FEATURE_DIM, FPS, motion_to_features
from anyact_runtime.motion.motion import Motion

from ..errors import TrainingError, run_main
from .captions import CONTENT, STYLE, captions, cmu_captions

ARCHIVES = ("bandai-namco-research-motiondataset-1.tar.xz", "bandai-namco-research-motiondataset-2.tar.xz")
BANDAI_DIR = "dataset"                       # the Bandai archives' top folder inside data/raw
CMU_ARCHIVE = "cmu-subjects-1-7-bvh.tar.xz"
CMU_DIR, CMU_RETARGETED = "cmu", "cmu-retargeted"
MIN_FRAMES = 8  # at 20 fps: shorter takes cannot make a single training window
MIN_CLEAN_SECONDS = 1.5  # a retargeted take keeps its longest run without corrupt frames if this long
CAPTIONS_PER_TAKE = 4
SPLIT_FRACTIONS = {"val": 0.1, "test": 0.1}
SPLITS = ("train", "val", "test")
_NAME = re.compile(r"^(dataset-\d+)_(.+)_(\d+)\.bvh$")
_CMU_NAME = re.compile(r"^(\d+)_(\d+)\.bvh$")


@dataclass
class Take:
    file: str
    dataset: str
    content: str
    style: str
    features: np.ndarray
    source: str = "bandai"
    captions: list[str] = field(default_factory=list)
    group: tuple = ()            # split stratum (default: (dataset, content))
    meta: dict = field(default_factory=dict)  # extra manifest fields

    def stratum(self) -> tuple:
        return self.group or (self.dataset, self.content)


def _file_label(item) -> str:
    return Path(str(item)).name


@dataclass(frozen=True)
class Source:
    """One source of training takes.

    collect(shared, raw, log) -> items: unpacks what the source needs below ``raw`` and returns one
        picklable work item per take (a path, a tuple, a seed...).
    load(item) -> Take: runs in a worker process (a module-level function); raises AnyActError (or
        ValueError) with the reason when the take cannot be used.
    label(item) -> str: the name a rejected item is reported under.
    split_salt: the split's seed stream is ``f"{seed}:{split_salt}"`` ("" = the plain seed, Bandai's).
    train_only: every take goes to train (e.g. procedural motion that should not be evaluated on)."""

    name: str
    collect: Callable[[Path, Path, Callable], list]
    load: Callable[[Any], Take]
    label: Callable[[Any], str] = _file_label
    split_salt: str | None = None
    train_only: bool = False


def take_from_motion(file: str, motion: Motion, *, source: str, dataset: str, content: str, style: str,
                     captions: list[str], group: tuple = (), meta: dict | None = None) -> Take:
    """A Motion (any fps) -> a Take at the model rate; AnyActError when too short, non-finite or
    without exactly CAPTIONS_PER_TAKE captions."""
    if len(captions) != CAPTIONS_PER_TAKE or not all(isinstance(c, str) and c for c in captions):
        raise AnyActError(f"needs {CAPTIONS_PER_TAKE} non-empty captions, got {captions!r}")
    motion = motion.resample(FPS)
    if motion.num_frames < MIN_FRAMES:
        raise AnyActError(f"too short: {motion.num_frames} frames at {FPS:g} fps (< {MIN_FRAMES})")
    feats = motion_to_features(motion).astype(np.float32)
    if not np.isfinite(feats).all():
        raise AnyActError("features contain NaN or inf")
    return Take(file, dataset, content, style, feats, source, list(captions), tuple(group), dict(meta or {}))


# ---- archives ---------------------------------------------------------------------------------

def unpack_archive(archive: Path, dest: Path, stamp: Path, log=print) -> None:
    """Extract `archive` into `dest` unless `stamp` records the archive's sha256 already."""
    if not archive.exists():
        raise TrainingError(f"error: archive {archive} is missing")
    digest = hashlib.sha256(archive.read_bytes()).hexdigest()
    if stamp.exists() and stamp.read_text().strip() == digest:
        return
    log(f"unpacking {archive.name} ...")
    dest.mkdir(parents=True, exist_ok=True)
    with tarfile.open(archive, "r:xz") as tf:
        tf.extractall(dest, filter="data")
    stamp.write_text(digest)


def unpack(shared: Path, raw: Path, log=print) -> list[Path]:
    """Unpack the Bandai archives into `raw`; the Bandai BVH files."""
    src = shared / "data" / "mocap" / "bandai-namco"
    if not src.is_dir():
        raise TrainingError(f"error: {src} not found: `make data` needs the shared mocap archives beside the project")
    raw.mkdir(parents=True, exist_ok=True)
    for name in ARCHIVES:
        unpack_archive(src / name, raw, raw / (name + ".unpacked"), log)
    if not (raw / BANDAI_DIR).is_dir():
        raise TrainingError(f"error: the Bandai archives did not unpack into {raw / BANDAI_DIR}")
    return sorted((raw / BANDAI_DIR).rglob("*.bvh"))


# ---- Bandai-Namco -----------------------------------------------------------------------------

def parse_labels(path: Path) -> tuple[str, str, str]:
    """(dataset, content, style) from the file name, cross-checked with the JSON beside it."""
    m = _NAME.match(path.name)
    if not m:
        raise AnyActError("file name does not follow dataset-N_<content>_<style>_NNN.bvh")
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


def collect_bandai(shared: Path, raw: Path, log=print) -> list[str]:
    return [str(p) for p in unpack(shared, raw, log)]


def load_bandai(path: str) -> Take:
    p = Path(path)
    dataset, content, style = parse_labels(p)
    return take_from_motion(p.name, Motion.load_bvh(p), source="bandai", dataset=dataset, content=content,
                            style=style, captions=captions(content, style), group=(dataset, content))


# ---- CMU subjects 1-7 -------------------------------------------------------------------------

@lru_cache(maxsize=4)
def read_cmu_index(path: str) -> dict[tuple[int, int], str]:
    """(subject, trial) -> motion description, from cmu-index.csv."""
    try:
        with open(path, newline="", encoding="utf-8", errors="replace") as fh:
            rows = list(csv.DictReader(fh))
        return {(int(r["Subject"]), int(r["Trial #"])): r["Motion Description"].strip() for r in rows}
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise AnyActError(f"{path}: unreadable CMU index ({e})") from e


def collect_cmu(shared: Path, raw: Path, log=print) -> list[tuple[str, str, str]]:
    """Unpack the CMU archive into raw/cmu; items (bvh path, cmu-index.csv, output folder)."""
    src = shared / "data" / "mocap" / "cmu-subjects-1-7"
    if not src.is_dir():
        raise TrainingError(f"error: {src} not found: `make data` needs the shared mocap archives beside the project")
    dest = raw / CMU_DIR
    unpack_archive(src / CMU_ARCHIVE, dest, raw / (CMU_ARCHIVE + ".unpacked"), log)
    index = dest / "cmu-index.csv"
    if not index.exists():
        raise TrainingError(f"error: {index} missing from {CMU_ARCHIVE}")
    out = raw / CMU_RETARGETED
    out.mkdir(parents=True, exist_ok=True)
    return [(str(p), str(index), str(out)) for p in sorted((dest / "All_BVH").rglob("*.bvh"))]


def load_cmu(item: tuple[str, str, str]) -> Take:
    from .mocap_readers import longest_clean_run, read_bvh_take
    from .retarget import CC_BASE_RIG, retarget

    path, index, out = (Path(x) for x in item)
    m = _CMU_NAME.match(path.name)
    if not m:
        raise AnyActError("file name does not follow SSS_TT.bvh (CMU subject_trial)")
    subject, trial = int(m.group(1)), int(m.group(2))
    desc = read_cmu_index(str(index)).get((subject, trial))
    if desc is None:
        raise AnyActError(f"trial {subject}_{trial} is not in {index.name}")
    try:
        content, caps = cmu_captions(desc)
    except KeyError as e:
        raise AnyActError(str(e.args[0])) from None
    take = read_bvh_take(path)
    start, stop, cuts = longest_clean_run(take, list(CC_BASE_RIG.joints.values()))
    if cuts and (stop - start) / take.fps < MIN_CLEAN_SECONDS:
        raise AnyActError(f"{cuts} corrupt frame steps (a joint faster than 15 m/s); the longest clean run is "
                          f"{(stop - start) / take.fps:.2f} s < {MIN_CLEAN_SECONDS} s")
    name = f"cmu_{subject:02d}_{trial:02d}.bvh"
    retarget(take.slice(start, stop), CC_BASE_RIG).save_bvh(out / name)
    motion = Motion.load_bvh(out / name)  # exactly what tests and later stages read back
    meta = {"subject": subject, "trial": trial, "description": desc,
            "original": f"{path.parent.name}/{path.name}", "source_frames": take.num_frames,
            "source_fps": take.fps, "kept_frames": [start, stop], "discontinuities": cuts}
    return take_from_motion(name, motion, source="cmu", dataset="cmu", content=content, style="normal",
                            captions=caps, group=(content,), meta=meta)


def _cmu_label(item) -> str:
    return Path(item[0]).name


# The registry: a further source (e.g. procedural motion from synth_motion.py) is one more line.
SOURCES: dict[str, Source] = {s.name: s for s in (
    Source("bandai", collect_bandai, load_bandai, split_salt=""),
    Source("cmu", collect_cmu, load_cmu, label=_cmu_label),
)}


# ---- the build --------------------------------------------------------------------------------

def process_item(job: tuple[str, Any], sources: dict[str, Source] | None = None) -> tuple[str, str, Take | None, str | None]:
    """(source, item) -> (source, label, take, None) or (source, label, None, reason)."""
    name, item = job
    src = (sources or SOURCES)[name]
    label = src.label(item)
    try:
        return name, label, src.load(item), None
    except (AnyActError, ValueError) as e:
        msg = str(e)
        for prefix in (f"{item}: ", f"{Path(str(item[0] if isinstance(item, tuple) else item))}: "):
            if msg.startswith(prefix):
                msg = msg[len(prefix):]
        return name, label, None, msg


def process_file(path: str) -> tuple[str, Take | None, str | None]:
    """One Bandai take. Returns (path, take, None) or (path, None, reason)."""
    _, _, take, reason = process_item(("bandai", path))
    return path, take, reason


def split_takes(takes: list[Take], seed: int, salt: str = "") -> dict[str, str]:
    """Seeded split by take, stratified by `Take.stratum()` (Bandai: (dataset, content)): ~80/10/10,
    >= 1 val and test each for groups of >= 3 takes. The seed stream is `seed` itself when `salt`
    is empty (the Bandai split), else f"{seed}:{salt}"."""
    groups: dict[tuple, list[str]] = {}
    for t in takes:
        groups.setdefault(t.stratum(), []).append(t.file)
    rng = random.Random(seed if not salt else f"{seed}:{salt}")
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


def _hours(frames: int) -> float:
    return round(frames / FPS / 3600, 3)


def build(files: list[Path] | dict[str, list], out: Path, seed: int = 0, workers: int = 2, log=print,
          sources: dict[str, Source] | None = None) -> dict:
    """Process the takes into `out` (the processed folder). `files`: Bandai BVH paths, or
    {source name: work items}; `sources`: the registry (default SOURCES; with workers > 1 its
    functions must be picklable). Returns the manifest."""
    t0 = time.time()
    registry = SOURCES if sources is None else sources
    items = {"bandai": [str(f) for f in files]} if not isinstance(files, dict) else files
    unknown = [s for s in items if s not in registry]
    if unknown:
        raise ValueError(f"unknown source(s) {unknown}; known: {sorted(registry)}")
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(s, it) for s in items for it in items[s]]
    if workers > 1:
        with ProcessPoolExecutor(workers) as ex:
            fn = process_item if sources is None else partial(process_item, sources=registry)
            results = list(ex.map(fn, jobs, chunksize=16))
    else:
        results = [process_item(j, registry) for j in jobs]
    takes: list[Take] = []
    rejected: list[dict] = []
    for source, label, take, reason in results:
        if take is None:
            rejected.append({"file": label, "source": source, "reason": reason})
            log(f"rejected {label} ({source}): {reason}")
        else:
            takes.append(take)
    if not takes:
        raise TrainingError(f"error: none of the {len(jobs)} files could be used")
    names = [t.file for t in takes]
    dup = sorted({n for n in names if names.count(n) > 1}) if len(set(names)) != len(names) else []
    if dup:
        raise TrainingError(f"error: take names used twice: {dup[:5]}")
    split: dict[str, str] = {}
    for name in items:
        mine = [t for t in takes if t.source == name]
        src = registry[name]
        if src.train_only:
            split.update({t.file: "train" for t in mine})
        else:
            split.update(split_takes(mine, seed, name if src.split_salt is None else src.split_salt))
    manifest_takes = []
    summary = {}
    per_source: dict[str, dict] = {
        s: {"files_seen": len(items[s]), "takes_used": sum(t.source == s for t in takes),
            "rejected": sum(r["source"] == s for r in rejected)} for s in items}
    for name in SPLITS:
        sel = [t for t in takes if split[t.file] == name]
        lengths = np.array([len(t.features) for t in sel], dtype=np.int64)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64) if len(sel) else np.zeros(0, np.int64)
        feats = np.concatenate([t.features for t in sel]) if sel else np.zeros((0, FEATURE_DIM), np.float32)
        np.savez(out / f"{name}.npz", features=feats, starts=starts, lengths=lengths,
                 names=np.array([t.file for t in sel]))
        summary[name] = {"takes": len(sel), "frames": int(lengths.sum()), "hours": _hours(int(lengths.sum()))}
        for s in items:
            fr = int(sum(len(t.features) for t in sel if t.source == s))
            per_source[s][name] = {"takes": sum(t.source == s for t in sel), "frames": fr, "hours": _hours(fr)}
        if name == "train":
            mean = feats.mean(0)
            std = np.maximum(feats.std(0), 1e-3)
            np.savez(out / "stats.npz", mean=mean.astype(np.float32), std=std.astype(np.float32))
        for t, n in zip(sel, lengths):
            manifest_takes.append({"file": t.file, "dataset": t.dataset, "content": t.content, "style": t.style,
                                   "split": name, "frames": int(n), "seconds": round(int(n) / FPS, 3),
                                   "captions": t.captions, "source": t.source, **t.meta})
    for d in per_source.values():
        fr = sum(d[k]["frames"] for k in SPLITS)
        d["total"] = {"takes": d["takes_used"], "frames": fr, "hours": _hours(fr)}
    manifest = {"fps": FPS, "feature_dim": FEATURE_DIM, "seed": seed, "files_seen": len(jobs),
                "takes_used": len(takes), "rejected_count": len(rejected), "rejected": rejected,
                "splits": summary, "sources": per_source, "takes": manifest_takes}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    log(f"{len(jobs)} files: {len(takes)} takes used, {len(rejected)} rejected ({time.time() - t0:.0f} s)")
    for name, s in summary.items():
        by = "  ".join(f"{src} {per_source[src][name]['takes']} takes {per_source[src][name]['hours']:.3f} h"
                       for src in items)
        log(f"  {name:5s}: {s['takes']:5d} takes  {s['frames']:7d} frames  {s['hours']:.3f} h   ({by})")
    return manifest


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=Path("../shared"))
    ap.add_argument("--out", type=Path, default=Path("data"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sources", default=",".join(SOURCES), help=f"comma-separated, of {', '.join(SOURCES)}")
    args = ap.parse_args(argv)
    chosen = [s for s in args.sources.split(",") if s]
    bad = [s for s in chosen if s not in SOURCES]
    if bad or not chosen:
        ap.error(f"unknown source(s) {bad}; known: {', '.join(SOURCES)}")
    raw = args.out / "raw"
    items = {s: SOURCES[s].collect(args.shared, raw, print) for s in chosen}
    build(items, args.out / "processed", seed=args.seed, workers=args.workers)
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))
