"""Source motion capture on *any* skeleton: BVH (any hierarchy) and ASF/AMC (Acclaim, CMU/HDM05).

Both readers return a :class:`SourceTake`: joint names and parents (parents before children),
rest offsets in metres, per-frame local rotation matrices, the root's translation in metres and
the frame rate. ``retarget.retarget`` maps a SourceTake onto the 22-joint skeleton.

Conventions (the same as the rest of the project): ``rotations[f, j]`` maps vectors of joint
``j``'s frame into its parent's frame; a joint's world position is its parent's world position
plus the parent's world rotation applied to the joint's local offset; metres, y up.

* BVH: parsed by :mod:`anyact_runtime.motion.bvh` (any channel count and Euler order per joint, End
  Sites, position channels on non-root joints, which replace that joint's OFFSET for the frame).
  The file's unit is not stored in the file: ``units_to_m`` says it (0.01: centimetres, as in
  every BVH here). A z-up file can be turned y-up with ``up="z"``.
* ASF/AMC: ``:units`` ``length L`` means file lengths (bone lengths and root translations) are in
  units of 1/L inches, the Acclaim/CMU convention (HDM05: ``length 0.45``); ``angle deg|rad``.
  Each bone becomes a joint at the bone's *start* (its parent bone's end), so the joint named
  ``lfemur`` is the hip joint and rotates the thigh. With a bone's ``axis`` rotation C (Euler
  angles in the axis' order, first letter applied first) and the frame's dof rotation M (the
  ``dof`` values in their listed order, first applied first), the local rotation is
  ``C M C^-1``: joint frames are world-aligned in the rest pose, so the zero pose *is* the ASF
  rest pose (a T-pose-like stance). AMC files carry no frame rate: pass ``fps`` (HDM05: 120).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from anyact_runtime.errors import AnyActError
from anyact_runtime.motion.bvh import read_bvh
from anyact_runtime.motion.rotations import axis_rotation, euler_to_matrix


class MocapError(AnyActError):
    """A motion capture file (BVH, ASF or AMC) that cannot be read; the message names the file."""


INCH_M = 0.0254
HDM05_FPS = 120.0


@dataclass
class SourceTake:
    """One take on its own skeleton. ``translations`` is only set where position channels animate
    non-root joints (``None``: every non-root joint sits at its rest offset in every frame)."""

    names: list[str]
    parents: list[int]
    offsets: np.ndarray              # (J, 3) metres, rest offset of each joint in its parent's frame
    rotations: np.ndarray            # (F, J, 3, 3) local rotations (joint frame -> parent frame)
    root_translation: np.ndarray     # (F, 3) metres, world position of the root joint
    fps: float
    translations: np.ndarray | None = None       # (F, J, 3) metres, per-frame local offsets
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)  # joint -> End Site offset (metres)
    path: str = "<take>"

    def __post_init__(self) -> None:
        self.names = [str(n) for n in self.names]
        self.parents = [int(p) for p in self.parents]
        self.offsets = np.asarray(self.offsets, dtype=np.float64)
        self.rotations = np.asarray(self.rotations, dtype=np.float64)
        self.root_translation = np.asarray(self.root_translation, dtype=np.float64)
        j = len(self.names)
        where = self.path
        if j == 0 or len(self.parents) != j:
            raise MocapError(f"{where}: {j} joint names but {len(self.parents)} parents")
        if len(set(self.names)) != j:
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise MocapError(f"{where}: duplicate joint name(s) {dup}")
        if self.parents[0] != -1 or any(not (0 <= p < k) for k, p in enumerate(self.parents) if k > 0):
            raise MocapError(f"{where}: joint 0 must be the root and every parent must come before its children")
        if self.offsets.shape != (j, 3):
            raise MocapError(f"{where}: offsets must be ({j}, 3), got {self.offsets.shape}")
        if self.rotations.ndim != 4 or self.rotations.shape[1:] != (j, 3, 3) or self.rotations.shape[0] < 1:
            raise MocapError(f"{where}: rotations must be (F >= 1, {j}, 3, 3), got {self.rotations.shape}")
        f = self.rotations.shape[0]
        if self.root_translation.shape != (f, 3):
            raise MocapError(f"{where}: root_translation must be ({f}, 3), got {self.root_translation.shape}")
        if self.translations is not None:
            self.translations = np.asarray(self.translations, dtype=np.float64)
            if self.translations.shape != (f, j, 3):
                raise MocapError(f"{where}: translations must be ({f}, {j}, 3), got {self.translations.shape}")
        arrays = [self.offsets, self.rotations, self.root_translation] + \
            ([self.translations] if self.translations is not None else [])
        if not all(np.isfinite(a).all() for a in arrays):
            raise MocapError(f"{where}: NaN or inf in the take")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise MocapError(f"{where}: frame rate must be positive, got {self.fps}")
        self.fps = float(self.fps)
        self.end_sites = {int(k): np.asarray(v, dtype=np.float64) for k, v in self.end_sites.items()}

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise MocapError(f"{self.path}: no joint named {name!r}") from None

    def local_translations(self) -> np.ndarray:
        """(F, J, 3): each joint's offset per frame (the root's is its world translation)."""
        if self.translations is not None:
            t = self.translations.copy()
        else:
            t = np.broadcast_to(self.offsets, (self.num_frames, self.num_joints, 3)).copy()
        t[:, 0] = self.root_translation
        return t

    def world(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (F, J, 3, 3) and positions (F, J, 3) by forward kinematics."""
        trans = self.local_translations()
        wr = np.empty_like(self.rotations)
        wp = np.empty_like(trans)
        for k, p in enumerate(self.parents):
            if p < 0:
                wr[:, k], wp[:, k] = self.rotations[:, k], trans[:, k]
            else:
                wr[:, k] = wr[:, p] @ self.rotations[:, k]
                wp[:, k] = wp[:, p] + np.einsum("fab,fb->fa", wr[:, p], trans[:, k])
        return wr, wp

    def slice(self, start: int, stop: int) -> SourceTake:
        """Frames [start, stop) as a new take."""
        if not (0 <= start < stop <= self.num_frames):
            raise ValueError(f"bad frame range [{start}, {stop}) for a take of {self.num_frames} frames")
        return SourceTake(self.names, self.parents, self.offsets, self.rotations[start:stop],
                          self.root_translation[start:stop], self.fps,
                          None if self.translations is None else self.translations[start:stop],
                          self.end_sites, self.path)

    def rest_positions(self) -> np.ndarray:
        """(J, 3) joint positions of the zero pose (every rotation identity, root at the origin)."""
        pos = np.zeros((self.num_joints, 3))
        for k, p in enumerate(self.parents):
            if p >= 0:
                pos[k] = pos[p] + self.offsets[k]
        return pos


