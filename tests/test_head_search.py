"""Path B's search and crop (no graph: a stub head that answers like a keypoint head would): the
tiles find a character too small for the whole-frame pass, the crop is the card's margin times
the keypoints' extent, the periodic search leaves a crop that locked onto a weaker look-alike,
and the card field that holds the margin (the measurement itself: tests/test_framing.py)."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_runtime.cards import DEFAULT_CROP_MARGIN, CardError, HeadCard
from anyact_runtime.vfe.heads import KeypointHead, detect_clip, search_boxes

W, H = 1280, 720
SIZE = 150.0  # both characters' keypoint extent in frame pixels


class StubHead(KeypointHead):
    """A head whose answer depends on what its square crop covers: a character inside it is found
    with its peak confidence times a framing factor (1 where its extent is 30-70% of the crop, 0.6
    at 15-30%, else 0.2), its 17 keypoints a circle of diameter SIZE around it and its centre."""

    def __init__(self, characters, margin=2.0):  # no graph
        self.kind, self.crop_margin = "animal", margin
        self.characters = characters  # [(x, y, peak confidence)]
        self.passes = []

    def _pass(self, rgb, box):
        self.passes.append(box)
        cx, cy, side = box
        best = (0.05, (cx, cy))
        for x, y, peak in self.characters:
            if abs(x - cx) <= side / 2 and abs(y - cy) <= side / 2:
                r = SIZE / side
                c = peak * (1.0 if 0.3 <= r <= 0.7 else 0.6 if r >= 0.15 else 0.2)
                best = max(best, (c, (x, y)))
        a = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        ring = np.stack([np.cos(a), np.sin(a)], 1)
        pts = np.vstack([ring, [[0.0, 0.0]]]) * SIZE / 2 + best[1]
        return pts, np.full(17, best[0])


FRAME = np.zeros((H, W, 3), np.uint8)


def test_search_boxes_cover_a_wide_frame_with_overlapping_tiles():
    boxes = search_boxes(W, H)
    assert boxes[0] == (640.0, 360.0, 1280.0)  # the whole frame first
    tiles = boxes[1:]
    assert [b[0] for b in tiles] == pytest.approx([360.0, 640.0, 920.0]) and all(b[1:] == (360.0, 720.0) for b in tiles)
    assert tiles[0][0] - 360 == 0 and tiles[-1][0] + 360 == W  # end to end
    assert all(b - a <= 360 for a, b in zip([t[0] for t in tiles], [t[0] for t in tiles[1:]]))  # half a tile
    assert search_boxes(480, 640)[1][1] == pytest.approx(240.0)  # portrait: along y
    assert len(search_boxes(512, 512)) == 1 and len(search_boxes(700, 600)) == 1  # near-square: the frame alone


def test_a_tile_finds_what_the_whole_frame_misses_and_the_crop_uses_the_card_margin():
    head = StubHead([(1100.0, 400.0, 0.9)], margin=2.0)
    pts, conf, box = head.detect(FRAME)
    assert conf.mean() == pytest.approx(0.9)  # the whole frame alone: 0.18, under the 0.3 threshold
    assert box[:2] == pytest.approx((1100.0, 400.0)) and box[2] == pytest.approx(2.0 * SIZE)
    assert head.crop_box(pts, conf, 0.3, W, H)[2] == pytest.approx(2.0 * SIZE)
    head.crop_margin = 1.35
    assert head.crop_box(pts, conf, 0.3, W, H)[2] == pytest.approx(1.35 * SIZE)
    assert head.crop_box(pts, np.full(17, 0.1), 0.3, W, H) is None  # fewer than 3 confident keypoints
    small = pts[:1] + np.linspace(0, 4, 17)[:, None]
    assert head.crop_box(small, conf, 0.3, W, H)[2] == pytest.approx(0.15 * W)  # the floor on the side
    lost = StubHead([])
    assert lost.detect(FRAME)[2] is None  # nothing anywhere: no crop


def test_the_periodic_search_leaves_a_crop_locked_on_a_weaker_look_alike():
    head = StubHead([(300.0, 400.0, 0.45), (1100.0, 400.0, 0.9)])
    on_decoy = (300.0, 400.0, 2.0 * SIZE)
    _, conf, box = head.detect(FRAME, box=on_decoy)
    assert conf.mean() == pytest.approx(0.45) and box[0] == pytest.approx(300.0)  # followed, no search
    assert len(head.passes) == 1
    _, conf, box = head.detect(FRAME, box=on_decoy, search=True)
    assert conf.mean() == pytest.approx(0.9) and box[0] == pytest.approx(1100.0)
    strong = StubHead([(300.0, 400.0, 0.95), (1100.0, 400.0, 0.9)])
    _, conf, box = strong.detect(FRAME, box=on_decoy, search=True)
    assert box[0] == pytest.approx(300.0)  # the followed crop is kept when it is at least as confident


def test_detect_clip_searches_again_at_the_asked_rate():
    head = StubHead([(1100.0, 400.0, 0.9)])
    frames = [FRAME] * 25
    detect_clip(head, frames, fps=10.0, smoother=None)
    followed_only = len(head.passes)
    head.passes.clear()
    joints, mask, conf = detect_clip(head, frames, fps=10.0, smoother=None, research_seconds=0.5)
    # a search is 4 passes (the whole frame, 3 tiles) plus a refinement of each that found the
    # character (here 1 tile): 5. Without research: frame 0 searches, 24 frames follow (29 passes);
    # with it frames 5, 10, 15 and 20 search as well
    assert followed_only == 5 + 24
    assert len(head.passes) == followed_only + 4 * 5
    assert mask.all() and conf == pytest.approx(0.9)
    with pytest.raises(Exception, match="no frames"):
        detect_clip(head, [], fps=10.0)


def test_head_card_crop_margin_default_range_and_round_trip(tmp_path):
    names = ["a", "b", "c"]
    old = HeadCard.from_dict({"input_size": 64, "stride": 4, "keypoints": names})
    assert old.crop_margin == DEFAULT_CROP_MARGIN and "crop_margin" not in old.to_dict()
    new = HeadCard.from_dict({"input_size": 64, "stride": 4, "keypoints": names, "crop_margin": 2.1})
    assert new.write(tmp_path / "animal.json").crop_margin == 2.1
    assert HeadCard.load(tmp_path / "animal.json").crop_margin == 2.1
    for bad in (0.5, 9.0):
        with pytest.raises(CardError, match="crop_margin"):
            HeadCard.from_dict({"input_size": 64, "stride": 4, "keypoints": names, "crop_margin": bad})
    with pytest.raises(CardError, match="crop_margin"):
        HeadCard.from_dict({"input_size": 64, "stride": 4, "keypoints": names, "crop_margin": "wide"})
