"""User keypoints: the JSON file a user writes (or a UI saves) by clicking joints on a frame.

Path A of the Versatile Feature Extractor starts from these clicks and tracks them through the
video (:mod:`anyact_runtime.vfe.tracking`). They work for any character: a dog's "l_wrist" is simply
the point the user decided to call its left front paw.

Schema
------
One keyframe::

    {"frame": 0, "points": {"root": [412.5, 260.0], "head": [430, 120], "r_wrist": [505, 251]}}

or several keyframes (the tracker re-anchors every point at each keyframe that gives it)::

    {"keyframes": [
        {"frame": 0,  "points": {"root": [412.5, 260.0], "head": [430, 120]}},
        {"frame": 40, "points": {"root": [300, 255], "l_ankle": [280.5, 402]}}
    ]}

* ``frame``: the 0-based index of the video frame the points were clicked on, an integer in
  ``[0, frame_count - 1]``; every keyframe has a different frame (any order in the file; the
  loader returns them sorted).
* ``points``: an object mapping joint names to ``[x, y]``, any non-empty subset of the 10 cue
  joints ``root, head, l_elbow, l_wrist, r_elbow, r_wrist, l_knee, l_ankle, r_knee, r_ankle``
  (the character's own left/right). ``null`` instead of ``[x, y]`` means "not given" (the same
  as leaving the name out); a keyframe needs at least one real point.
* ``[x, y]``: two finite JSON numbers in **image pixels of the original video**, x to the
  right, y down, origin at the top-left corner of the image, continuous coordinates: the image
  spans ``[0, width] x [0, height]`` (the centre of the top-left pixel is ``[0.5, 0.5]``), the
  convention of :class:`~anyact_runtime.cue.cue.Cue`.
* An optional top-level ``"comment"`` string is ignored. Anything else is an error (so a typo
  such as ``"keyframe"`` or ``"point"`` is reported rather than silently ignored).

The file must be UTF-8 JSON (a BOM is tolerated), at most :data:`MAX_FILE_BYTES` (1 MB), with
at most :data:`MAX_KEYFRAMES` keyframes. Every problem raises :class:`KeypointError` (an
:class:`~anyact_runtime.errors.AnyActError`) whose message names the place, e.g.
``keyframes[1].points.l_wrist``, and what is wrong.
"""
from __future__ import annotations

import json
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import strict_json
from ..errors import AnyActError
from ..motion.skeleton import CUE_JOINT_NAMES

__all__ = ["MAX_FILE_BYTES", "MAX_KEYFRAMES", "KeypointError", "Keyframe", "load_keypoints",
           "keyframes_to_dict", "save_keypoints"]

MAX_FILE_BYTES = 1_000_000
MAX_KEYFRAMES = 10_000
_VALID = ", ".join(CUE_JOINT_NAMES)


class KeypointError(AnyActError):
    """A keypoint file or dict that does not follow the schema; the message names the problem."""