def longest_clean_run(take: SourceTake, joints: list[str] | None = None,
                      max_speed: float = 15.0) -> tuple[int, int, int]:
    """The longest frame range [start, stop) without a discontinuity, and how many there are.

    A discontinuity is a step between consecutive frames in which one of ``joints`` (default:
    all) moves faster than ``max_speed`` m/s: no body joint does that, a corrupt frame does (a
    bind pose spliced in front of a take, a knee flipping to the other side of the leg)."""
    idx = list(range(take.num_joints)) if joints is None else [take.index(n) for n in joints]
    if take.num_frames < 2:
        return 0, take.num_frames, 0
    _, wp = take.world()
    speed = np.linalg.norm(np.diff(wp[:, idx], axis=0), axis=-1).max(axis=1) * take.fps
    cuts = np.flatnonzero(speed > max_speed)
    bounds = np.concatenate([[0], cuts + 1, [take.num_frames]])
    k = int(np.argmax(np.diff(bounds)))
    return int(bounds[k]), int(bounds[k + 1]), int(len(cuts))


def _round_fps(fps: float) -> float:
    """'Frame Time: 0.016667' is 60 fps and 0.0333333 is 30 fps: snap rates within 0.01 of an integer."""
    return float(round(fps)) if abs(fps - round(fps)) < 1e-2 else float(fps)


# z-up -> y-up: (x, y, z) -> (x, z, -y); a z-up figure facing -y then faces +z.
_Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


# ==============================================================================================
# BVH
# ==============================================================================================

