"""ASF / AMC motion capture (CMU, HDM05): the skeleton file, the motion file, and both read into a
:class:`~anyact_training.data.mocap_readers.SourceTake`."""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from anyact_runtime.motion.rotations import axis_rotation, euler_to_matrix

from .mocap_readers import MocapError, SourceTake

INCH_M = 0.0254
HDM05_FPS = 120.0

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
