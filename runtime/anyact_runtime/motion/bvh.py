"""BVH reading and writing in numpy.

The reader accepts any BVH hierarchy (any channel count and Euler order per joint); a position
channel of a non-root joint *replaces* that joint's OFFSET for the frame (as Blender's importer
does). Values stay in the file's units (the Bandai data and our writer use centimetres).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import BvhError
from .rotations import euler_to_matrix

_POS = ("Xposition", "Yposition", "Zposition")
_ROT = ("Xrotation", "Yrotation", "Zrotation")


@dataclass
class BvhData:
    names: list[str]
    parents: list[int]
    offsets: np.ndarray            # (J, 3) file units
    channels: list[list[str]]      # per joint
    end_sites: dict[int, np.ndarray]  # joint index -> End Site offset
    frame_time: float
    values: np.ndarray             # (F, total channels), degrees and file units

    @property
    def num_frames(self) -> int:
        return int(self.values.shape[0])

    def local_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame local rotations (F, J, 3, 3) and translations (F, J, 3)."""
        f, j = self.num_frames, len(self.names)
        rot = np.broadcast_to(np.eye(3), (f, j, 3, 3)).copy()
        trans = np.broadcast_to(self.offsets, (f, j, 3)).copy()
        col = 0
        for k, chans in enumerate(self.channels):
            block = self.values[:, col:col + len(chans)]
            col += len(chans)
            rot_names = [c for c in chans if c in _ROT]
            if rot_names:
                order = "".join(c[0] for c in rot_names)
                angles = np.stack([block[:, chans.index(c)] for c in rot_names], -1)
                rot[:, k] = euler_to_matrix(np.deg2rad(angles), order)
            for axis, c in enumerate(_POS):
                if c in chans:
                    trans[:, k, axis] = block[:, chans.index(c)]
        return rot, trans

    def world_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (F, J, 3, 3) and positions (F, J, 3) by forward kinematics."""
        rot, trans = self.local_transforms()
        wr, wp = np.empty_like(rot), np.empty_like(trans)
        for k, p in enumerate(self.parents):
            if p < 0:
                wr[:, k], wp[:, k] = rot[:, k], trans[:, k]
            else:
                wr[:, k] = wr[:, p] @ rot[:, k]
                wp[:, k] = wp[:, p] + np.einsum("fab,fb->fa", wr[:, p], trans[:, k])
        return wr, wp


def _fail(path, reason: str):
    raise BvhError(f"{path}: {reason}")


def parse_bvh(text: str, path: str | Path = "<string>") -> BvhData:
    if "MOTION" not in text:
        _fail(path, "no MOTION section (not a BVH file, or truncated before the motion data)")
    head, motion = text.split("MOTION", 1)
    tokens = head.split()
    if not tokens or tokens[0] != "HIERARCHY":
        _fail(path, "does not start with HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    end_sites: dict[int, np.ndarray] = {}
    stack: list[int] = []
    pending: int | None = None  # joint whose '{' we expect next; -2 for an End Site
    i = 1
    try:
        while i < len(tokens):
            tok = tokens[i]
            if tok in ("ROOT", "JOINT"):
                if tok == "ROOT" and names:
                    _fail(path, "more than one ROOT is not supported")
                names.append(tokens[i + 1])
                parents.append(stack[-1] if stack else -1)
                offsets.append([0.0, 0.0, 0.0])
                channels.append([])
                pending = len(names) - 1
                i += 2
            elif tok == "End":
                pending = -2
                i += 2
            elif tok == "{":
                stack.append(pending if pending is not None else -3)
                pending = None
                i += 1
            elif tok == "}":
                if not stack:
                    _fail(path, "unbalanced '}' in HIERARCHY")
                stack.pop()
                i += 1
            elif tok == "OFFSET":
                vals = [float(v) for v in tokens[i + 1:i + 4]]
                if stack and stack[-1] == -2:
                    end_sites[next(k for k in reversed(stack[:-1]) if k >= 0)] = np.array(vals)
                elif stack and stack[-1] >= 0:
                    offsets[stack[-1]] = vals
                i += 4
            elif tok == "CHANNELS":
                n = int(tokens[i + 1])
                chans = tokens[i + 2:i + 2 + n]
                bad = [c for c in chans if c not in _POS + _ROT]
                if bad or len(chans) != n:
                    _fail(path, f"bad CHANNELS line for joint {names[stack[-1]]!r}: {chans}")
                channels[stack[-1]] = chans
                i += 2 + n
            else:
                _fail(path, f"unexpected token {tok!r} in HIERARCHY")
    except (IndexError, ValueError) as e:
        if isinstance(e, BvhError):
            raise
        _fail(path, f"malformed HIERARCHY ({e})")
    if stack:
        _fail(path, "HIERARCHY ends inside an unclosed '{' (truncated?)")
    if not names:
        _fail(path, "HIERARCHY has no joints")
    lines = motion.strip().splitlines()
    if len(lines) < 2 or not lines[0].startswith("Frames:") or not lines[1].startswith("Frame Time:"):
        _fail(path, "MOTION section lacks the 'Frames:' and 'Frame Time:' lines")
    try:
        n_frames = int(lines[0].split(":", 1)[1])
        frame_time = float(lines[1].split(":", 1)[1])
    except ValueError:
        _fail(path, "unreadable 'Frames:' or 'Frame Time:' value")
    if n_frames <= 0:
        _fail(path, f"zero frames (Frames: {n_frames})")
    if not math.isfinite(frame_time) or frame_time <= 0:
        _fail(path, f"Frame Time must be a positive number, got {frame_time}")
    n_chan = sum(len(c) for c in channels)
    try:
        flat = np.array(" ".join(lines[2:]).split(), dtype=np.float64)
    except ValueError:
        _fail(path, "motion data contains a non-numeric value")
    if flat.size != n_frames * n_chan:
        got = flat.size / max(n_chan, 1)
        _fail(path, f"truncated or padded motion data: header says {n_frames} frames x {n_chan} channels, "
                    f"found {flat.size} values ({got:.1f} frames)")
    values = flat.reshape(n_frames, n_chan)
    if not np.isfinite(values).all():
        bad_frame = int(np.argwhere(~np.isfinite(values))[0, 0])
        _fail(path, f"non-finite value (NaN or inf) in the motion data, first at frame {bad_frame}")
    return BvhData(names, parents, np.array(offsets, dtype=np.float64), channels, end_sites, frame_time, values)


def read_bvh(path: str | Path) -> BvhData:
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise BvhError(f"{path}: cannot read ({e.strerror})") from e
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        _fail(path, "not UTF-8 text (binary file?)")
    return parse_bvh(text, path)


def _fmt(x: float) -> str:
    s = f"{x:.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def format_bvh(data: BvhData) -> str:
    """Serialise a BvhData (six decimals, trailing zeros dropped); deterministic byte for byte."""
    out = ["HIERARCHY"]
    kids = {k: [i for i, p in enumerate(data.parents) if p == k] for k in range(len(data.names))}

    def emit(k: int, depth: int) -> None:
        ind = "  " * depth
        out.append(f"{ind}{'ROOT' if data.parents[k] < 0 else 'JOINT'} {data.names[k]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}  OFFSET {' '.join(_fmt(v) for v in data.offsets[k])}")
        out.append(f"{ind}  CHANNELS {len(data.channels[k])} {' '.join(data.channels[k])}")
        for c in kids[k]:
            emit(c, depth + 1)
        if k in data.end_sites:
            out.append(f"{ind}  End Site")
            out.append(f"{ind}  {{")
            out.append(f"{ind}    OFFSET {' '.join(_fmt(v) for v in data.end_sites[k])}")
            out.append(f"{ind}  }}")
        out.append(f"{ind}}}")

    emit(data.parents.index(-1), 0)
    out.append("MOTION")
    out.append(f"Frames: {data.num_frames}")
    out.append(f"Frame Time: {data.frame_time:.8f}")
    out.extend(" ".join(_fmt(v) for v in row) for row in data.values)
    return "\n".join(out) + "\n"


def write_bvh(path: str | Path, data: BvhData) -> None:
    Path(path).write_text(format_bvh(data), encoding="utf-8")