def read_bvh_take(path: str | Path, *, units_to_m: float = 0.01, up: str = "y") -> SourceTake:
    """Any BVH file -> SourceTake in metres, y up. Raises BvhError (an AnyActError) naming the file."""
    path = Path(path)
    if up not in ("y", "z"):
        raise ValueError(f"up must be 'y' or 'z', got {up!r}")
    if not (math.isfinite(units_to_m) and units_to_m > 0):
        raise ValueError(f"units_to_m must be positive, got {units_to_m}")
    data = read_bvh(path)
    rot, trans = data.local_transforms()
    trans = trans * units_to_m
    root_t = trans[:, 0].copy()
    animated = any(any(c.endswith("position") for c in chans) for chans in data.channels[1:])
    if up == "z":
        rot[:, 0] = _Z_UP_TO_Y_UP @ rot[:, 0]
        root_t = root_t @ _Z_UP_TO_Y_UP.T
    return SourceTake(
        names=list(data.names), parents=list(data.parents), offsets=data.offsets * units_to_m,
        rotations=rot, root_translation=root_t, fps=_round_fps(1.0 / data.frame_time),
        translations=trans if animated else None,
        end_sites={k: v * units_to_m for k, v in data.end_sites.items()}, path=str(path))


# ==============================================================================================
# ASF / AMC
# ==============================================================================================

@dataclass
class AsfBone:
    name: str
    direction: np.ndarray        # (3,) unit vector, world frame of the rest pose
    length: float                # file units
    axis: np.ndarray             # (3,) angles, file angle unit
    axis_order: str              # e.g. "XYZ"
    dofs: list[str]              # e.g. ["rx", "ry", "rz"]


@dataclass
class AsfSkeleton:
    path: str
    length_multiplier: float     # `:units length` (HDM05/CMU: 0.45)
    angle_unit: str              # "deg" | "rad"
    root_order: list[str]        # e.g. ["TX", "TY", "TZ", "RX", "RY", "RZ"]
    root_axis: str               # order of the root orientation, e.g. "XYZ"
    root_position: np.ndarray    # (3,) file units
    root_orientation: np.ndarray  # (3,) file angle unit
    bones: dict[str, AsfBone]
    children: dict[str, list[str]]  # hierarchy, "root" included

    def joint_order(self) -> list[str]:
        """'root' then every bone, depth first in the hierarchy's order (parents before children)."""
        out, stack = [], ["root"]
        while stack:
            b = stack.pop()
            out.append(b)
            stack.extend(reversed(self.children.get(b, [])))
        return out


_ROT_DOFS = ("rx", "ry", "rz")
_AXES = "XYZ"


def _asf_fail(path, msg: str):
    raise MocapError(f"{path}: {msg}")


def _floats(path, tokens: list[str], n: int, what: str) -> np.ndarray:
    if len(tokens) < n:
        _asf_fail(path, f"{what}: expected {n} numbers, got {len(tokens)}")
    try:
        v = np.array([float(t) for t in tokens[:n]])
    except ValueError:
        _asf_fail(path, f"{what}: not a number in {' '.join(tokens[:n])!r}")
    if not np.isfinite(v).all():
        _asf_fail(path, f"{what}: NaN or inf")
    return v


def _axis_order(path, token: str, what: str) -> str:
    order = token.upper()
    if len(order) != 3 or sorted(order) != list(_AXES):
        _asf_fail(path, f"{what}: axis order must be a permutation of XYZ, got {token!r}")
    return order


def _read_text(path: Path, kind: str) -> str:
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise MocapError(f"{path}: cannot read {kind} file ({e.strerror})") from e
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")  # comments in HDM05 files carry Latin-1 umlauts


