"""Source mocap readers: any-skeleton BVH and ASF/AMC -> SourceTake (metres, y up); known answers
on tiny hand-written files, HDM05 bone lengths, clear errors for malformed files."""
from __future__ import annotations

import os
import tarfile
from pathlib import Path

import numpy as np
import pytest

from anyact_runtime.errors import AnyActError
from anyact_runtime.motion.rotations import axis_rotation
from anyact_training.data.asf_amc import INCH_M, asf_bone_lengths_m, read_asf, read_asf_amc
from anyact_training.data.mocap_readers import MocapError, SourceTake, longest_clean_run, read_bvh_take

pytestmark = pytest.mark.torch

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("ANYACT_SHARED", ROOT.parent / "shared"))
HDM05_ARCHIVE = SHARED / "data" / "mocap" / "hdm05-cuts" / "hdm05-cuts-amc.tar.xz"

# ---- a tiny ASF/AMC pair with a known answer --------------------------------------------------
# length 0.5: file lengths are in half inches. thigh 10 -> 20 in = 0.508 m; arm 5 -> 0.254 m;
# hand 2.5 -> 0.127 m. The arm's axis turns its frame 90 degrees about z, so its dof rx rotates
# about world +y in the rest pose.
TINY_ASF = """# hand-written
:version 1.10
:name tiny
:units
  mass 1.0
  length 0.5
  angle deg
:documentation
  a three-bone test skeleton
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name thigh
     direction 0 -1 0
     length 10
     axis 0 0 0 XYZ
    dof rx
    limits (-160.0 20.0)
  end
  begin
     id 2
     name arm
     direction 1 0 0
     length 5
     axis 0 0 90 XYZ
    dof rx ry
    limits (-90 90)
           (-90 90)
  end
  begin
     id 3
     name hand
     direction 1 0 0
     length 2.5
     axis 0 0 0 XYZ
  end
:hierarchy
  begin
    root thigh arm
    arm hand
  end
"""
TINY_AMC = """# frames
:FULLY-SPECIFIED
:DEGREES
1
root 2 4 6 0 90 0
thigh 90
arm 90 0
2
root 0 0 0 0 0 0
thigh 0
arm 0 0
"""


def write_pair(tmp_path: Path, asf: str = TINY_ASF, amc: str = TINY_AMC) -> tuple[Path, Path]:
    a, m = tmp_path / "tiny.asf", tmp_path / "tiny.amc"
    a.write_text(asf)
    m.write_text(amc)
    return a, m


def end_position(take: SourceTake, wr, wp, name: str, frame: int) -> np.ndarray:
    k = take.index(name)
    return wp[frame, k] + wr[frame, k] @ take.end_sites[k]


def test_tiny_asf_amc_known_answer(tmp_path):
    asf, amc = write_pair(tmp_path)
    take = read_asf_amc(asf, amc, fps=120.0)
    assert take.names == ["root", "thigh", "arm", "hand"] and take.parents == [-1, 0, 0, 2]
    assert take.num_frames == 2 and take.fps == 120.0
    unit = INCH_M / 0.5
    assert np.allclose(asf_bone_lengths_m(read_asf(asf))["thigh"], 0.508)
    wr, wp = take.world()
    # frame 2: the rest pose at the origin
    assert np.allclose(wp[1, :3], 0.0)  # root, and the thigh and arm joints at the root
    assert np.allclose(end_position(take, wr, wp, "thigh", 1), [0, -0.508, 0])
    assert np.allclose(wp[1, take.index("hand")], [0.254, 0, 0])
    assert np.allclose(end_position(take, wr, wp, "hand", 1), [0.381, 0, 0])
    # frame 1: root at (2, 4, 6) half-inches, turned 90 degrees about +y
    root = np.array([2.0, 4.0, 6.0]) * unit
    assert np.allclose(wp[0, 0], root)
    assert np.allclose(wr[0, 0], axis_rotation("Y", np.pi / 2))
    # thigh rx 90: (0,-1,0) -> (0,0,-1); then the root's +y turn -> (-1,0,0)
    assert np.allclose(end_position(take, wr, wp, "thigh", 0), root + [-0.508, 0, 0])
    # arm: axis Rz(90), rx 90 -> 90 degrees about +y, after the root's 90: 180 about +y
    assert np.allclose(wr[0, take.index("arm")], axis_rotation("Y", np.pi))
    assert np.allclose(wp[0, take.index("hand")], root + [-0.254, 0, 0])
    assert np.allclose(end_position(take, wr, wp, "hand", 0), root + [-0.381, 0, 0])


