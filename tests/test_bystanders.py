"""People pasted beside the animal head's training animals (training/anyact_training/synth/bystanders.py)."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_training.synth.bystanders import GROUND_JITTER, paste_bystanders

pytestmark = pytest.mark.torch

S = 128


def _animals(b: int = 6):
    images = np.full((b, S, S, 3), 40, np.uint8)
    kp = np.zeros((b, 17, 2), np.float32)
    kp[:, :, 0] = np.linspace(50, 78, 17)   # the keypoint box: x 50..78, y 60..90
    kp[:, :, 1] = np.linspace(60, 90, 17)
    inf = np.ones((b, 17), bool)
    return images, kp, inf


def _people(n: int = 3):
    people = np.zeros((n, S, S, 3), np.uint8)
    masks = np.zeros((n, S, S), bool)
    masks[:, 20:110, 50:80] = True          # a 30 x 90 px figure
    people[masks] = (200, 10, 10)
    return people, np.packbits(masks, axis=-1)


def test_every_person_stands_beside_the_animal_on_its_ground_line():
    images, kp, inf = _animals()
    people, masks = _people()
    out, got = paste_bystanders(images, kp, inf, people, masks, np.random.default_rng(0), 1.0)
    assert got.all()
    for i in range(len(out)):
        red = (out[i] == (200, 10, 10)).all(-1)
        assert red.any()
        ys, xs = np.nonzero(red)
        assert xs.max() < 50 or xs.min() > 78, "the person overlaps the animal's keypoint box"
        np.testing.assert_array_equal(out[i, 60:91, 50:79], images[i, 60:91, 50:79])  # the animal untouched
        if ys.max() < S - 1:  # the feet inside the image: on the ground line
            assert abs(ys.max() + 1 - 90) <= GROUND_JITTER * S + 1
    assert np.array_equal(images, _animals()[0])  # the input is not changed in place


def test_share_zero_is_the_identity_and_bad_shares_are_errors():
    images, kp, inf = _animals()
    people, masks = _people()
    out, got = paste_bystanders(images, kp, inf, people, masks, np.random.default_rng(0), 0.0)
    assert not got.any() and np.array_equal(out, images)
    _, got = paste_bystanders(images, kp, inf, people, masks, np.random.default_rng(1), 0.5)
    assert 0 < got.sum() < len(got)
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match="bystander share must lie in"):
            paste_bystanders(images, kp, inf, people, masks, np.random.default_rng(0), bad)
