"""Pair fidelity (session 9, issue 10): `data.pair_fidelity` scores whether a training pair's tokens
keep its cue's motion (known answers: the same motion, the fast part damped, a still take), and
`train_adapters --min-beat-keep` drops the pairs that do not, with clear errors for a missing or a
mismatched fidelity file."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_runtime.cue.cue import normalize_local_3d
from anyact_runtime.cue.layout import condition_rows
from anyact_runtime.motion.skeleton import CUE_JOINT_INDICES, JOINT_INDEX
from anyact_training.data.pair_fidelity import pair_fidelity
from anyact_training.errors import TrainingError
from anyact_training.stages.train_adapters import ConditionSet

pytestmark = pytest.mark.torch

FPS = 20.0


def _take(flap_amp: float, frames: int = 160, slow_amp: float = 0.3) -> np.ndarray:
    """(F, 22, 3) joints: a figure whose hands flap at 2 Hz while the arms sway at 0.3 Hz."""
    rng = np.random.default_rng(0)
    rest = rng.normal(scale=0.4, size=(22, 3))
    rest[JOINT_INDEX["Hips"]] = 0.0
    t = np.arange(frames) / FPS
    j = np.repeat(rest[None], frames, 0)
    for name in ("Hand_L", "Hand_R", "LowerArm_L", "LowerArm_R"):
        j[:, JOINT_INDEX[name], 1] += flap_amp * np.sin(2 * np.pi * 2.0 * t) + slow_amp * np.sin(2 * np.pi * 0.3 * t)
    return j


def _rows(joints):
    pts, mask = normalize_local_3d(joints[:, list(CUE_JOINT_INDICES)])
    return condition_rows(pts, mask)


def test_known_answers():
    cue = _take(0.2)
    err, keep, fast = pair_fidelity(cue, _rows(cue))
    assert err == pytest.approx(0.0, abs=1e-5) and keep == pytest.approx(1.0, abs=1e-4) and fast > 0.1
    err, keep, _ = pair_fidelity(_take(0.1), _rows(cue))  # tokens that say half the flap: ~1/4 of its power
    assert 0.15 < keep < 0.4 and err > 0.005
    err, keep, _ = pair_fidelity(_take(0.0), _rows(cue))  # no flap at all
    assert keep < 0.02
    still = _take(0.0, slow_amp=0.0)
    assert pair_fidelity(still, _rows(still))[1:] == (1.0, 0.0)  # nothing fast to keep
    with pytest.raises(ValueError, match="empty"):
        pair_fidelity(cue[:0], _rows(cue))


def _set():
    s = ConditionSet.__new__(ConditionSet)  # the sampler only
    s.names = ["b0", "b0#aug0", "s0", "s1", "b1"]
    s.sources = ["bandai", "bandai", "synthetic", "synthetic", "bandai"]
    s.pool = np.arange(5)
    return s


def test_min_beat_keep_drops_the_unfaithful_pairs(tmp_path):
    s = _set()
    s.weight_source("bandai", 0.5)
    f = tmp_path / "fidelity.npz"
    # b0#aug0 and s0 lose their fast motion; s1 loses it too but has almost none (fast 0.02)
    np.savez(f, names=np.array(s.names), keep=np.array([1.0, 0.3, 0.2, 0.1, 0.9]), fast=np.array([0.2, 0.3, 0.6, 0.02, 0.2]))
    assert s.keep_faithful(f, 0.5) == 2
    assert list(s.pool) == [0, 3, 4] and list(s.weighted) == [0, 4]
    draws = np.concatenate([s._draw(np.random.default_rng(i), 16) for i in range(10)])
    assert not ({1, 2} & set(draws))


def test_max_beat_keep_drops_tokens_that_add_fast_motion(tmp_path):
    s = _set()
    f = tmp_path / "fidelity.npz"
    # s0's tokens carry 3x its cue's fast motion; b1's 1.2x (kept); s1's 5x but the cue has almost none
    np.savez(f, names=np.array(s.names), keep=np.array([1.0, 0.3, 3.0, 5.0, 1.2]), fast=np.array([0.2, 0.3, 0.6, 0.02, 0.2]))
    assert s.keep_faithful(f, 0.5, max_keep=1.25) == 2
    assert list(s.pool) == [0, 3, 4]
    s = _set()
    assert s.keep_faithful(f, None, max_keep=1.25) == 1  # the upper bound alone
    assert list(s.pool) == [0, 1, 3, 4]


def test_min_beat_keep_errors(tmp_path):
    with pytest.raises(TrainingError, match="run `python -m anyact_training.data.pair_fidelity"):
        _set().keep_faithful(tmp_path / "fidelity.npz", 0.5)
    f = tmp_path / "fidelity.npz"
    np.savez(f, names=np.array(["x"] * 5), keep=np.ones(5), fast=np.ones(5))
    with pytest.raises(TrainingError, match="another build"):
        _set().keep_faithful(f, 0.5)
    with pytest.raises(TrainingError, match="must be at least 1"):
        _set().keep_faithful(f, 0.5, max_keep=0.9)
    with pytest.raises(TrainingError, match="must be within"):
        _set().keep_faithful(f, 0.0)