def read_asf(path: str | Path) -> AsfSkeleton:
    """Parse an ASF skeleton file; every problem raises MocapError naming the file and what is wrong."""
    path = Path(path)
    text = _read_text(path, "ASF")
    sections: dict[str, list[tuple[int, list[str]]]] = {}
    current = None
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        if s.startswith(":"):
            head = s.split()
            current = head[0][1:].lower()
            sections.setdefault(current, [])
            if len(head) > 1:
                sections[current].append((lineno, head[1:]))
            continue
        if current is None:
            _asf_fail(path, f"line {lineno}: text before the first ':' section (not an ASF file?)")
        sections[current].append((lineno, s.split()))
    for need in ("root", "bonedata", "hierarchy"):
        if need not in sections:
            _asf_fail(path, f"no :{need} section (not an ASF file, or truncated)")

    length_mult, angle_unit = 1.0, "deg"
    for lineno, toks in sections.get("units", []):
        key = toks[0].lower()
        if key == "length":
            length_mult = float(_floats(path, toks[1:], 1, f"line {lineno}: units length")[0])
            if length_mult <= 0:
                _asf_fail(path, f"line {lineno}: units length must be positive, got {length_mult}")
        elif key == "angle":
            if len(toks) < 2 or toks[1].lower() not in ("deg", "rad"):
                _asf_fail(path, f"line {lineno}: units angle must be 'deg' or 'rad', got {' '.join(toks[1:])!r}")
            angle_unit = toks[1].lower()

    root_order, root_axis = ["TX", "TY", "TZ", "RX", "RY", "RZ"], "XYZ"
    root_pos, root_ori = np.zeros(3), np.zeros(3)
    for lineno, toks in sections["root"]:
        key = toks[0].lower()
        if key == "order":
            root_order = [t.upper() for t in toks[1:]]
            bad = [t for t in root_order if t not in ("TX", "TY", "TZ", "RX", "RY", "RZ")]
            if bad or len(set(root_order)) != len(root_order) or not root_order:
                _asf_fail(path, f"line {lineno}: bad root order {' '.join(toks[1:])!r}")
        elif key == "axis":
            if len(toks) < 2:
                _asf_fail(path, f"line {lineno}: root axis needs an order such as XYZ")
            root_axis = _axis_order(path, toks[1], f"line {lineno}: root axis")
        elif key == "position":
            root_pos = _floats(path, toks[1:], 3, f"line {lineno}: root position")
        elif key == "orientation":
            root_ori = _floats(path, toks[1:], 3, f"line {lineno}: root orientation")

    bones: dict[str, AsfBone] = {}
    block: dict | None = None
    for lineno, toks in sections["bonedata"]:
        key = toks[0].lower()
        if key == "begin":
            if block is not None:
                _asf_fail(path, f"line {lineno}: 'begin' inside an unfinished bone block")
            block = {"line": lineno}
        elif key == "end":
            if block is None:
                _asf_fail(path, f"line {lineno}: 'end' without 'begin' in :bonedata")
            name = block.get("name")
            where = f"bone {name!r} (line {block['line']})" if name else f"bone block at line {block['line']}"
            for need in ("name", "direction", "length"):
                if need not in block:
                    _asf_fail(path, f"{where}: no {need}")
            if name == "root" or name in bones:
                _asf_fail(path, f"{where}: duplicate bone name")
            d = block["direction"]
            n = float(np.linalg.norm(d))
            if n < 1e-9 and block["length"] > 0:
                _asf_fail(path, f"{where}: zero direction vector")
            bones[name] = AsfBone(name, d / n if n >= 1e-9 else d, block["length"],
                                  block.get("axis", np.zeros(3)), block.get("axis_order", "XYZ"), block.get("dof", []))
            block = None
        elif block is None:
            _asf_fail(path, f"line {lineno}: {toks[0]!r} outside a begin/end bone block")
        elif key == "name":
            if len(toks) < 2:
                _asf_fail(path, f"line {lineno}: bone name missing")
            block["name"] = toks[1]
        elif key == "id":
            pass
        elif key == "direction":
            block["direction"] = _floats(path, toks[1:], 3, f"line {lineno}: direction")
        elif key == "length":
            block["length"] = float(_floats(path, toks[1:], 1, f"line {lineno}: length")[0])
            if block["length"] < 0:
                _asf_fail(path, f"line {lineno}: negative bone length")
        elif key == "axis":
            block["axis"] = _floats(path, toks[1:], 3, f"line {lineno}: axis")
            if len(toks) < 5:
                _asf_fail(path, f"line {lineno}: axis needs three angles and an order such as XYZ")
            block["axis_order"] = _axis_order(path, toks[4], f"line {lineno}: axis")
        elif key == "dof":
            dofs = [t.lower() for t in toks[1:]]
            unsupported = [d for d in dofs if d not in _ROT_DOFS]
            if unsupported:
                _asf_fail(path, f"line {lineno}: dof {unsupported} not supported (only rx, ry, rz on bones)")
            if len(set(dofs)) != len(dofs):
                _asf_fail(path, f"line {lineno}: repeated dof in {dofs}")
            block["dof"] = dofs
        elif key in ("limits", "bodymass", "cofmass") or key.startswith("("):
            pass  # joint limits and masses do not change the motion
        else:
            _asf_fail(path, f"line {lineno}: unknown bone field {toks[0]!r}")
    if block is not None:
        _asf_fail(path, f"bone block at line {block['line']} has no 'end' (truncated?)")
    if not bones:
        _asf_fail(path, ":bonedata has no bones")

    children: dict[str, list[str]] = {}
    parent_of: dict[str, str] = {}
    for lineno, toks in sections["hierarchy"]:
        if toks[0].lower() in ("begin", "end"):
            continue
        par, kids = toks[0], toks[1:]
        if par != "root" and par not in bones:
            _asf_fail(path, f"line {lineno}: :hierarchy names unknown bone {par!r}")
        for k in kids:
            if k not in bones:
                _asf_fail(path, f"line {lineno}: :hierarchy names unknown bone {k!r}")
            if k in parent_of:
                _asf_fail(path, f"line {lineno}: bone {k!r} has two parents ({parent_of[k]!r} and {par!r})")
            parent_of[k] = par
        children.setdefault(par, []).extend(kids)
    skel = AsfSkeleton(str(path), length_mult, angle_unit, root_order, root_axis, root_pos, root_ori, bones, children)
    reached = skel.joint_order()
    if len(reached) != len(set(reached)):
        _asf_fail(path, ":hierarchy has a cycle")
    loose = sorted(set(bones) - set(reached))
    if loose:
        _asf_fail(path, f"bone(s) {loose} are not attached to the root in :hierarchy")
    return skel


