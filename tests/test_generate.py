"""The shipped base generator through the public runtime API (numpy + onnxruntime only)."""
from __future__ import annotations

import numpy as np
import pytest

from anyact_runtime import AnyActError, generate
from anyact_runtime.cli import main
from anyact_runtime.motion import skeleton as sk
from anyact_runtime.resources import models_dir

pytestmark = pytest.mark.skipif(not (models_dir() / "base" / "base.json").exists(),
                                reason="models/base not exported yet (make export)")


def test_same_seed_byte_identical_bvh(tmp_path):
    for name in ("a", "b"):
        assert main(["generate", "--text", "a person walks forward", "--seconds", "4", "--seed", "0",
                     "-o", str(tmp_path / f"{name}.bvh")]) == 0
    assert (tmp_path / "a.bvh").read_bytes() == (tmp_path / "b.bvh").read_bytes()
    main(["generate", "--text", "a person walks forward", "--seconds", "4", "--seed", "1", "-o", str(tmp_path / "c.bvh")])
    assert (tmp_path / "a.bvh").read_bytes() != (tmp_path / "c.bvh").read_bytes()


def _travel_and_hands(m):
    j = m.joints()
    travel = float(np.linalg.norm(j[-1, 1, [0, 2]] - j[0, 1, [0, 2]]))
    hands = j[:, [sk.JOINT_INDEX["Hand_L"], sk.JOINT_INDEX["Hand_R"]]] - j[:, 1:2]  # relative to the hips
    hand_motion = float(hands.std(axis=0).max())
    return travel, hand_motion


def test_prompts_give_visibly_different_motions():
    walk = [_travel_and_hands(generate(text="a person walks forward", seconds=4, seed=s)) for s in range(3)]
    wave = [_travel_and_hands(generate(text="a person waves the right hand", seconds=4, seed=s)) for s in range(3)]
    walk_travel = np.median([w[0] for w in walk])
    wave_travel = np.median([w[0] for w in wave])
    assert walk_travel > 1.5, walk       # ~1 m/s for 4 s
    assert walk_travel > 3 * wave_travel, (walk, wave)
    assert np.median([w[1] for w in wave]) > 0.08, wave  # the hand moves (m, std about the hips)


def test_length_follows_seconds_and_estimator():
    m = generate(text="a person runs forward", seconds=2.0, seed=0)
    assert m.fps == 20.0 and m.num_frames == 40
    est = generate(text="a person raises the left hand", seed=0)
    assert 8 <= est.num_frames <= 200


@pytest.mark.parametrize("kwargs,match", [
    ({"text": "", "seconds": 2}, "empty"),
    ({"text": "   ", "seconds": 2}, "empty"),
    ({"text": b"\xff\xfe", "seconds": 2}, "UTF-8"),
    ({"text": "walk", "seconds": 11}, "at most 10"),
    ({"text": "walk", "seconds": 0}, "seconds"),
    ({"text": "walk", "seconds": float("nan")}, "seconds"),
    ({"text": "walk", "seconds": 2, "seed": -1}, "seed"),
    ({"text": "walk", "seconds": 2, "steps": 0}, "steps"),
])
def test_bad_requests_get_clear_errors(kwargs, match):
    with pytest.raises(AnyActError, match=match):
        generate(**kwargs)


def test_unconditional_is_explicit():
    m = generate(text=None, seconds=2, seed=0)
    assert m.num_frames == 40 and np.isfinite(m.joints()).all()


def test_demo_writes_a_bvh(tmp_path):
    import json
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "anyact_runtime.cli", "demo", "-o", str(tmp_path), "--json"],
                         capture_output=True, text=True, check=True)
    res = json.loads(out.stdout)
    from anyact_runtime.motion.motion import Motion
    m = Motion.load_bvh(tmp_path / "demo.bvh")
    assert m.num_frames == res["frames"] == 100  # the 5 s demo clip at 20 fps
    assert res["extraction"]["path"] == "track" and res["extraction"]["valid_share"]["root"] > 0.3
    assert (tmp_path / "demo_cue.npz").is_file() and res["preview"]["frames"] == 100
    # the cue makes the motion follow the clip: closer to it than the text-only motion
    from anyact_runtime.cue.cue import Cue, normalized
    from anyact_runtime.geometry.metrics import jd_min
    cj, cm = normalized(Cue.load(tmp_path / "demo_cue.npz"))
    text_only = generate(text=res["prompt"], seconds=res["seconds"], seed=0)
    assert res["metrics"]["jd_min"] < jd_min(text_only.joints(), cj, cm)[0]


def test_cli_generate_errors(tmp_path, capsys):
    assert main(["generate", "--seconds", "2", "-o", str(tmp_path / "x.bvh")]) == 2
    assert "--text" in capsys.readouterr().err
    assert main(["generate", "--text", "a person runs", "--seconds", "2", "-o", str(tmp_path / "no" / "x.bvh")]) == 2
    assert "No such file" in capsys.readouterr().err
    assert main(["generate", "--text", "a person runs", "--seconds", "20", "-o", str(tmp_path / "x.bvh")]) == 2
    assert "at most 10" in capsys.readouterr().err


def test_edits_through_generate_and_cli(tmp_path):
    from anyact_runtime.motion.motion import Motion
    plain = generate(text="a person walks forward", seconds=3, seed=0)
    spread = generate(text="a person walks forward", seconds=3, seed=0, arm_spread=0.0)
    assert np.allclose(plain.joints(), spread.joints(), atol=1e-9)
    assert main(["generate", "--text", "a person walks forward", "--seconds", "3", "--path", "0,0;20,0",
                 "-o", str(tmp_path / "p.bvh")]) == 0
    hips = Motion.load_bvh(tmp_path / "p.bvh").joints()[:, 1]
    assert np.abs(hips[:, 2]).max() < 1e-4 and hips[-1, 0] > 1.0
    assert main(["generate", "--text", "walk", "--seconds", "2", "--path", "a,b", "-o", str(tmp_path / "x.bvh")]) == 2
    with pytest.raises(AnyActError, match="unknown generate"):
        generate(text="walk", seconds=2, bogus=1)
