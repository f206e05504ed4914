"""Checking what a client sends before a job is accepted: options, JSON text, file names,
uploaded videos, cues and keypoints. Every problem is an :class:`~.errors.HttpError` (4xx)
whose message names the field and what is wrong; runtime errors are re-worded without the
server's paths."""
from __future__ import annotations

import math
import numbers
import zipfile
from pathlib import Path
from typing import Any

from .. import strict_json
from .errors import HttpError

MAX_TEXT_BYTES = 2000
MAX_OPTIONS_BYTES = 64 * 1024
MAX_KEYPOINT_BYTES = 1_000_000
MAX_PATH_POINTS = 1000
MAX_CUE_UNPACKED_BYTES = 64 * 1024 * 1024
SEED_MAX = 2**63 - 1

OPTION_DOC = {
    "seed": "integer >= 0 (default 0): same inputs + seed -> byte-identical BVH",
    "seconds": "number in [min, max] (text-only jobs; min = one token, 0.2 s; default: estimated from the text)",
    "cond_scale": "number in [0, 50], text guidance scale (default 4)",
    "cue_scale": "number in [0, 50], cue guidance scale (default 2)",
    "jump_height": "number in [0, 10], edit: jump height factor (1 = unchanged)",
    "arm_spread": "number in [-180, 180], edit: arm spread in degrees",
    "path": "list of 2..1000 [x, z] waypoints in metres, edit: root path override",
    "stride": "integer >= 1 (video jobs): use every n-th frame (default 1)",
    "steps": "integer in [1, 100], masked decoding steps (default 10)",
    "temperature": "number in (0, 10], sampling temperature (default 1)",
    "preview": "true/\"mp4\" or \"gif\": also render a preview (default false)",
    "refine": "number in [0, 1] (cue or video jobs): cue-fit refinement strength (default 1; 0: the learned result alone)",
    "candidates": "integer in [1, 16] (cue or video jobs): best-of-K against the cue (default 1)",
    "cleanup": "number in [0, 5]: clean-up filter sigma in frames (default 0.75; 0: off)",
    "reanchor": "true/false (video jobs with keypoints): re-anchor the tracks on BlazePose where it agrees with "
                "the clicks, else fill their weak parts from the animal head where it agrees (default false)",
    "allow_sparse": "true/false (video jobs): go on when less than 60% of the extracted cue is valid (default false)",
}


def _has_surrogate(text: str) -> int | None:
    """Index of the first lone UTF-16 surrogate (what a JSON ``\\ud800`` escape without its pair
    decodes to: not Unicode text), None if there is none."""
    try:
        text.encode("utf-8")
        return None
    except UnicodeEncodeError as e:
        return e.start


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def find_surrogate(obj: Any, path: str) -> tuple[str, int] | None:
    """The field (``text``, ``options.path``, ``keypoints.points``...) of the first string, or
    key, holding a lone surrogate, and the character's position."""
    stack = [(obj, path)]
    while stack:
        v, where = stack.pop()
        if isinstance(v, str):
            i = _has_surrogate(v)
            if i is not None:
                return where or "the JSON body", i
        elif isinstance(v, dict):
            for k, x in reversed(list(v.items())):
                i = _has_surrogate(k)
                if i is not None:
                    return _join(where, ascii(k)[1:-1]), i
                stack.append((x, _join(where, k)))
        elif isinstance(v, list):
            stack.extend((x, f"{where}[{j}]") for j, x in reversed(list(enumerate(v))))
    return None


def parse_json(raw: bytes | str, what: str, field: str | None = None) -> Any:
    """Strict JSON: UTF-8, no NaN/Infinity, no duplicate keys, bounded nesting and numbers, and
    valid Unicode in every string (a lone ``\\ud800`` escape is refused naming its field;
    ``field`` is the prefix of those names, ``what`` by default, "" for a JSON request body)."""
    obj = _parse_json(raw, what)
    bad = find_surrogate(obj, what if field is None else field)
    if bad is not None:
        where, i = bad
        raise HttpError(400, f"{where} contains a lone UTF-16 surrogate (a \\uD800-\\uDFFF escape without its "
                             f"pair, at character {i}): JSON strings must be valid Unicode text", where)
    return obj


def _parse_json(raw: bytes | str, what: str) -> Any:
    try:
        return strict_json.loads(raw)
    except strict_json.StrictJSONError as e:
        sep = " is " if e.kind in ("encoding", "empty", "syntax") and not str(e).startswith("invalid") else ": "
        raise HttpError(400, f"{what}{sep}{e}", what) from None


def _desc(v: Any) -> str:
    t = repr(v)
    return t if len(t) <= 60 else t[:57] + "..."


