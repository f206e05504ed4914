"""The `anyact` command line: metrics JSON, the demo, errors with exit code 2."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from anyact_runtime.cli import main
from anyact_runtime.cue.cue import Cue
from anyact_runtime.geometry.projection import AugmentParams, CameraParams, project_cue
from anyact_runtime.motion.features import FPS
from anyact_runtime.motion.motion import Motion


@pytest.mark.data
def test_metrics_with_matching_cue(tmp_path, raw_takes, capsys):
    m = Motion.load_bvh(raw_takes["dataset-2_walk_normal_001.bvh"]).resample(FPS)
    bvh = tmp_path / "walk.bvh"
    m.save_bvh(bvh)
    cam = CameraParams.static(roll_deg=(0.0, 0.0), pitch_deg=(20.0, 20.0), distance=(8.0, 8.0), fov_deg=(30.0, 30.0))
    cue = project_cue(m.joints(), FPS, np.random.default_rng(0), camera_params=cam, augment=AugmentParams.none())
    cue_path = tmp_path / "cue.npz"
    cue.save(cue_path)
    assert main(["metrics", str(bvh), "--cue", str(cue_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"jitter", "fsr", "ffl", "fsd", "jd_min", "jd_min_view"}
    # its own far, level-rolled perspective projection at a grid pitch: near one of the views
    assert out["jd_min"] < 0.1
    assert out["fsr"] < 0.05


def test_metrics_errors_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\n")
    assert main(["metrics", str(bad)]) == 2
    assert "no MOTION section" in capsys.readouterr().err
    assert main(["metrics", str(tmp_path / "nope.bvh")]) == 2


@pytest.mark.data
def test_metrics_cue_length_mismatch(tmp_path, raw_takes, capsys):
    m = Motion.load_bvh(raw_takes["dataset-2_walk_normal_001.bvh"]).resample(FPS)
    bvh = tmp_path / "walk.bvh"
    m.save_bvh(bvh)
    cue = Cue(np.zeros((10, 10, 2), np.float32) + np.arange(10)[None, :, None], np.ones((10, 10), bool), 20.0, (64, 64))
    cue.save(tmp_path / "short.npz")
    assert main(["metrics", str(bvh), "--cue", str(tmp_path / "short.npz")]) == 2
    assert "frames" in capsys.readouterr().err


def test_demo_round_trip(tmp_path):
    from tests.conftest import SHARED
    out = subprocess.run([sys.executable, "-m", "anyact_runtime.cli", "roundtrip", "--shared", str(SHARED),
                          "-o", str(tmp_path), "--json"],
                         capture_output=True, text=True, check=True)
    res = json.loads(out.stdout)
    assert res["max_joint_error_mm"] < 1.0
    assert Motion.load_bvh(tmp_path / "roundtrip.bvh").num_frames == res["frames"]
