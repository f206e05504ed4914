"""The shipped keypoint heads (models/vfe): cards match the graphs, and on freshly rendered
synthetic images (a seed the training set never used) they find the keypoints; the router sends
a rendered person to the human head and the shipped kangaroo demo clip to the animal head."""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from anyact_runtime.resources import models_dir
from anyact_runtime.vfe.heads import THRESHOLD, KeypointHead, decode_heatmaps

VFE = models_dir() / "vfe"


@pytest.mark.parametrize("kind", ["human", "animal"])
def test_card_matches_graph(kind):
    card = json.loads((VFE / f"{kind}.json").read_text())
    assert hashlib.sha256((VFE / card["graph"]["file"]).read_bytes()).hexdigest() == card["graph"]["sha256"]
    assert card["training"]["val"]["pck@0.1"] > 0.5


@pytest.fixture(scope="module")
def renders():
    """20 fresh renders per head, at that head's input size (its card)."""
    pytest.importorskip("pyrender")
    from anyact_runtime.testing.synthetic import procedural_figure
    from anyact_training.synth.renderer import SynthRenderer
    out = {}
    rng = np.random.default_rng(987654)
    joints = procedural_figure(40, 20.0)
    for kind in ("human", "animal"):
        r = SynthRenderer(KeypointHead(kind).size)
        out[kind] = [r.human(joints[i], rng) for i in range(0, 40, 2)] if kind == "human" else [r.animal(rng) for _ in range(20)]
        r.close()
    return out


@pytest.mark.torch
@pytest.mark.render
@pytest.mark.parametrize("kind", ["human", "animal"])
def test_heads_find_keypoints_on_fresh_renders(kind, renders):
    from anyact_training.stages.train_keypoints import pck
    head = KeypointHead(kind)
    imgs = np.stack([s[0] for s in renders[kind]])
    kp = np.stack([s[1] for s in renders[kind]])
    vis = np.stack([s[2] for s in renders[kind]])
    hm = np.concatenate([head.heatmaps(im[None]) for im in imgs])  # one crop at a time, as the runtime runs them
    dec = [decode_heatmaps(h, head.stride) for h in hm]
    res = pck(np.stack([d[0] for d in dec]), np.stack([d[1] for d in dec]), kp, vis, threshold=THRESHOLD)
    assert res["pck@0.1"] > 0.5, res
    assert res["detected"] > 0.5, res


@pytest.mark.torch
@pytest.mark.render
def test_router_tells_people_from_animals(tmp_path):
    """On the project's own renders (the heads' domain): the kangaroo demo clip goes to the
    animal head, a clip of rendered people to the human head. (On real footage the heads are far
    weaker: results/vfe.md.)"""
    pytest.importorskip("pyrender")
    import cv2

    from anyact_runtime.cli import DEMO_CLIP
    from anyact_runtime.render.writers import open_writer
    from anyact_runtime.resources import examples_dir
    from anyact_runtime.testing.synthetic import procedural_figure
    from anyact_runtime.vfe.router import route
    from anyact_training.synth.renderer import SynthRenderer
    kind, scores = route(examples_dir() / DEMO_CLIP)
    assert kind == "animal" and scores["animal"] > scores["human"], scores
    r = SynthRenderer(256)
    rng = np.random.default_rng(4242)
    joints = procedural_figure(8, 10.0)
    writer, path = open_writer(tmp_path / "people.mp4", 10.0, (256, 256))
    for j in joints:
        writer.write(cv2.cvtColor(r.human(j, rng)[0], cv2.COLOR_RGB2BGR))
    writer.release()
    r.close()
    kind, scores = route(path)
    assert kind == "human" and scores["human"] > scores["animal"], scores