def _num(v: Any, where: str, lo: float, hi: float, lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise HttpError(400, f"{where} must be a number, got {_desc(v)} ({type(v).__name__})", where)
    f = float(v)
    if not math.isfinite(f):
        raise HttpError(400, f"{where} must be a finite number, got {_desc(v)}", where)
    if f < lo or f > hi or (lo_open and f <= lo):
        lb = "(" if lo_open else "["
        raise HttpError(400, f"{where} must be in {lb}{lo:g}, {hi:g}], got {_desc(v)}", where)
    return f


def _int(v: Any, where: str, lo: int, hi: int) -> int:
    if isinstance(v, float) and v.is_integer() and math.isfinite(v) and abs(v) < 2**53:
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise HttpError(400, f"{where} must be an integer, got {_desc(v)} ({type(v).__name__})", where)
    if not lo <= v <= hi:
        raise HttpError(400, f"{where} must be an integer in [{lo}, {hi}], got {_desc(v)}", where)
    return int(v)


def check_options(obj: Any, max_seconds: float | None, min_seconds: float | None = None) -> dict:
    """The ``options`` object -> a clean dict (nulls dropped). ``seconds`` below the model's
    shortest motion (``min_seconds``, one token) is refused rather than rounded up."""
    if obj is None:
        return {}
    if not isinstance(obj, dict):
        raise HttpError(400, f"options must be a JSON object, got {type(obj).__name__}", "options")
    unknown = sorted(set(obj) - set(OPTION_DOC))
    if unknown:
        raise HttpError(400, f"unknown option(s) {', '.join(map(repr, unknown))}; the options are "
                             f"{', '.join(OPTION_DOC)}", "options." + str(unknown[0])[:40])
    out: dict = {}
    for k, v in obj.items():
        if v is None:
            continue
        where = f"options.{k}"
        if k == "seed":
            out[k] = _int(v, where, 0, SEED_MAX)
        elif k == "seconds":
            out[k] = _num(v, where, 0.0, max_seconds if max_seconds else 3600.0, lo_open=True)
            if min_seconds and out[k] < min_seconds - 1e-9:
                raise HttpError(400, f"{where} must be at least {min_seconds:g} (the model's shortest motion, "
                                     f"one token), got {_desc(v)}", where)
        elif k in ("cond_scale", "cue_scale"):
            out[k] = _num(v, where, 0.0, 50.0)
        elif k == "jump_height":
            out[k] = _num(v, where, 0.0, 10.0)
        elif k == "arm_spread":
            out[k] = _num(v, where, -180.0, 180.0)
        elif k == "stride":
            out[k] = _int(v, where, 1, 100000)
        elif k == "steps":
            out[k] = _int(v, where, 1, 100)
        elif k == "temperature":
            out[k] = _num(v, where, 0.0, 10.0, lo_open=True)
        elif k == "refine":
            out[k] = _num(v, where, 0.0, 1.0)
        elif k == "candidates":
            out[k] = _int(v, where, 1, 16)
        elif k == "cleanup":
            out[k] = _num(v, where, 0.0, 5.0)
        elif k in ("allow_sparse", "reanchor"):
            if not isinstance(v, bool):
                raise HttpError(400, f"{where} must be true or false, got {_desc(v)}", where)
            if v:
                out[k] = True
        elif k == "preview":
            if not (isinstance(v, bool) or v in ("mp4", "gif")):
                raise HttpError(400, f"{where} must be true, false, \"mp4\" or \"gif\", got {_desc(v)}", where)
            if v:
                out[k] = v
        elif k == "path":
            if not isinstance(v, list) or not 2 <= len(v) <= MAX_PATH_POINTS:
                raise HttpError(400, f"{where} must be a list of 2 to {MAX_PATH_POINTS} [x, z] waypoints "
                                     f"(metres), got {_desc(v)}", where)
            pts = []
            for i, p in enumerate(v):
                if not isinstance(p, list) or len(p) != 2:
                    raise HttpError(400, f"{where}[{i}] must be an [x, z] pair, got {_desc(p)}", f"{where}[{i}]")
                pts.append([_num(c, f"{where}[{i}]", -10000.0, 10000.0) for c in p])
            if any(pts[i] == pts[i + 1] for i in range(len(pts) - 1)):
                raise HttpError(400, f"{where}: two consecutive waypoints coincide", where)
            out[k] = pts
    return out


def check_text(raw: bytes | str | None) -> str | None:
    """The prompt: UTF-8, at most MAX_TEXT_BYTES, no control characters; blank -> None."""
    if raw is None:
        return None
    if isinstance(raw, bytes):
        if len(raw) > MAX_TEXT_BYTES:
            raise HttpError(400, f"text is too long: {len(raw)} bytes (at most {MAX_TEXT_BYTES}); "
                                 f"the prompt is one sentence", "text")
        try:
            raw = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise HttpError(400, f"text is not UTF-8 (invalid byte at position {e.start})", "text") from None
    if not isinstance(raw, str):
        raise HttpError(400, f"text must be a string, got {type(raw).__name__}", "text")
    i = _has_surrogate(raw)
    if i is not None:
        raise HttpError(400, f"text contains a lone UTF-16 surrogate at character {i}: give valid Unicode text",
                        "text")
    if len(raw.encode("utf-8")) > MAX_TEXT_BYTES:
        raise HttpError(400, f"text is too long (at most {MAX_TEXT_BYTES} bytes); the prompt is one sentence", "text")
    bad = [c for c in raw if (ord(c) < 32 and c not in "\t\n\r") or ord(c) == 127]
    if bad:
        raise HttpError(400, f"text contains a control character ({ord(bad[0]):#04x}); give plain text", "text")
    raw = raw.strip()
    return raw or None


def check_filename(field: str, name: str) -> None:
    """Client file names are never used as paths (files are stored under fixed names), but a
    name with directories, NUL or control characters is refused rather than silently changed."""
    if len(name) > 255:
        raise HttpError(400, f"{field}: file name is too long ({len(name)} characters; at most 255)", field)
    if "\x00" in name:
        raise HttpError(400, f"{field}: file name contains a NUL byte; give a plain file name", field)
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise HttpError(400, f"{field}: file name contains control characters; give a plain file name", field)
    if "/" in name or "\\" in name:
        raise HttpError(400, f"{field}: file name {_desc(name)} contains a path separator; give a plain file "
                             f"name without directories", field)
    if name in (".", "..") or name.startswith(".."):
        raise HttpError(400, f"{field}: file name {_desc(name)} is not a plain file name", field)
    if len(name) >= 2 and name[1] == ":":
        raise HttpError(400, f"{field}: file name {_desc(name)} looks like an absolute (drive) path", field)


VIDEO_SUFFIXES = {".mp4", ".m4v", ".mov", ".avi", ".mkv", ".webm", ".mpg", ".mpeg", ".ogv", ".wmv",
                  ".flv", ".3gp", ".ts", ".mts"}
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".gif"}


