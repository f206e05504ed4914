"""Path B (learned keypoint heads): graph parity, decoding, letterboxing, the keypoint mapping
tables, smoothing, the training augmentation and the router's errors."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from anyact_runtime.cue.keypoint_sets import AP10K, COCO17, FLIP_PAIRS, flip_permutation, to_cue
from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
from anyact_runtime.vfe.heads import HeadError, KeypointHead, OneEuro, decode_heatmaps, letterbox

torch = pytest.importorskip("torch")

from anyact_export.vfe import export_head, tiny_head  # noqa: E402
from anyact_training.models.keypoint_head import gaussian_targets  # noqa: E402
from anyact_training.stages.train_keypoints import augment, pck  # noqa: E402

pytestmark = pytest.mark.torch


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("vfe")
    for kind, seed in (("human", 0), ("animal", 1)):
        m = tiny_head(seed=seed)
        names = COCO17 if kind == "human" else AP10K
        export_head(m, d / f"{kind}.onnx", {"kind": kind, "keypoints": list(names)})
    return d


def test_graph_matches_torch(tiny_dir):
    m = tiny_head(seed=0)
    head = KeypointHead("human", tiny_dir)
    rng = np.random.default_rng(0)
    for b in (1, 3):
        img = rng.integers(0, 256, (b, 64, 64, 3), dtype=np.uint8)
        with torch.no_grad():
            ref = m(torch.from_numpy(img).permute(0, 3, 1, 2).float() / 255.0).numpy()
        got = head.heatmaps(img)
        assert got.shape == (b, 17, 16, 16)
        assert np.abs(got - ref).max() < 1e-4


def test_decode_subpixel_known_answer():
    for x, y in ((20.3, 41.7), (5.9, 60.2), (33.0, 33.0)):
        kp = torch.tensor([[[x, y]]])
        hm = gaussian_targets(kp, torch.ones(1, 1), 64, 1, sigma=1.5)[0].numpy()
        p, c = decode_heatmaps(hm, 1.0)
        assert np.abs(p[0] - [x, y]).max() < 0.12
        assert c[0] > 0.75
    # stride: a map at stride 4 reports input pixels
    hm = gaussian_targets(torch.tensor([[[50.0, 22.0]]]), torch.ones(1, 1), 128, 4)[0].numpy()
    p, _ = decode_heatmaps(hm, 4.0)
    assert np.abs(p[0] - [50, 22]).max() < 0.6


def test_letterbox_maps_back_to_image_pixels():
    img = np.full((200, 300, 3), 127, np.uint8)  # the padding's grey, so only the dot stands out
    cv2.circle(img, (210, 70), 3, (255, 255, 255), -1)  # centred on pixel (70, 210): continuous (210.5, 70.5)
    for box in ((150, 100, 300), (200, 80, 60)):
        crop, back = letterbox(img, box, 64)
        ys, xs = np.nonzero(crop[..., 0] > 129)
        w = crop[ys, xs, 0].astype(float) - 127
        c = np.array([(xs * w).sum() / w.sum() + 0.5, (ys * w).sum() / w.sum() + 0.5])
        p = back[:, :2] @ c + back[:, 2]
        assert np.abs(p - [210.5, 70.5]).max() < 0.6 * box[2] / 64 + 0.2


def test_mapping_tables():
    for kind, names in (("human", COCO17), ("animal", AP10K)):
        pts = np.zeros((1, 17, 2))
        for i in range(17):
            pts[0, i] = (i, 10 * i)
        conf = np.ones((1, 17))
        j, c = to_cue(pts, conf, kind)
        assert j.shape == (1, 10, 2) and c.shape == (1, 10)
        hips = [names.index("l_hip"), names.index("r_hip")]
        assert np.allclose(j[0, 0], pts[0, hips].mean(0))
        wrist = "l_wrist" if kind == "human" else "l_front_paw"
        assert np.allclose(j[0, CUE_JOINT_NAMES.index("l_wrist")], pts[0, names.index(wrist)])
        ankle = "r_ankle" if kind == "human" else "r_back_paw"
        assert np.allclose(j[0, CUE_JOINT_NAMES.index("r_ankle")], pts[0, names.index(ankle)])
    # root needs both hips; head uses any confident face point; the animal head falls back to the neck
    conf = np.ones((1, 17))
    conf[0, COCO17.index("l_hip")] = 0.1
    _, c = to_cue(np.zeros((1, 17, 2)), conf, "human")
    assert c[0, 0] == pytest.approx(0.1)
    pts = np.zeros((1, 17, 2))
    pts[0, AP10K.index("neck")] = (7, 8)
    conf = np.ones((1, 17))
    for n in ("nose", "l_eye", "r_eye"):
        conf[0, AP10K.index(n)] = 0.05
    j, c = to_cue(pts, conf, "animal")
    assert np.allclose(j[0, 1], (7, 8)) and c[0, 1] == 1.0
    with pytest.raises(ValueError, match="keypoint set"):
        to_cue(pts, conf, "robot")
    with pytest.raises(ValueError, match="expected"):
        to_cue(np.zeros((1, 16, 2)), np.zeros((1, 16)), "human")


def test_flip_pairs_are_left_right():
    for kind, names in (("human", COCO17), ("animal", AP10K)):
        for a, b in FLIP_PAIRS[kind]:
            assert names[a].replace("l_", "X_") == names[b].replace("r_", "X_")
        unpaired = set(range(17)) - {i for p in FLIP_PAIRS[kind] for i in p}
        assert all(not (names[i].startswith("l_") or names[i].startswith("r_")) for i in unpaired)


def test_flip_permutation_is_an_involution_that_swaps_the_pairs():
    for kind, names in (("human", COCO17), ("animal", AP10K)):
        perm = flip_permutation(kind)
        assert sorted(perm) == list(range(len(names))) and (perm[perm] == np.arange(len(names))).all()
        assert names[perm[names.index("l_knee")]] == "r_knee"
        assert perm[names.index("nose")] == names.index("nose")


@pytest.mark.parametrize("kind", ["human", "animal"])
def test_flip_test_heatmaps_mirror_with_the_image(tiny_dir, kind):
    """With the flip test, a mirrored crop gives the mirrored heatmaps, left and right swapped
    (exactly: the two passes trade places), which a wrong axis or a wrong swap would break; without
    it the crop's heatmaps are the graph's own."""
    rng = np.random.default_rng(4)
    crop = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    mirrored = np.ascontiguousarray(crop[:, ::-1])
    perm = flip_permutation(kind)
    plain, flipped = KeypointHead(kind, tiny_dir, flip_test=False), KeypointHead(kind, tiny_dir, flip_test=True)
    assert np.array_equal(plain.crop_heatmaps(crop), plain.heatmaps(crop[None])[0])
    a, b = flipped.crop_heatmaps(crop), flipped.crop_heatmaps(mirrored)
    assert np.abs(b - a[perm, :, ::-1]).max() < 1e-6
    assert np.abs(a - plain.crop_heatmaps(crop)).max() > 1e-3  # the tiny head is not itself symmetric
    pa, _ = decode_heatmaps(a, flipped.stride)
    pb, _ = decode_heatmaps(b, flipped.stride)
    assert np.abs(pb[perm, 0] - (64 - pa[:, 0])).max() < 1e-3 and np.abs(pb[perm, 1] - pa[:, 1]).max() < 1e-3


def test_one_euro_keeps_constants_and_masks():
    x = np.full((30, 2, 2), 5.0)
    x[10:, 1] = 9.0
    valid = np.ones((30, 2), bool)
    valid[12, 0] = False
    x[12, 0] = -100.0
    y = OneEuro()(x, valid, 20.0)
    assert np.allclose(y[:, 0][valid[:, 0]], 5.0)
    assert y[12, 0, 0] == -100.0  # invalid samples untouched
    assert y[-1, 1, 0] == pytest.approx(9.0, abs=0.05)  # converges after a step
    noisy = 5 + np.random.default_rng(0).normal(0, 1, (200, 1, 2))
    sm = OneEuro()(noisy, np.ones((200, 1), bool), 20.0)
    assert np.std(sm[50:]) < 0.6 * np.std(noisy[50:])


def test_augment_moves_image_and_keypoints_together():
    s = 64
    rng = np.random.default_rng(3)
    imgs = np.zeros((6, s, s, 3), np.uint8)
    kp = rng.uniform(20, 44, (6, 17, 2)).astype(np.float32)
    vis = np.zeros((6, 17), bool)
    vis[:, 7] = True
    for b in range(6):
        x, y = kp[b, 7]
        cv2.circle(imgs[b], (int(x), int(y)), 2, (255, 255, 255), -1)
        kp[b, 7] = (int(x) + 0.5, int(y) + 0.5)
    out, kp2, vis2 = augment(imgs, kp, vis, np.random.default_rng(5), flip_permutation("human"))
    for b in range(6):
        j = int(np.flatnonzero(vis2[b].numpy())[0])  # 7 or its flipped partner 8
        assert j in (7, 8)
        m = out[b, 0].numpy()
        ys, xs = np.nonzero(m > 0.5 * m.max())
        c = np.array([xs.mean() + 0.5, ys.mean() + 0.5])
        assert np.abs(c - kp2[b, j].numpy()).max() < 1.5


def test_pck_known_answer():
    kp = np.array([[[0, 0], [100, 0], [0, 50]]], float)
    vis = np.ones((1, 3), bool)
    pred = kp + np.array([[[5, 0], [11, 0], [0, 0]]])  # 10 px threshold: 2 of 3
    res = pck(pred, np.ones((1, 3)), kp, vis)
    assert res["pck@0.1"] == pytest.approx(2 / 3)


def test_missing_and_mismatched_heads(tmp_path, tiny_dir):
    with pytest.raises(HeadError, match="missing"):
        KeypointHead("human", tmp_path)
    with pytest.raises(HeadError, match="unknown"):
        KeypointHead("robot", tiny_dir)
    (tmp_path / "animal.onnx").write_bytes((tiny_dir / "animal.onnx").read_bytes())
    card = json.loads((tiny_dir / "animal.json").read_text())
    card["keypoints"] = list(COCO17)
    (tmp_path / "animal.json").write_text(json.dumps(card))
    with pytest.raises(HeadError, match="do not match"):
        KeypointHead("animal", tmp_path)
