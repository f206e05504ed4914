"""The shipped cue adapter (models/condition): its card, and that it makes generation follow a
cue: on held-out mocap takes filmed by a seeded camera, the motion generated from the cue is much
closer to it (JD-Min) than the text-only motion with the same seed and prompt."""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from anyact_runtime.cue.cue import normalized
from anyact_runtime.generation.generator import generate
from anyact_runtime.geometry.metrics import jd_min
from anyact_runtime.geometry.projection import AugmentParams, project_cue
from anyact_runtime.motion.features import FPS
from anyact_runtime.motion.motion import Motion
from anyact_runtime.resources import models_dir

COND = models_dir() / "condition"


def test_card_matches_graph():
    card = json.loads((COND / "condition.json").read_text())
    graph = COND / card["graph"]["file"]
    assert hashlib.sha256(graph.read_bytes()).hexdigest() == card["graph"]["sha256"]
    assert card["training"]["config"]["stage"] == 2 and card["training"]["config"]["ablation"] == "none"
    assert card["training"]["config"]["lambda_3d"] == 10.0 and card["training"]["config"]["lambda_o"] == 0.01


@pytest.mark.data
def test_cue_guidance_follows_the_cue(test_take_paths):
    takes = [p for p in sorted(test_take_paths) if "walk" in p.name or "run" in p.name or "dance" in p.name][:4]
    assert len(takes) >= 3
    with_cue, text_only = [], []
    for i, path in enumerate(takes):
        m = Motion.load_bvh(path).resample(FPS)
        m = m.slice(0, min(m.num_frames, 120) // 4 * 4)
        cue = project_cue(m.joints(), FPS, np.random.default_rng(i), augment=AugmentParams.none())
        cj, cm = normalized(cue)
        g = generate(text="a person moves", cue=cue, seed=i, refine=0)  # the learned adapter alone
        assert g.num_frames == cj.shape[0]
        t = generate(text="a person moves", seconds=g.num_frames / FPS, seed=i)
        with_cue.append(jd_min(g.joints(), cj, cm)[0])
        text_only.append(jd_min(t.joints(), cj, cm)[0])
    assert np.mean(with_cue) < 0.8 * np.mean(text_only), (with_cue, text_only)