def video_file_name(client_name: str | None) -> str:
    """The fixed stored name: ``video`` + the client's suffix when it is a known video or image
    suffix (OpenCV reads by content; the suffix only improves error messages), else ``.bin``."""
    suffix = Path(client_name or "").suffix.lower()
    if suffix in VIDEO_SUFFIXES or suffix in IMAGE_SUFFIXES:
        return "video" + suffix
    return "video.bin"


def public(msg: str, path: Path, label: str) -> str:
    return msg.replace(str(path), label)


def check_video(path: Path, label: str, max_seconds: float, model_seconds: float | None):
    """probe() the upload; returns its VideoInfo."""
    from ..vfe.video import VideoError, probe
    try:
        info = probe(path, max_seconds=max_seconds)
    except VideoError as e:
        raise HttpError(400, public(str(e), path, label), "video") from None
    except Exception as e:  # OpenCV on hostile input
        raise HttpError(400, f"{label}: cannot read the video ({type(e).__name__})", "video") from None
    if model_seconds is not None and info.duration > model_seconds + 0.5 / info.fps:
        raise HttpError(400, f"{label}: the video is {info.duration:.2f} s long; the model generates at most "
                             f"{model_seconds:g} s of motion from a clip: trim it", "video")
    return info


def check_cue(path: Path, label: str, model_seconds: float | None):
    from ..cue.cue import Cue, CueError
    try:
        with zipfile.ZipFile(path) as z:
            members = z.infolist()
            total = sum(m.file_size for m in members)
            if len(members) > 16 or total > MAX_CUE_UNPACKED_BYTES:
                raise HttpError(400, f"{label}: the cue archive unpacks to {total} bytes in {len(members)} "
                                     f"members; a cue is a few arrays (at most {MAX_CUE_UNPACKED_BYTES} bytes)",
                                "cue")
    except zipfile.BadZipFile:
        raise HttpError(400, f"{label}: not a cue .npz (not a zip archive)", "cue") from None
    except OSError as e:
        raise HttpError(400, f"{label}: cannot read the cue ({e})", "cue") from None
    try:
        cue = Cue.load(path)
    except (CueError, ValueError) as e:
        raise HttpError(400, public(str(e), path, label), "cue") from None
    if model_seconds is not None and cue.duration > model_seconds + 1e-6:
        raise HttpError(400, f"{label}: the cue lasts {cue.duration:.2f} s; the model generates at most "
                             f"{model_seconds:g} s: trim it", "cue")
    return cue


def check_keypoints(obj: Any, video_info) -> None:
    from ..cue.keypoints import KeypointError, load_keypoints
    if not isinstance(obj, dict):
        raise HttpError(400, f"keypoints must be a JSON object ({{\"frame\": 0, \"points\": {{...}}}} or "
                             f"{{\"keyframes\": [...]}}), got {type(obj).__name__}", "keypoints")
    try:
        load_keypoints(obj, video_info)
    except (KeypointError, ValueError) as e:
        raise HttpError(400, f"keypoints: {e}", "keypoints") from None


def model_max_seconds() -> float | None:
    """The base generator's longest motion (from its model card), None if unknown."""
    try:
        from ..cards import BaseCard
        from ..motion.features import FPS
        from ..resources import models_dir
        card = BaseCard.load(models_dir() / "base" / "base.json")
        return card.max_tokens * card.downsample / float(FPS)
    except Exception:
        return None


def model_min_seconds() -> float | None:
    """The base generator's shortest motion (one token), None if unknown."""
    try:
        from ..cards import BaseCard
        from ..motion.features import FPS
        from ..resources import models_dir
        return BaseCard.load(models_dir() / "base" / "base.json").downsample / float(FPS)
    except Exception:
        return None