@dataclass(frozen=True)
class Keyframe:
    """User points on one frame: ``frame`` (0-based video frame index) and ``points``, a dict
    joint name -> ``(x, y)`` pixels (x right, y down, continuous coordinates), in the order of
    :data:`~anyact_runtime.motion.skeleton.CUE_JOINT_NAMES`."""

    frame: int
    points: dict[str, tuple[float, float]] = field(default_factory=dict)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(joints float32 (10, 2), mask bool (10,))`` in cue order; missing joints are 0."""
        joints = np.zeros((len(CUE_JOINT_NAMES), 2), dtype=np.float32)
        mask = np.zeros(len(CUE_JOINT_NAMES), dtype=bool)
        for j, name in enumerate(CUE_JOINT_NAMES):
            if name in self.points:
                joints[j] = self.points[name]
                mask[j] = True
        return joints, mask


# ----------------------------------------------------------------------------------------------
# parsing
# ----------------------------------------------------------------------------------------------

def _read_json(path: Path) -> Any:
    if not path.exists():
        raise KeypointError(f"{path}: keypoint file not found (no such file)")
    if not path.is_file():
        raise KeypointError(f"{path}: not a file")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise KeypointError(f"{path}: keypoint file is too big ({size} bytes; the limit is "
                            f"{MAX_FILE_BYTES} bytes = 1 MB)")
    raw = path.read_bytes()[:MAX_FILE_BYTES + 1]
    if len(raw) > MAX_FILE_BYTES:  # grew while reading
        raise KeypointError(f"{path}: keypoint file is too big (limit {MAX_FILE_BYTES} bytes = 1 MB)")
    if not raw.decode("utf-8-sig", errors="replace").strip():
        raise KeypointError(f"{path}: empty file, expected a JSON object with 'frame' and 'points' "
                            f"or 'keyframes'")
    try:
        return strict_json.loads(raw)
    except strict_json.StrictJSONError as exc:
        if exc.kind == "encoding":
            raise KeypointError(f"{path}: {exc}; keypoint files are UTF-8 JSON") from None
        if exc.kind == "constant":
            raise KeypointError(f"{path}: {exc.detail} is not a valid coordinate (NaN/Infinity are not allowed; "
                                f"give finite numbers)") from None
        raise KeypointError(f"{path}: {exc}") from None


def _describe(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _frame(v: Any, where: str, frame_count: int | None) -> int:
    if isinstance(v, float) and v.is_integer() and math.isfinite(v):
        v = int(v)
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
        raise KeypointError(f"{where}: frame must be a non-negative integer frame index, got "
                            f"{_describe(v)} ({type(v).__name__})")
    v = int(v)
    if v < 0:
        raise KeypointError(f"{where}: frame must be >= 0, got {v}")
    if frame_count is not None and v >= frame_count:
        raise KeypointError(f"{where}: frame {v} is out of range: the video has {frame_count} "
                            f"frames (valid frames 0..{frame_count - 1})")
    return v


def _point(v: Any, where: str, size: tuple[int, int] | None) -> tuple[float, float]:
    if isinstance(v, Mapping):
        raise KeypointError(f"{where}: expected [x, y] (a list of 2 numbers), got an object "
                            f"{_describe(v)}")
    if not isinstance(v, (list, tuple)):
        raise KeypointError(f"{where}: expected [x, y] (a list of 2 numbers), got "
                            f"{_describe(v)} ({type(v).__name__})")
    if len(v) != 2:
        raise KeypointError(f"{where}: expected [x, y] with exactly 2 numbers, got {len(v)} "
                            f"value(s): {_describe(v)}")
    for axis, c in zip("xy", v):
        if isinstance(c, str):
            raise KeypointError(f"{where}: {axis} must be a number, got the string {c!r} "
                                f"(write numbers without quotes)")
        if not _is_number(c):
            raise KeypointError(f"{where}: {axis} must be a number, got {_describe(c)} "
                                f"({type(c).__name__})")
        if not math.isfinite(float(c)):
            raise KeypointError(f"{where}: {axis} = {c} is not finite (NaN/inf are not allowed)")
    x, y = float(v[0]), float(v[1])
    if size is not None:
        w, h = size
        if not (0.0 <= x <= w and 0.0 <= y <= h):
            raise KeypointError(f"{where}: point ({x:g}, {y:g}) is outside the frame: the image is "
                                f"{w}x{h} px, so x must be in [0, {w}] and y in [0, {h}] "
                                f"(pixels, origin top-left, y down)")
    return (x, y)


def _keyframe(obj: Any, where: str, frame_count: int | None, size: tuple[int, int] | None) -> Keyframe:
    if not isinstance(obj, Mapping):
        raise KeypointError(f"{where}: a keyframe must be an object {{\"frame\": ..., \"points\": "
                            f"{{...}}}}, got {_describe(obj)} ({type(obj).__name__})")
    extra = sorted(set(obj) - {"frame", "points"})
    if extra:
        raise KeypointError(f"{where}: unknown key(s) {', '.join(map(repr, extra))}; a keyframe has "
                            f"exactly 'frame' and 'points'")
    for key in ("frame", "points"):
        if key not in obj:
            raise KeypointError(f"{where}: missing {key!r} (a keyframe needs 'frame' and 'points')")
    frame = _frame(obj["frame"], f"{where}.frame", frame_count)
    pts = obj["points"]
    if not isinstance(pts, Mapping):
        raise KeypointError(f"{where}.points: must be an object mapping joint names to [x, y], got "
                            f"{_describe(pts)} ({type(pts).__name__})")
    unknown = [k for k in pts if k not in CUE_JOINT_NAMES]
    if unknown:
        hint = ""
        lowered = {k.lower().replace("-", "_").replace(" ", "_"): k for k in CUE_JOINT_NAMES}
        for k in unknown:
            if isinstance(k, str) and k.lower().replace("-", "_").replace(" ", "_") in lowered:
                hint = f" (did you mean {lowered[k.lower().replace('-', '_').replace(' ', '_')]!r}?)"
                break
        raise KeypointError(f"{where}.points: unknown joint name(s) {', '.join(map(repr, unknown))}"
                            f"{hint}; valid names are: {_VALID}")
    points = {}
    for name in CUE_JOINT_NAMES:
        if name in pts and pts[name] is not None:
            points[name] = _point(pts[name], f"{where}.points.{name}", size)
    if not points:
        raise KeypointError(f"{where}.points: no point given; a keyframe needs at least one of: "
                            f"{_VALID}")
    return Keyframe(frame=frame, points=points)


def _video_limits(video_info: Any) -> tuple[int | None, tuple[int, int] | None]:
    if video_info is None:
        return None, None
    try:
        frame_count = int(video_info.frame_count)
        size = (int(video_info.width), int(video_info.height))
    except (AttributeError, TypeError, ValueError):
        raise TypeError("video_info must be a VideoInfo (with frame_count, width, height) or None, "
                        f"got {type(video_info).__name__}") from None
    return frame_count, size


def load_keypoints(source: str | Path | Mapping, video_info: Any = None) -> list[Keyframe]:
    """Read and validate user keypoints; returns the keyframes sorted by frame.

    ``source``: a path to a JSON file, or the already-parsed object (a dict). ``video_info``: the
    :class:`~anyact_runtime.vfe.video.VideoInfo` of the clip the points were clicked on; with it,
    frame indices must lie in ``[0, frame_count - 1]`` and points inside ``[0, width] x [0,
    height]`` (``None`` checks only the schema). See the module docstring for the schema.

    Raises :class:`KeypointError` naming the problem and where it is: file missing, too big
    (> 1 MB), not UTF-8, not JSON, duplicate JSON keys, wrong top-level shape or unknown keys,
    unknown joint names (listing the valid ones), ``[x, y]`` of the wrong type or length
    (strings, 3 numbers, nested lists, objects), NaN/inf, points outside the frame, a frame index
    that is not an integer, out of range or used twice, a keyframe without points.
    """
    frame_count, size = _video_limits(video_info)
    if isinstance(source, (str, Path)):
        path = Path(source)
        obj = _read_json(path)
        prefix = f"{path}: "
    elif isinstance(source, Mapping):
        obj, prefix = source, ""
    else:
        raise KeypointError(f"keypoints must be a path to a JSON file or a dict, got "
                            f"{type(source).__name__}")
    try:
        return _parse(obj, frame_count, size)
    except KeypointError as exc:
        raise KeypointError(f"{prefix}{exc}") from None


def _parse(obj: Any, frame_count: int | None, size: tuple[int, int] | None) -> list[Keyframe]:
    if not isinstance(obj, Mapping):
        raise KeypointError(f"the top level must be a JSON object with 'frame' and 'points' or with "
                            f"'keyframes', got {type(obj).__name__}")
    keys = set(obj) - {"comment"}
    if "comment" in obj and not isinstance(obj["comment"], str):
        raise KeypointError("'comment' must be a string")
    if "keyframes" in keys:
        extra = sorted(keys - {"keyframes"})
        if extra:
            raise KeypointError(f"unknown top-level key(s) {', '.join(map(repr, extra))} next to "
                                f"'keyframes'; use either {{'frame', 'points'}} or {{'keyframes': [...]}}")
        items = obj["keyframes"]
        if not isinstance(items, list):
            raise KeypointError(f"'keyframes' must be a list of {{\"frame\": ..., \"points\": {{...}}}} "
                                f"objects, got {type(items).__name__}")
        if not items:
            raise KeypointError("'keyframes' is empty: give at least one keyframe")
        if len(items) > MAX_KEYFRAMES:
            raise KeypointError(f"too many keyframes ({len(items)}; at most {MAX_KEYFRAMES})")
        keyframes = [_keyframe(item, f"keyframes[{i}]", frame_count, size) for i, item in enumerate(items)]
        seen: dict[int, int] = {}
        for i, kf in enumerate(keyframes):
            if kf.frame in seen:
                raise KeypointError(f"keyframes[{i}].frame: frame {kf.frame} is used twice "
                                    f"(also by keyframes[{seen[kf.frame]}]); merge their points")
            seen[kf.frame] = i
        return sorted(keyframes, key=lambda k: k.frame)
    if not keys:
        raise KeypointError("no keyframe: expected {\"frame\": N, \"points\": {...}} or "
                            "{\"keyframes\": [...]}")
    if keys - {"frame", "points"}:
        extra = sorted(keys - {"frame", "points"})
        raise KeypointError(f"unknown top-level key(s) {', '.join(map(repr, extra))}; expected "
                            f"{{\"frame\": N, \"points\": {{...}}}} or {{\"keyframes\": [...]}}")
    return [_keyframe({k: obj[k] for k in keys}, "keyframe", frame_count, size)]


def keyframes_to_dict(keyframes: list[Keyframe]) -> dict:
    """The JSON object (``{"keyframes": [...]}``) for ``keyframes``."""
    return {"keyframes": [{"frame": int(k.frame),
                           "points": {n: [float(x), float(y)] for n, (x, y) in k.points.items()}}
                          for k in sorted(keyframes, key=lambda k: k.frame)]}


def save_keypoints(keyframes: list[Keyframe], path: str | Path) -> Path:
    """Write ``keyframes`` as a keypoint JSON file (readable by :func:`load_keypoints`)."""
    path = Path(path)
    path.write_text(json.dumps(keyframes_to_dict(keyframes), indent=1) + "\n", encoding="utf-8")
    return path
