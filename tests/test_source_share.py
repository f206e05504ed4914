"""train_adapters --source-share (session 7): a share of every random batch is drawn from the
original (not augmented) takes of one source, the rest from the whole pool as before; bad shares
and a source with no original take are clear errors."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_training.errors import TrainingError
from anyact_training.stages.train_adapters import ConditionSet

pytestmark = pytest.mark.torch


def _set() -> ConditionSet:
    s = ConditionSet.__new__(ConditionSet)  # the sampler only: no token or condition files
    s.names = ["b0", "b0#aug0", "b1", "c0", "c0#aug0", "s0", "s1", "b2"]
    s.sources = ["bandai", "bandai", "bandai", "cmu", "cmu", "synthetic", "synthetic", "bandai"]
    s.pool = np.arange(len(s.names))
    return s


def test_share_of_each_batch_comes_from_the_source_originals():
    s = _set()
    assert s.weight_source("bandai", 0.5) == 3  # b0, b1, b2: the augmented copy is not an original
    rng = np.random.default_rng(0)
    for _ in range(20):
        takes = s._draw(rng, 32)
        assert len(takes) == 32
        assert set(takes[:16]) <= {0, 2, 7}  # the first half: Bandai originals only
    drawn = np.concatenate([s._draw(rng, 32)[16:] for _ in range(50)])
    assert set(drawn) == set(range(8))  # the rest: the whole pool, every take reachable


def test_share_zero_is_the_uniform_pool_and_bad_input_is_refused():
    s = _set()
    assert np.array_equal(s._draw(np.random.default_rng(1), 10), np.random.default_rng(1).choice(s.pool, size=10))
    with pytest.raises(TrainingError, match="must be within"):
        s.weight_source("bandai", 1.5)
    with pytest.raises(TrainingError, match="no original take of source 'hdm05'"):
        s.weight_source("hdm05", 0.3)
