"""Blender's own BVH importer reads our files: 22 bones, the frame count, world positions
within 1 mm of ours. Runs when the `blender` binary exists (Debian package `blender`)."""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from anyact_runtime.motion import skeleton as sk
from anyact_runtime.motion.motion import Motion

BLENDER = shutil.which("blender")


@pytest.mark.data
@pytest.mark.skipif(BLENDER is None, reason="blender not installed (apt-get install blender)")
def test_blender_imports_our_bvh(tmp_path, raw_takes):
    m = Motion.load_bvh(raw_takes["dataset-2_wave-right-hand_normal_001.bvh"]).resample(20.0).slice(0, 24)
    bvh = tmp_path / "m.bvh"
    m.save_bvh(bvh)
    out = tmp_path / "blender.json"
    probe = Path(__file__).with_name("blender_probe.py")
    run = subprocess.run([BLENDER, "-b", "--factory-startup", "--python", str(probe), "--", str(bvh), str(out)],
                         capture_output=True, text=True, timeout=300)
    assert out.exists(), run.stdout[-2000:] + run.stderr[-2000:]
    res = json.loads(out.read_text())
    assert sorted(res["bones"]) == sorted(sk.JOINT_NAMES)
    assert len(res["frames"]) == m.num_frames
    ours = m.joints() * 100  # centimetres, y up
    for f, frame in enumerate(res["frames"]):
        for k, name in enumerate(sk.JOINT_NAMES):
            x, y, z = ours[f, k]
            # Blender converts y-up to z-up: (x, y, z) -> (x, -z, y)
            assert np.abs(np.array(frame[name]) - np.array([x, -z, y])).max() < 0.1, (f, name)
