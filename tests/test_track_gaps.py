"""The gap fill of path A's tracker (:func:`anyact_runtime.vfe.track_blend.fill_gaps`): known
answers on hand-made tracks (the rendered-clip case is in test_tracking.py)."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_runtime.cue.keypoints import Keyframe
from anyact_runtime.vfe.track_blend import fill_gaps
from anyact_runtime.vfe.tracker_params import TrackerParams


def test_gaps_between_close_keyframes_are_interpolated():
    """A joint masked between two of its keyframes at most ``max_span`` frames apart is placed on the
    line, in time, between where it was last and next seen (a tracked frame or the click), with the
    given confidence; gaps before its first keyframe, after its last, or between keyframes farther
    apart stay masked, and nothing valid is moved."""
    frames = list(range(0, 31))
    kfs = [Keyframe(0, {"root": (0.5, 0.5), "head": (5.0, 5.0)}), Keyframe(10, {"root": (10.5, 0.5)}),
           Keyframe(30, {"root": (30.5, 0.5), "head": (9.0, 5.0)})]
    joints = np.zeros((31, 10, 2))
    joints[:, 0, 0] = np.arange(31) + 0.5
    joints[:, 0, 1] = 0.5
    mask = np.zeros((31, 10), bool)
    mask[:, 0] = True
    mask[[0, 30], 1] = True
    joints[[0, 30], 1] = [(5.0, 5.0), (9.0, 5.0)]
    conf = np.where(mask, 0.8, 0.0)
    mask[3:7, 0] = False           # lost between keyframes 0 and 10: frames 2 and 7 were tracked
    joints[3:7, 0] = 99.0          # whatever a lost track left there
    mask[12:20, 0] = False         # between keyframes 10 and 30 (20 frames apart)
    out, m, c, filled = fill_gaps(frames, kfs, joints, mask, conf, max_span=10, fill_conf=0.1)
    assert m[3:7, 0].all() and filled[3:7, 0].all() and c[3:7, 0] == pytest.approx(0.1)
    assert out[3:7, 0, 0] == pytest.approx(np.arange(3, 7) + 0.5) and out[3:7, 0, 1] == pytest.approx(0.5)
    assert not m[12:20, 0].any() and not m[1:30, 1].any()    # keyframes too far apart: still masked
    assert filled.sum() == 4 and (out[mask] == joints[mask]).all() and (c[mask] == conf[mask]).all()
    out, m, _, filled = fill_gaps(frames, kfs, joints, mask, conf, max_span=20, fill_conf=0.1)
    assert m[12:20, 0].all() and out[12:20, 0, 0] == pytest.approx(np.arange(12, 20) + 0.5)
    assert not m[1:30, 1].any()    # the head's keyframes are 30 frames apart
    out, m, _, _ = fill_gaps(frames, kfs, joints, mask, conf, max_span=30, fill_conf=0.1)
    assert m[:, 1].all() and out[15, 1] == pytest.approx([7.0, 5.0])   # halfway between its two clicks
    with pytest.raises(ValueError, match="gap_fill_seconds"):
        TrackerParams(gap_fill_seconds=-1.0)