def test_dof_order_and_radians(tmp_path):
    """dof values come in the listed order and the first listed turns first; `angle rad` and an
    AMC :RADIANS header are honoured."""
    asf = TINY_ASF.replace("dof rx ry", "dof rz rx").replace("axis 0 0 90 XYZ", "axis 0 0 0 XYZ")
    amc = TINY_AMC.replace("arm 90 0", "arm 90 90")
    take = read_asf_amc(*write_pair(tmp_path, asf, amc))
    wr, wp = take.world()
    # frame 1 without the root's turn: Rz(90) first takes x to y, Rx(90) then takes y to z
    arm_world = wr[0, take.index("arm")]
    d = axis_rotation("Y", np.pi / 2).T @ arm_world @ np.array([1.0, 0, 0])
    assert np.allclose(d, [0, 0, 1]), d
    rad_asf = asf.replace("angle deg", "angle rad")
    rad_amc = amc.replace(":DEGREES", ":RADIANS").replace(" 90", f" {np.pi / 2!r}")
    (tmp_path / "r").mkdir()
    take_r = read_asf_amc(*write_pair(tmp_path / "r", rad_asf, rad_amc))
    assert np.allclose(take_r.world()[1], wp)


@pytest.mark.parametrize("where,old,new,match", [
    ("asf", ":bonedata", ":bonestuff", "no :bonedata"),
    ("asf", "root thigh arm", "root thigh arm leg", "unknown bone 'leg'"),
    ("asf", "dof rx ry", "dof rx tx", r"dof \['tx'\] not supported"),
    ("asf", "angle deg", "angle grad", "angle must be 'deg' or 'rad'"),
    ("asf", "     length 5\n", "", "no length"),
    ("asf", "axis 0 0 90 XYZ", "axis 0 0 90 XYQ", "permutation of XYZ"),
    ("asf", "    arm hand\n", "", r"\['hand'\] are not attached"),
    ("amc", "arm 90 0\n2", "leg 90 0\n2", "unknown bone 'leg'"),
    ("amc", "arm 90 0\n2", "arm 90\n2", "needs 2 values, got 1"),
    ("amc", "thigh 90\narm 90 0\n2", "thigh 90\n2", r"frame 1 .* lacks \['arm'\]"),
    ("amc", "\n2\n", "\n3\n", "frame 3 follows frame 1"),
    ("amc", "thigh 0\n", "thigh zero\n", "not a number"),
    ("amc", "thigh 90\n", "thigh nan\n", "NaN"),
    ("amc", TINY_AMC, ":FULLY-SPECIFIED\n:DEGREES\n", "no frames"),
])
def test_malformed_asf_amc_give_clear_errors(tmp_path, where, old, new, match):
    asf, amc = TINY_ASF, TINY_AMC
    if where == "asf":
        assert old in asf
        asf = asf.replace(old, new)
    else:
        assert old in amc
        amc = amc.replace(old, new)
    a, m = write_pair(tmp_path, asf, amc)
    with pytest.raises(MocapError, match=match) as e:
        read_asf_amc(a, m)
    assert isinstance(e.value, AnyActError)
    assert str(a if where == "asf" else m) in str(e.value)  # names the file


def test_missing_files_give_clear_errors(tmp_path):
    with pytest.raises(AnyActError, match="cannot read ASF"):
        read_asf(tmp_path / "none.asf")
    a, _ = write_pair(tmp_path)
    with pytest.raises(AnyActError, match="cannot read AMC"):
        read_asf_amc(a, tmp_path / "none.amc")


# ---- generic BVH ----------------------------------------------------------------------------
TINY_BVH = """HIERARCHY
ROOT pelvis
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT neck
    {
      OFFSET 0 20 0
      CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
      End Site
      {
        OFFSET 0 5 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.016667
0 100 0 0 0 0 0 0 0 0 20 0 0 0 0
10 100 0 90 0 0 90 0 0 0 30 0 0 0 0
"""


def test_generic_bvh_any_channel_order_and_positions(tmp_path):
    p = tmp_path / "tiny.bvh"
    p.write_text(TINY_BVH)
    take = read_bvh_take(p)
    assert take.fps == 60.0 and take.names == ["pelvis", "spine", "neck"] and take.parents == [-1, 0, 1]
    assert np.allclose(take.offsets, [[0, 0, 0], [0, 0.1, 0], [0, 0.2, 0]])
    assert np.allclose(take.end_sites[2], [0, 0.05, 0])
    wr, wp = take.world()
    assert np.allclose(wp[0], [[0, 1, 0], [0, 1.1, 0], [0, 1.3, 0]])
    # frame 2: root at x = 0.1, turned 90 about y; spine 90 about x (channel order X Y Z);
    # the neck's position channels put it 0.3 along the spine's y
    assert np.allclose(wp[1, 0], [0.1, 1.0, 0])
    spine_world = axis_rotation("Y", np.pi / 2) @ axis_rotation("X", np.pi / 2)
    assert np.allclose(wr[1, 1], spine_world)
    assert np.allclose(wp[1, 2], wp[1, 1] + spine_world @ [0, 0.3, 0])
    assert take.translations is not None and np.allclose(take.translations[1, 2], [0, 0.3, 0])
    # a z-up file: the root turns so that +z becomes +y
    z = read_bvh_take(p, up="z")
    assert np.allclose(z.world()[1][0, 2], [0, 0, -1.3])


