"""`make data`: bad files are reported by name and reason and counted; splits; captions."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")  # anyact_training needs the [train] extra

from pathlib import Path  # noqa: E402

from anyact_runtime.motion.motion import Motion  # noqa: E402
from anyact_training.data.build import SOURCES, Source, build, take_from_motion  # noqa: E402
from anyact_training.data.captions import CMU_DESCRIPTIONS, captions, cmu_captions  # noqa: E402

pytestmark = pytest.mark.torch


@pytest.mark.data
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


@pytest.mark.data
def test_real_manifest_splits_by_take(manifest, processed):
    takes = manifest["takes"]
    assert manifest["takes_used"] + manifest["rejected_count"] == manifest["files_seen"]
    names = [t["file"] for t in takes]
    assert len(names) == len(set(names))  # each take in exactly one split
    for split in ("train", "val", "test"):
        d = np.load(processed / f"{split}.npz")
        assert int(d["lengths"].sum()) == d["features"].shape[0] == manifest["splits"][split]["frames"]
        assert sorted(d["names"]) == sorted(t["file"] for t in takes if t["split"] == split)
    assert all(len(t["captions"]) == 4 for t in takes)
    # Bandai-Namco: every file seen, 3.86 h of source motion, stratified by content
    bandai = manifest["sources"]["bandai"]
    assert bandai["takes_used"] + bandai["rejected"] == bandai["files_seen"] == 3076
    assert 3.7 < bandai["total"]["hours"] < 3.95
    contents = {(t["dataset"], t["content"]) for t in takes if t["split"] == "val" and t["source"] == "bandai"}
    assert len(contents) >= 20  # stratified: most contents appear in val
    # per source per split, adding up to the split totals
    for split in ("train", "val", "test"):
        assert sum(s[split]["takes"] for s in manifest["sources"].values()) == manifest["splits"][split]["takes"]
        assert sum(s[split]["frames"] for s in manifest["sources"].values()) == manifest["splits"][split]["frames"]
    assert {t["source"] for t in takes} == set(manifest["sources"])


@pytest.mark.data
def test_real_manifest_cmu(manifest, raw_takes):
    """The CMU takes: retargeted BVH on our skeleton beside the raw data, description captions,
    a few takes in val and test, at most 7.4 min of source motion."""
    if "cmu" not in manifest["sources"]:
        pytest.skip("data built without the cmu source")
    cmu = [t for t in manifest["takes"] if t["source"] == "cmu"]
    stats = manifest["sources"]["cmu"]
    assert stats["files_seen"] == 61 and stats["takes_used"] == len(cmu) >= 55
    assert 0.08 < stats["total"]["hours"] <= 0.124
    assert stats["val"]["takes"] >= 3 and stats["test"]["takes"] >= 3
    for t in cmu:
        assert t["file"].startswith("cmu_") and t["dataset"] == "cmu" and t["description"]
        assert t["captions"][0].startswith("a person") and all(c == c.lower() for c in t["captions"])
    walk = next(t for t in cmu if t["description"] == "walk")
    assert walk["captions"][:2] == ["a person walks", "a person walks forward"]
    m = Motion.load_bvh(raw_takes[cmu[0]["file"]])  # loads as a take on our skeleton
    assert m.fps == 60.0
    # the spliced bind pose at the start of 7_03 is cut off
    t703 = next(t for t in cmu if t["file"] == "cmu_07_03.bvh")
    assert t703["kept_frames"] == [1, t703["source_frames"]] and t703["discontinuities"] == 1


def test_cmu_captions():
    content, caps = cmu_captions("Basketball - forward dribble ")
    assert content == "dribble" and len(caps) == 4 and caps[0] == "a person dribbles a basketball forward"
    for desc, (_content, caps) in CMU_DESCRIPTIONS.items():
        assert len(caps) == len(set(caps)) == 4 and all(c == c.lower() and len(c) < 80 for c in caps), desc
    with pytest.raises(KeyError, match="moonwalk"):
        cmu_captions("moonwalk")


@pytest.mark.data
def test_sources_split_separately(tmp_path, raw_takes):
    """A second source does not change the Bandai split, and its takes carry their source."""
    names = sorted(n for n in raw_takes if n.startswith("dataset-2_walk_normal_"))[:12]
    bandai = [raw_takes[n] for n in names]
    alone = build(bandai, tmp_path / "a", workers=1, log=lambda *_: None)
    with_extra = build({"bandai": [str(p) for p in bandai], "extra": [str(p) for p in bandai[:3]]},
                       tmp_path / "b", workers=1, log=lambda *_: None, sources={**SOURCES, "extra": EXTRA})
    split_a = {t["file"]: t["split"] for t in alone["takes"]}
    split_b = {t["file"]: t["split"] for t in with_extra["takes"] if t["source"] == "bandai"}
    assert split_a == split_b
    extra = [t for t in with_extra["takes"] if t["source"] == "extra"]
    assert len(extra) == 3 and all(t["split"] == "train" and t["file"].startswith("extra_") for t in extra)
    assert with_extra["sources"]["extra"]["train"]["takes"] == 3


def _load_extra(path: str):
    m = Motion.load_bvh(path)
    return take_from_motion("extra_" + Path(path).name, m, source="extra", dataset="extra", content="walk",
                            style="normal", captions=["a person walks"] * 4)


EXTRA = Source("extra", lambda shared, raw, log: [], _load_extra, train_only=True)


def test_captions_phrasings():
    c = captions("walk-turn-left", "elderly")
    assert c[0] == "an elderly person walks and turns left"
    assert "someone old walking, turning to the left" in c
    assert len(set(c)) == 4
    with pytest.raises(KeyError, match="moonwalk"):
        captions("moonwalk", "normal")
