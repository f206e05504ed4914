"""`make ood-data`: HDM05 cut actions retargeted onto our skeleton, for EVALUATION ONLY.

    python -m anyact_training.data.ood_data --shared ../shared --out data

HDM05 (M. Müller, T. Röder, M. Clausen, B. Eberhardt, B. Krüger, A. Weber, "Documentation Mocap
Database HDM05", Technical report CG-2007-2, Universität Bonn, 2007; CC BY-SA 3.0) is never mixed
into training: it measures how well a cue of never-seen motion is followed. Nothing here is ever
committed.

Writes:
  data/raw/hdm05/...               the unpacked ASF/AMC pairs (train/<k>/, test/<k>/ folds of the cut)
  data/ood/hdm05/<class>.npz       per class, takes concatenated at 20 fps: rotations (N, 22, 3, 3),
                                   root_positions (N, 3), joints (N, 22, 3) float32, starts, lengths,
                                   names, actors, folds
  data/ood/hdm05/index.json        every take (name, class, actor, fold, frames, seconds, source frames,
                                   kept range) and every rejected file with its reason
``load_hdm05(root)`` reads it back as a list of {name, cls, actor, fold, motion (Motion, 20 fps)}.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

from anyact_runtime.errors import AnyActError
from anyact_runtime.motion.features import FPS
from anyact_runtime.motion.motion import Motion

from ..errors import TrainingError, run_main
from .asf_amc import HDM05_FPS, read_asf, read_asf_amc
from .build import unpack_archive
from .mocap_readers import longest_clean_run
from .retarget import ASF31_RIG, retarget

ARCHIVE = "hdm05-cuts-amc.tar.xz"
CREDIT = ("HDM05: M. Mueller, T. Roeder, M. Clausen, B. Eberhardt, B. Krueger, A. Weber, \"Documentation Mocap "
          "Database HDM05\", Technical report CG-2007-2, Universitaet Bonn, 2007. CC BY-SA 3.0; evaluation only.")
MIN_SECONDS = 0.5
_AMC = re.compile(r"^HDM_([a-z]+)_(.+)_(\d+)_(\d+)\.amc$")


def parse_name(path: Path) -> tuple[str, str, str, float]:
    """HDM_<actor>_<class>_<nnn>_<fps>.amc -> (name, class, actor, fps)."""
    m = _AMC.match(path.name)
    if not m:
        raise AnyActError(f"{path}: file name does not follow HDM_<actor>_<class>_<nnn>_<fps>.amc")
    actor, cls, num, fps = m.groups()
    return f"HDM_{actor}_{cls}_{num}", cls, actor, float(fps)


def convert(raw: Path, log=print) -> tuple[list[dict], list[dict]]:
    """Every AMC under `raw` -> (takes with their 20 fps Motion, rejected files with reasons)."""
    takes, rejected = [], []
    skeletons: dict[Path, object] = {}
    amcs = sorted(raw.rglob("*.amc"))
    if not amcs:
        raise TrainingError(f"error: no .amc file under {raw}")
    for amc in amcs:
        try:
            name, cls, actor, fps = parse_name(amc)
            if abs(fps - HDM05_FPS) > 1e-6:
                raise AnyActError(f"{amc}: {fps:g} fps in the name, expected {HDM05_FPS:g}")
            asf = amc.parent / f"HDM_{actor}.asf"
            if not asf.exists():
                raise AnyActError(f"{amc}: its skeleton {asf.name} is not in the same folder")
            if asf not in skeletons:
                skeletons[asf] = read_asf(asf)
            take = read_asf_amc(asf, amc, fps=fps, skeleton=skeletons[asf])
            start, stop, cuts = longest_clean_run(take, list(ASF31_RIG.joints.values()))
            if cuts and (stop - start) / take.fps < MIN_SECONDS:
                raise AnyActError(f"{amc}: {cuts} corrupt frame steps; longest clean run {(stop - start) / take.fps:.2f} s")
            motion = retarget(take.slice(start, stop), ASF31_RIG).resample(FPS)
            takes.append({"name": name, "cls": cls, "actor": actor, "fold": amc.parent.parent.name,
                          "motion": motion, "source_frames": take.num_frames, "kept_frames": [start, stop],
                          "discontinuities": cuts})
        except AnyActError as e:
            msg = str(e)
            rejected.append({"file": amc.name, "reason": msg.split(": ", 1)[1] if msg.startswith(str(amc)) else msg})
            log(f"rejected {amc.name}: {rejected[-1]['reason']}")
    return takes, rejected


def write(takes: list[dict], rejected: list[dict], out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.npz"):
        old.unlink()
    index = {"credit": CREDIT, "fps": FPS, "takes": [], "classes": {}, "rejected": rejected}
    for cls in sorted({t["cls"] for t in takes}):
        sel = [t for t in takes if t["cls"] == cls]
        lengths = np.array([t["motion"].num_frames for t in sel], np.int64)
        np.savez(out / f"{cls}.npz",
                 rotations=np.concatenate([t["motion"].rotations for t in sel]),
                 root_positions=np.concatenate([t["motion"].root_positions for t in sel]),
                 joints=np.concatenate([t["motion"].joints() for t in sel]).astype(np.float32),
                 starts=np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64), lengths=lengths,
                 names=np.array([t["name"] for t in sel]), actors=np.array([t["actor"] for t in sel]),
                 folds=np.array([t["fold"] for t in sel]))
        index["classes"][cls] = {"file": f"{cls}.npz", "takes": len(sel),
                                 "seconds": round(float(lengths.sum()) / FPS, 2)}
        for t, n in zip(sel, lengths):
            index["takes"].append({"name": t["name"], "cls": cls, "actor": t["actor"], "fold": t["fold"],
                                   "frames": int(n), "seconds": round(int(n) / FPS, 3),
                                   "source_frames": t["source_frames"], "kept_frames": t["kept_frames"],
                                   "discontinuities": t["discontinuities"]})
    index["total_takes"] = len(takes)
    index["total_minutes"] = round(sum(t["seconds"] for t in index["takes"]) / 60, 2)
    (out / "index.json").write_text(json.dumps(index, indent=1))
    return index


def load_hdm05(root: str | Path) -> list[dict]:
    """`make ood-data` output (data/ood/hdm05) -> [{name, cls, actor, fold, motion}] with each
    motion a Motion on our skeleton at 20 fps. AnyActError if the folder or a file is missing."""
    root = Path(root)
    idx_path = root / "index.json"
    if not idx_path.exists():
        raise AnyActError(f"{idx_path}: not found: run `make ood-data`")
    try:
        index = json.loads(idx_path.read_text())
        classes = index["classes"]
    except (ValueError, KeyError) as e:
        raise AnyActError(f"{idx_path}: unreadable index ({e}): run `make ood-data` again") from e
    out = []
    for cls, info in classes.items():
        path = root / info["file"]
        try:
            d = np.load(path)
            rot, root_pos, starts, lengths = d["rotations"], d["root_positions"], d["starts"], d["lengths"]
            names, actors, folds = d["names"], d["actors"], d["folds"]
        except (OSError, KeyError, ValueError) as e:
            raise AnyActError(f"{path}: unreadable ({e}): run `make ood-data` again") from e
        for i in range(len(names)):
            s, n = int(starts[i]), int(lengths[i])
            out.append({"name": str(names[i]), "cls": cls, "actor": str(actors[i]), "fold": str(folds[i]),
                        "motion": Motion(rot[s:s + n], root_pos[s:s + n], float(index["fps"]))})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=Path("../shared"))
    ap.add_argument("--out", type=Path, default=Path("data"))
    args = ap.parse_args(argv)
    t0 = time.time()
    src = args.shared / "data" / "mocap" / "hdm05-cuts"
    if not src.is_dir():
        raise TrainingError(f"error: {src} not found: `make ood-data` needs the shared HDM05 archive beside the project")
    raw = args.out / "raw"
    raw.mkdir(parents=True, exist_ok=True)
    unpack_archive(src / ARCHIVE, raw / "hdm05", raw / (ARCHIVE + ".unpacked"))
    takes, rejected = convert(raw / "hdm05")
    index = write(takes, rejected, args.out / "ood" / "hdm05")
    print(f"HDM05: {index['total_takes']} takes ({index['total_minutes']} min at {FPS:g} fps), "
          f"{len(rejected)} rejected, {len(index['classes'])} classes ({time.time() - t0:.0f} s)")
    for cls, info in index["classes"].items():
        print(f"  {cls:30s} {info['takes']:4d} takes  {info['seconds']:7.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))
