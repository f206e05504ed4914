"""`make data`: bad files are reported by name and reason and counted; splits; captions."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")  # anyact_training needs the [train] extra

from anyact_training.captions import captions  # noqa: E402
from anyact_training.data import build  # noqa: E402


def test_bad_files_are_reported_and_counted(tmp_path, raw_takes):
    src = tmp_path / "takes"
    src.mkdir()
    good = ["dataset-2_walk_normal_001.bvh", "dataset-2_run_active_012.bvh", "dataset-2_wave-left-hand_elderly_006.bvh"]
    for name in good:
        shutil.copy(raw_takes[name], src / name)
    text = raw_takes["dataset-2_walk_normal_001.bvh"].read_text()
    (src / "dataset-2_walk_normal_901.bvh").write_text(text[: len(text) // 2])               # truncated
    (src / "dataset-2_walk_normal_902.bvh").write_text(text.replace("JOINT Chest", "JOINT Torso"))  # unknown joint
    head = text.split("MOTION")[0]
    (src / "dataset-2_walk_normal_903.bvh").write_text(head + "MOTION\nFrames: 0\nFrame Time: 0.0333333\n")  # zero frames
    lines = text.splitlines()
    i = lines.index("MOTION") + 5
    lines[i] = " ".join(["nan"] + lines[i].split()[1:])
    (src / "dataset-2_walk_normal_904.bvh").write_text("\n".join(lines) + "\n")              # NaN
    (src / "mystery_take.bvh").write_text(text)                                              # unlabelled
    logs = []
    files = sorted(src.glob("*.bvh"))
    man = build(files, tmp_path / "out", workers=1, log=logs.append)
    reasons = {r["file"]: r["reason"] for r in man["rejected"]}
    assert man["files_seen"] == 8 and man["takes_used"] == 3 and man["rejected_count"] == 5
    assert "truncated" in reasons["dataset-2_walk_normal_901.bvh"] or "HIERARCHY" in reasons["dataset-2_walk_normal_901.bvh"]
    assert "Torso" in reasons["dataset-2_walk_normal_902.bvh"]
    assert "zero frames" in reasons["dataset-2_walk_normal_903.bvh"]
    assert "non-finite" in reasons["dataset-2_walk_normal_904.bvh"]
    assert "file name" in reasons["mystery_take.bvh"]
    assert all(any(f in line for line in logs) for f in reasons)  # printed, by name
    saved = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert saved["rejected_count"] == 5


def test_real_manifest_splits_by_take(manifest, processed):
    takes = manifest["takes"]
    assert manifest["takes_used"] + manifest["rejected_count"] == manifest["files_seen"] == 3076
    names = [t["file"] for t in takes]
    assert len(names) == len(set(names))  # each take in exactly one split
    for split in ("train", "val", "test"):
        d = np.load(processed / f"{split}.npz")
        assert int(d["lengths"].sum()) == d["features"].shape[0] == manifest["splits"][split]["frames"]
    hours = sum(s["hours"] for s in manifest["splits"].values())
    assert 3.7 < hours < 3.95  # 3.86 h of source motion
    contents = {(t["dataset"], t["content"]) for t in takes if t["split"] == "val"}
    assert len(contents) >= 20  # stratified: most contents appear in val


def test_captions_phrasings():
    c = captions("walk-turn-left", "elderly")
    assert c[0] == "an elderly person walks and turns left"
    assert "someone old walking, turning to the left" in c
    assert len(set(c)) == 4
    with pytest.raises(KeyError, match="moonwalk"):
        captions("moonwalk", "normal")
