"""The framing measurement that gives a keypoint head's card its crop margin
(:mod:`anyact_training.synth.framing`): a known answer and bad input."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_training.synth.framing import framing, keypoint_extent

pytestmark = pytest.mark.torch  # the training package (the [train] extra)


def test_framing_known_answer():
    kp = np.zeros((4, 5, 2))
    vis = np.ones((4, 5), bool)
    for i, side in enumerate((20.0, 40.0, 60.0, 80.0)):  # a 100-px image, box sides 20..80 px
        kp[i, 1] = (side, side / 2)
    vis[3, 2:] = False  # two visible keypoints: not measured
    np.testing.assert_allclose(keypoint_extent(kp, vis, 100.0), [0.2, 0.4, 0.6])
    rec = framing(kp, vis, 100.0)
    assert rec["images"] == 3 and rec["extent_median"] == pytest.approx(0.4) and rec["crop_margin"] == pytest.approx(2.5)
    with pytest.raises(ValueError, match="3 visible"):
        framing(kp, np.zeros((4, 5), bool), 100.0)
    with pytest.raises(ValueError, match="expected"):
        keypoint_extent(kp[0], vis[0], 100.0)
