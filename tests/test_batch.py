"""`anyact batch` (runtime/anyact_runtime/batch.py): a manifest of generations on a local process
pool and on a local Ray (started here with num_cpus=2): byte-identical BVHs to generate(),
resumable, a failures manifest naming each bad row."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from anyact_runtime.batch import read_manifest, run_batch
from tests.server_harness import direct_bvh, make_cue_file

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def manifest(tmp_path):
    cue = make_cue_file(tmp_path / "cue.npz", frames=40, seed=3)
    rows = [
        {"output": "out/walk.bvh", "text": "a person walks forward", "options": {"seed": 1, "seconds": 1.2}},
        {"output": "out/jump.bvh", "prompt": "a person jumps in place", "options": {"seed": 2, "seconds": 1.6}},
        {"output": "out/cue.bvh", "cue": "cue.npz", "text": "a person does jumping jacks",
         "options": {"seed": 4, "cue_scale": 2.5}},
        {"output": "out/bad-option.bvh", "text": "hi", "options": {"sed": 1}},
        {"output": "out/missing.bvh", "video": "nope.mp4"},
        {"output": "out/tiny.bvh", "text": "hi", "options": {"seconds": 1e-300}},
        "not an object",
        {"text": "no output"},
    ]
    p = tmp_path / "jobs.jsonl"
    p.write_text("# a comment\n\n" + "\n".join(json.dumps(r) for r in rows) + "\n{broken json\n")
    return p, cue


EXPECTED = {"walk.bvh": dict(text="a person walks forward", seed=1, seconds=1.2),
            "jump.bvh": dict(text="a person jumps in place", seed=2, seconds=1.6)}


def _check_outputs(tmp_path, cue):
    for name, kw in EXPECTED.items():
        assert (tmp_path / "out" / name).read_bytes() == direct_bvh(tmp_path, name, **kw), name
    want = direct_bvh(tmp_path, "cue", text="a person does jumping jacks", cue=str(cue), seed=4, cue_scale=2.5)
    assert (tmp_path / "out" / "cue.bvh").read_bytes() == want
    assert not list((tmp_path / "out").glob(".*part*"))  # no temporary files left


def _failures(path: Path) -> dict:
    return {f["row"]: f for f in map(json.loads, path.read_text().splitlines())}


@pytest.mark.data
def test_pool_batch_resume_and_failures(manifest, tmp_path):
    path, cue = manifest
    res = run_batch(path, workers=2)
    assert (res["done"], res["skipped"], res["failed"], res["rows"]) == (3, 0, 6, 9), res
    _check_outputs(tmp_path, cue)
    fails = _failures(tmp_path / "jobs.failures.jsonl")
    assert sorted(fails) == [4, 5, 6, 7, 8, 9]
    assert "unknown option" in fails[4]["error"] and fails[4]["spec"]["options"] == {"sed": 1}
    assert "video 'nope.mp4': no such file" in fails[5]["error"]
    assert "at least 0.2" in fails[6]["error"]
    assert "not a JSON object" in fails[7]["error"]
    assert "'output'" in fails[8]["error"] and "not JSON" in fails[9]["error"]
    # resumable: a second run skips what is done and re-reports only the bad rows
    mtimes = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "out").iterdir()}
    res = run_batch(path, workers=2)
    assert (res["done"], res["skipped"], res["failed"]) == (0, 3, 6), res
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "out").iterdir()} == mtimes


def test_csv_manifest_and_the_cli(tmp_path):
    import subprocess
    import sys
    p = tmp_path / "m.csv"
    p.write_text("output,text,seed,seconds,options\n"
                 "a.bvh,a person walks forward,1,1.2,\n"
                 'b.bvh,a person jumps in place,,,"{""seed"": 2, ""seconds"": 1.6}"\n'
                 "c.bvh,a person runs,1,abc,\n")
    rows = read_manifest(p)
    assert rows[0] == (1, {"output": "a.bvh", "text": "a person walks forward", "options": {"seed": 1, "seconds": 1.2}})
    assert rows[1][1]["options"] == {"seed": 2, "seconds": 1.6}
    out = subprocess.run([sys.executable, "-m", "anyact_runtime.cli", "batch", str(p), "--workers", "1", "--json"],
                         capture_output=True, text=True, timeout=300, cwd=str(ROOT),
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 2, out.stderr  # one bad row
    res = json.loads(out.stdout)
    assert (res["done"], res["failed"]) == (2, 1), res
    fails = _failures(tmp_path / "m.failures.jsonl")
    assert "seconds must be a number" in fails[3]["error"], fails
    assert (tmp_path / "a.bvh").read_bytes() == direct_bvh(tmp_path, "a", **EXPECTED["walk.bvh"])
    assert (tmp_path / "b.bvh").read_bytes() == direct_bvh(tmp_path, "b", **EXPECTED["jump.bvh"])
    # unknown column: the whole manifest is refused (exit 2, named)
    (tmp_path / "bad.csv").write_text("output,txt\na.bvh,hi\n")
    out = subprocess.run([sys.executable, "-m", "anyact_runtime.cli", "batch", str(tmp_path / "bad.csv")],
                         capture_output=True, text=True, timeout=120, cwd=str(ROOT))
    assert out.returncode == 2 and "unknown CSV column" in out.stderr and "'txt'" in out.stderr, out.stderr


@pytest.mark.data
def test_ray_batch_on_a_local_ray_matches_the_pool(manifest, tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    path, cue = manifest
    # as `anyact batch --ray` starts a local Ray: workers at our priority (Ray's default is +15,
    # which starved the actors 15-20x on a busy machine)
    monkeypatch.setenv("RAY_worker_niceness", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    try:
        res = run_batch(path, use_ray=True, workers=2)
    finally:
        ray.shutdown()
    assert res["backend"] == "ray" and res["ray_workers"] == 2, res
    assert res["ray_worker_niceness"] == [os.nice(0)] * 2, res
    assert (res["done"], res["skipped"], res["failed"]) == (3, 0, 6), res
    _check_outputs(tmp_path, cue)
    assert sorted(_failures(tmp_path / "jobs.failures.jsonl")) == [4, 5, 6, 7, 8, 9]