def test_bvh_errors_name_the_file(tmp_path):
    p = tmp_path / "cut.bvh"
    p.write_text(TINY_BVH[:-20])
    with pytest.raises(AnyActError, match="cut.bvh.*truncated"):
        read_bvh_take(p)
    with pytest.raises(AnyActError, match="cannot read"):
        read_bvh_take(tmp_path / "none.bvh")


def test_longest_clean_run_cuts_spliced_frames(tmp_path):
    """A bind pose spliced in front (the CMU 7_03..7_12 takes have one) is cut off."""
    p = tmp_path / "tiny.bvh"
    rows = ["300 100 0 0 0 0 0 0 0 0 20 0 0 0 0"] + [f"{i * 0.5} 100 0 0 0 0 0 0 0 0 20 0 0 0 0" for i in range(30)]
    p.write_text(TINY_BVH.split("MOTION")[0] + f"MOTION\nFrames: {len(rows)}\nFrame Time: 0.016667\n" + "\n".join(rows) + "\n")
    take = read_bvh_take(p)
    assert longest_clean_run(take) == (1, 31, 1)
    assert longest_clean_run(take.slice(1, 31)) == (0, 30, 0)


# ---- HDM05 ------------------------------------------------------------------------------------
HDM05_PAIRS = [("train/3/HDM_bd.asf", "train/3/HDM_bd_grabHighR_001_120.amc"),
               ("train/5/HDM_dg.asf", "train/5/HDM_dg_jogLeftCircle4StepsRstart_010_120.amc")]


@pytest.fixture(scope="session")
def hdm05_pairs(tmp_path_factory) -> list[tuple[Path, Path]]:
    """Two HDM05 ASF/AMC pairs: from data/raw/hdm05 (`make ood-data`) or straight from ../shared."""
    raw = ROOT / "data" / "raw" / "hdm05"
    if all((raw / a).exists() and (raw / m).exists() for a, m in HDM05_PAIRS):
        return [(raw / a, raw / m) for a, m in HDM05_PAIRS]
    if not HDM05_ARCHIVE.exists():
        msg = f"HDM05 archive missing at {HDM05_ARCHIVE} (../shared is absent)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    out = tmp_path_factory.mktemp("hdm05")
    want = {n for pair in HDM05_PAIRS for n in pair}
    with tarfile.open(HDM05_ARCHIVE, "r:xz") as tf:
        for member in tf:
            if member.name in want:
                tf.extract(member, out, filter="data")
                want.discard(member.name)
                if not want:
                    break
    return [(out / a, out / m) for a, m in HDM05_PAIRS]


def test_hdm05_bone_lengths_match_the_asf(hdm05_pairs):
    for asf_path, amc_path in hdm05_pairs:
        skel = read_asf(asf_path)
        assert skel.length_multiplier == 0.45 and skel.angle_unit == "deg" and len(skel.bones) == 30
        take = read_asf_amc(asf_path, amc_path, skeleton=skel)
        assert take.fps == 120.0 and take.num_joints == 31 and take.num_frames > 100
        lengths = asf_bone_lengths_m(skel)
        wr, wp = take.world()
        for k, p in enumerate(take.parents):
            if p > 0:  # a joint sits at the end of its parent bone
                got = np.linalg.norm(wp[:, k] - wp[:, p], axis=-1)
                assert np.allclose(got, lengths[take.names[p]], atol=1e-9), take.names[p]
        for k, end in take.end_sites.items():
            got = np.linalg.norm(end)
            assert np.isclose(got, lengths[take.names[k]])
        assert np.isclose(lengths["lfemur"], 7.34031 / 0.45 * INCH_M) or "bd" not in asf_path.name
        # metres, y up: the head is 1.4 - 1.9 m above the lowest toe
        h = wp[:, take.index("head"), 1] - wp[:, [take.index("ltoes"), take.index("rtoes")], 1].min(1)
        assert 1.3 < np.median(h) < 1.9
