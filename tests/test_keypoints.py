"""User keypoint files (runtime/anyact_runtime/cue/keypoints.py): the schema and a corpus of bad files."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from anyact_runtime.cue.keypoints import (
    MAX_FILE_BYTES,
    Keyframe,
    KeypointError,
    keyframes_to_dict,
    load_keypoints,
    save_keypoints,
)
from anyact_runtime.errors import AnyActError
from anyact_runtime.motion.skeleton import CUE_JOINT_NAMES
from anyact_runtime.vfe.video import VideoInfo

INFO = VideoInfo(path=Path("clip.mp4"), fps=30.0, frame_count=100, width=854, height=480)


def write(tmp_path, text: str | bytes, name="pts.json") -> Path:
    p = tmp_path / name
    p.write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
    return p


# ---- good files -------------------------------------------------------------------------------

def test_single_keyframe(tmp_path):
    p = write(tmp_path, '{"frame": 5, "points": {"head": [430, 120.5], "root": [412.5, 260]}}')
    (kf,) = load_keypoints(p, INFO)
    assert kf.frame == 5
    assert kf.points == {"root": (412.5, 260.0), "head": (430.0, 120.5)}
    assert list(kf.points) == ["root", "head"]  # cue order
    joints, mask = kf.arrays()
    assert joints.shape == (10, 2) and mask.tolist() == [True, True] + [False] * 8
    assert joints[1].tolist() == [430.0, 120.5]


def test_several_keyframes_sorted_nulls_bom_comment_and_borders(tmp_path):
    text = json.dumps({"comment": "clicked by hand", "keyframes": [
        {"frame": 40.0, "points": {"l_ankle": [0, 480], "r_wrist": None}},
        {"frame": 0, "points": {name: [10 + i, 20 + i] for i, name in enumerate(CUE_JOINT_NAMES)}},
    ]})
    kfs = load_keypoints(write(tmp_path, b"\xef\xbb\xbf" + text.encode()), INFO)
    assert [k.frame for k in kfs] == [0, 40]
    assert len(kfs[0].points) == 10
    assert kfs[1].points == {"l_ankle": (0.0, 480.0)}  # null = not given; the border is inside


def test_dict_input_without_video_checks_schema_only():
    kfs = load_keypoints({"frame": 5000, "points": {"root": [9000, -3]}}, None)
    assert kfs == [Keyframe(5000, {"root": (9000.0, -3.0)})]
    with pytest.raises(KeypointError, match="out of range"):
        load_keypoints({"frame": 5000, "points": {"root": [1, 3]}}, INFO)


def test_save_load_round_trip(tmp_path):
    kfs = [Keyframe(0, {"root": (1.25, 2.5)}), Keyframe(7, {"head": (3.0, 4.0), "r_knee": (5.5, 6.0)})]
    p = save_keypoints(kfs, tmp_path / "kp.json")
    assert load_keypoints(p, INFO) == kfs
    assert load_keypoints(keyframes_to_dict(kfs), INFO) == kfs


# ---- the corpus of bad input: (file text, what the message must say) ---------------------------

BAD = {
    "unknown_joint": ('{"frame": 0, "points": {"left_paw": [1, 2]}}',
                      r"unknown joint name\(s\) 'left_paw'; valid names are: root, head, l_elbow, "
                      r"l_wrist, r_elbow, r_wrist, l_knee, l_ankle, r_knee, r_ankle"),
    "joint_case_hint": ('{"frame": 0, "points": {"L_Wrist": [1, 2]}}', r"did you mean 'l_wrist'\?"),
    "outside_x": ('{"frame": 0, "points": {"head": [900, 10]}}',
                  r"keyframe\.points\.head: point \(900, 10\) is outside the frame: the image is 854x480 px"),
    "outside_negative_y": ('{"frame": 0, "points": {"root": [10, -0.5]}}', r"outside the frame"),
    "nan": ('{"frame": 0, "points": {"root": [NaN, 3]}}', r"NaN is not a valid coordinate"),
    "infinity": ('{"frame": 0, "points": {"root": [1, -Infinity]}}', r"-Infinity is not a valid coordinate"),
    "overflow_to_inf": ('{"frame": 0, "points": {"root": [1e999, 3]}}', r"x = inf is not finite"),
    "string_coordinate": ('{"frame": 0, "points": {"root": ["12", 3]}}',
                          r"keyframe\.points\.root: x must be a number, got the string '12'"),
    "three_numbers": ('{"frame": 0, "points": {"root": [1, 2, 3]}}',
                      r"expected \[x, y\] with exactly 2 numbers, got 3 value\(s\)"),
    "one_number": ('{"frame": 0, "points": {"root": [1]}}', r"exactly 2 numbers, got 1"),
    "nested_list": ('{"frame": 0, "points": {"root": [[1, 2], [3, 4]]}}', r"x must be a number, got \[1, 2\]"),
    "object_point": ('{"frame": 0, "points": {"root": {"x": 1, "y": 2}}}', r"got an object"),
    "bool_coordinate": ('{"frame": 0, "points": {"root": [true, 2]}}', r"x must be a number, got True"),
    "bare_number_point": ('{"frame": 0, "points": {"root": 5}}', r"expected \[x, y\] \(a list of 2 numbers\)"),
    "frame_out_of_range": ('{"frame": 100, "points": {"root": [1, 2]}}',
                           r"frame 100 is out of range: the video has 100 frames \(valid frames 0\.\.99\)"),
    "negative_frame": ('{"frame": -1, "points": {"root": [1, 2]}}', r"frame must be >= 0, got -1"),
    "fractional_frame": ('{"frame": 1.5, "points": {"root": [1, 2]}}', r"frame must be a non-negative integer"),
    "string_frame": ('{"frame": "0", "points": {"root": [1, 2]}}', r"frame must be a non-negative integer.*str"),
    "duplicate_frame": ('{"keyframes": [{"frame": 3, "points": {"root": [1, 2]}}, '
                        '{"frame": 8, "points": {"head": [1, 2]}}, {"frame": 3, "points": {"head": [1, 2]}}]}',
                        r"keyframes\[2\]\.frame: frame 3 is used twice \(also by keyframes\[0\]\)"),
    "empty_points": ('{"frame": 0, "points": {}}', r"keyframe\.points: no point given"),
    "only_null_points": ('{"frame": 0, "points": {"root": null}}', r"no point given"),
    "empty_keyframes": ('{"keyframes": []}', r"'keyframes' is empty"),
    "keyframes_not_list": ('{"keyframes": {"frame": 0}}', r"'keyframes' must be a list"),
    "keyframe_not_object": ('{"keyframes": [[0, {"root": [1, 2]}]]}', r"keyframes\[0\]: a keyframe must be an object"),
    "top_level_list": ('[{"frame": 0, "points": {"root": [1, 2]}}]', r"top level must be a JSON object"),
    "typo_top_level": ('{"keyframe": [{"frame": 0, "points": {"root": [1, 2]}}]}', r"unknown top-level key\(s\) 'keyframe'"),
    "mixed_top_level": ('{"frame": 0, "points": {"root": [1, 2]}, "keyframes": []}', r"next to 'keyframes'"),
    "missing_points": ('{"frame": 0}', r"missing 'points'"),
    "missing_frame": ('{"keyframes": [{"points": {"root": [1, 2]}}]}', r"keyframes\[0\]: missing 'frame'"),
    "extra_keyframe_key": ('{"keyframes": [{"frame": 0, "points": {"root": [1, 2]}, "pts": 1}]}',
                           r"keyframes\[0\]: unknown key\(s\) 'pts'"),
    "points_not_object": ('{"frame": 0, "points": [[1, 2]]}', r"keyframe\.points: must be an object"),
    "duplicate_json_key": ('{"frame": 0, "points": {"root": [1, 2], "root": [3, 4]}}', r"duplicate key 'root'"),
    "comment_not_string": ('{"comment": 3, "frame": 0, "points": {"root": [1, 2]}}', r"'comment' must be a string"),
    "not_json": ('{"frame": 0, "points": {"root": [1, 2]}', r"not valid JSON: .* at line 1, column \d+"),
    "not_json_text": ("frame=0 root=1,2", r"not valid JSON"),
    "empty_file": ("  \n", r"empty file"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_keypoint_files(tmp_path, case):
    text, message = BAD[case]
    p = write(tmp_path, text)
    with pytest.raises(KeypointError, match=message) as exc:
        load_keypoints(p, INFO)
    assert str(exc.value).startswith(str(p))  # the file is named
    assert isinstance(exc.value, AnyActError)


def test_corpus_is_large_and_dicts_fail_alike():
    assert len(BAD) >= 12
    for case, (text, message) in BAD.items():
        try:
            obj = json.loads(text)
        except ValueError:
            continue  # not JSON, or needs the file reader (NaN, duplicate keys)
        if case in ("nan", "infinity", "overflow_to_inf", "duplicate_json_key") or not isinstance(obj, dict):
            continue
        with pytest.raises(KeypointError, match=message):
            load_keypoints(obj, INFO)


def test_not_utf8(tmp_path):
    p = write(tmp_path, '{"frame": 0, "points": {"root": [1, 2]}, "comment": "caf\xe9"}'.encode("latin-1"))
    with pytest.raises(KeypointError, match=r"not UTF-8 text \(invalid byte at position \d+\)"):
        load_keypoints(p, INFO)


def test_file_too_big(tmp_path):
    pad = " " * (MAX_FILE_BYTES + 1)
    p = write(tmp_path, '{"frame": 0, "points": {"root": [1, 2]}}' + pad)
    size = p.stat().st_size
    with pytest.raises(KeypointError, match=rf"too big \({size} bytes; the limit is 1000000 bytes = 1 MB\)"):
        load_keypoints(p, INFO)


def test_missing_file_and_wrong_source_type(tmp_path):
    with pytest.raises(KeypointError, match="keypoint file not found"):
        load_keypoints(tmp_path / "none.json", INFO)
    with pytest.raises(KeypointError, match="must be a path to a JSON file or a dict"):
        load_keypoints(42, INFO)  # type: ignore[arg-type]


def test_keyframe_arrays_are_float32():
    joints, mask = Keyframe(0, {"r_ankle": (1.5, 2.5)}).arrays()
    assert joints.dtype == np.float32 and mask.dtype == bool
    assert mask[CUE_JOINT_NAMES.index("r_ankle")] and mask.sum() == 1
