"""The animal head on frozen BlazePose features (issue 11 §5): the exported single graph
(anyact_export.vfe_bp: Transpose + the cut landmark graph + the head) computes what the torch head
computes on the cut backbone's features, and the runtime's KeypointHead runs it unchanged."""
import numpy as np
import pytest
import torch

from anyact_runtime.sessions import session

pytestmark = pytest.mark.torch


def test_single_graph_matches_backbone_then_torch_head(tmp_path):
    from anyact_export.vfe_bp import build_graph
    from anyact_training.models.keypoint_head import FeatureHead, FeatureHeadConfig
    from anyact_training.stages.train_keypoints_bp import cut_backbone, run_backbone
    torch.manual_seed(0)
    head = FeatureHead(FeatureHeadConfig(width=16, blocks=1)).eval()
    graph = tmp_path / "animal.onnx"
    build_graph(head, graph)
    img = np.random.default_rng(0).random((1, 3, 256, 256)).astype(np.float32)
    fine, coarse = run_backbone(session(cut_backbone(tmp_path / "backbone.onnx")), img)
    with torch.no_grad():
        want = head(torch.from_numpy(fine.astype(np.float32)), torch.from_numpy(coarse.astype(np.float32))).numpy()
    got = session(graph).run(None, {"image": img})[0]
    assert got.shape == (1, 17, 64, 64)
    # the features were rounded to float16 on the torch side only
    np.testing.assert_allclose(got, want, atol=2e-3)


def test_the_card_records_how_each_feature_folder_was_made(tmp_path):
    """features.json (written by `train_keypoints_bp features`) reaches the card through the run's
    arguments, in both forms a checkpoint may hold them; a folder without it says so."""
    from argparse import Namespace

    from anyact_export.vfe_bp import features_meta
    from anyact_training.stages.train_keypoints_bp import write_features_meta
    a, b = tmp_path / "f0", tmp_path / "f1"
    a.mkdir()
    b.mkdir()
    write_features_meta(a, Namespace(data=tmp_path / "r", kinds=["animal"], scale=[0.75, 1.25], limit=None, seed=1,
                                     bystanders=0.5, bystander_source=None), 7)
    for extra in ([str(b)], f"[PosixPath('{b}')]"):
        got = features_meta({"features": str(a), "extra": extra})
        assert got[0]["bystanders"] == 0.5 and got[0]["with_a_bystander"] == 7 and got[0]["seed"] == 1
        assert got[0]["bystander_source"] == str(tmp_path / "r")  # the render set itself when no source is named
        assert got[1] == {"folder": str(b), "recorded": False}
    assert features_meta({"features": str(b)}) == [{"folder": str(b), "recorded": False}]