def _extrinsic(angles: np.ndarray, order: str) -> np.ndarray:
    """Rotations applied in ``order`` about fixed axes, the first letter first: (..., 3) -> (..., 3, 3)."""
    angles = np.asarray(angles, dtype=np.float64)
    return euler_to_matrix(angles[..., ::-1], order[::-1])


def read_amc(path: str | Path, skel: AsfSkeleton) -> tuple[np.ndarray, dict[str, np.ndarray], str]:
    """Parse an AMC file against its skeleton: (root values (F, len(root order)), per-bone dof
    values {bone: (F, n_dof)}, angle unit). Every frame must list the root and every bone with dofs."""
    path = Path(path)
    text = _read_text(path, "AMC")
    angle_unit = skel.angle_unit
    need = {"root": len(skel.root_order)} | {b.name: len(b.dofs) for b in skel.bones.values() if b.dofs}
    frames: list[dict[str, np.ndarray]] = []
    numbers: list[int] = []
    current: dict[str, np.ndarray] | None = None

    def close(lineno: int) -> None:
        if current is None:
            return
        missing = [b for b in need if b not in current]
        if missing:
            _asf_fail(path, f"frame {numbers[-1]} (ending before line {lineno}) lacks {missing}")
        frames.append(current)

    lines = text.splitlines()
    for lineno, line in enumerate(lines, 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if s.startswith(":"):
            tag = s.split()[0].upper()
            if tag == ":DEGREES":
                angle_unit = "deg"
            elif tag == ":RADIANS":
                angle_unit = "rad"
            continue
        toks = s.split()
        if len(toks) == 1 and re.fullmatch(r"[+-]?\d+", toks[0]):
            close(lineno)
            n = int(toks[0])
            if numbers and n != numbers[-1] + 1:
                _asf_fail(path, f"line {lineno}: frame {n} follows frame {numbers[-1]} (frames must be consecutive)")
            numbers.append(n)
            current = {}
            continue
        if current is None:
            _asf_fail(path, f"line {lineno}: bone values before the first frame number")
        name = toks[0]
        if name not in need:
            if name in skel.bones:
                _asf_fail(path, f"line {lineno}: bone {name!r} has no dof in {Path(skel.path).name} but values here")
            _asf_fail(path, f"line {lineno}: unknown bone {name!r} (not in {Path(skel.path).name})")
        if name in current:
            _asf_fail(path, f"line {lineno}: bone {name!r} given twice in frame {numbers[-1]}")
        if len(toks) - 1 != need[name]:
            _asf_fail(path, f"line {lineno}: bone {name!r} needs {need[name]} values, got {len(toks) - 1}")
        current[name] = _floats(path, toks[1:], need[name], f"line {lineno}: bone {name!r}")
    close(len(lines) + 1)
    if not frames:
        _asf_fail(path, "no frames (empty or not an AMC file)")
    root = np.stack([fr["root"] for fr in frames])
    dofs = {b: np.stack([fr[b] for fr in frames]) for b in need if b != "root"}
    return root, dofs, angle_unit


def read_asf_amc(asf_path: str | Path, amc_path: str | Path, *, fps: float = HDM05_FPS,
                 length_unit_m: float = INCH_M, skeleton: AsfSkeleton | None = None) -> SourceTake:
    """ASF skeleton + AMC motion -> SourceTake in metres (y up, as in the files), at ``fps``.

    ``length_unit_m``: metres per unit of file length times the ASF ``length`` multiplier (Acclaim
    files measure in inches / multiplier). Pass ``skeleton`` to reuse a parsed ASF."""
    skel = skeleton if skeleton is not None else read_asf(asf_path)
    root_vals, dof_vals, amc_angle = read_amc(amc_path, skel)
    scale = length_unit_m / skel.length_multiplier
    to_rad = (lambda a: np.deg2rad(a)) if amc_angle == "deg" else (lambda a: np.asarray(a, np.float64))
    axis_to_rad = (lambda a: np.deg2rad(a)) if skel.angle_unit == "deg" else (lambda a: np.asarray(a, np.float64))
    names = skel.joint_order()
    index = {n: i for i, n in enumerate(names)}
    parent_bone = {k: p for p, kids in skel.children.items() for k in kids}
    f = root_vals.shape[0]
    j = len(names)
    parents = [-1] + [index[parent_bone[n]] for n in names[1:]]
    offsets = np.zeros((j, 3))
    for i, n in enumerate(names[1:], 1):
        p = parent_bone[n]
        if p != "root":
            pb = skel.bones[p]
            offsets[i] = pb.direction * pb.length * scale
    end_sites = {index[n]: skel.bones[n].direction * skel.bones[n].length * scale
                 for n in names[1:] if not skel.children.get(n)}

    rotations = np.broadcast_to(np.eye(3), (f, j, 3, 3)).copy()
    # root: translation and rotation channels in the ASF root order, rotations applied in that order
    rot_chans = [c for c in skel.root_order if c.startswith("R")]
    trans = np.zeros((f, 3))
    for c, col in zip(skel.root_order, root_vals.T):
        if c.startswith("T"):
            trans[:, _AXES.index(c[1])] = col * scale
    m_root = np.broadcast_to(np.eye(3), (f, 3, 3)).copy()
    for c in rot_chans:
        m_root = axis_rotation(c[1], to_rad(root_vals[:, skel.root_order.index(c)])) @ m_root
    c_root = _extrinsic(axis_to_rad(skel.root_orientation), skel.root_axis)
    rotations[:, 0] = c_root @ m_root @ c_root.T
    for i, n in enumerate(names[1:], 1):
        bone = skel.bones[n]
        if not bone.dofs:
            continue
        vals = to_rad(dof_vals[n])
        m = np.broadcast_to(np.eye(3), (f, 3, 3)).copy()
        for k, d in enumerate(bone.dofs):
            m = axis_rotation(d[1].upper(), vals[:, k]) @ m
        c = _extrinsic(axis_to_rad(bone.axis), bone.axis_order)
        rotations[:, i] = c @ m @ c.T
    return SourceTake(names, parents, offsets, rotations, trans, fps, None, end_sites, path=str(amc_path))


def asf_bone_lengths_m(skel: AsfSkeleton, length_unit_m: float = INCH_M) -> dict[str, float]:
    """Every bone's length in metres (``length`` x the unit scale)."""
    scale = length_unit_m / skel.length_multiplier
    return {n: b.length * scale for n, b in skel.bones.items()}
