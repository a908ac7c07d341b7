"""Mocap readers (BVH, ASF/AMC) and the rig -> 17-joint mapping.

Synthetic files are tiny rigs whose joint positions are worked out by hand in the comments;
real-data checks (shared_dir) read the first clip of every source and compare against the
manifest, an independent BVH parser (bvhio) and known anatomy.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from model import skeleton as S
from model.errors import InputError
from model.mocap import (
    find_asf,
    manifest_fps,
    read_amc,
    read_asf,
    read_bvh,
    read_manifest,
    read_mocap,
    rest_clip,
    to_skeleton17,
    toes,
)
from model.mocap.bvh import forward_kinematics, parse_hierarchy, parse_motion, split_lines
from model.mocap.clip import RawClip, infer_unit
from model.mocap.euler import euler_matrices
from model.mocap.joint_map import head_top_from_eyes
from model.mocap.rig_mapper import map_rig

J = S.JOINT_INDEX
CMU_UNIT = 0.0254 / 0.45


def write(tmp_path: Path, name: str, text: str, newline: str = "\n") -> Path:
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


# ------------------------------------------------------------------------------------ BVH ----

# Root with ZXY rotations, a child with XZY rotations and 6 channels (rotations listed first),
# a grandchild with YXZ rotations, an End Site.
CHAIN_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT A
  {
    OFFSET 0 10 0
    CHANNELS 6 Xrotation Zrotation Yrotation Xposition Yposition Zposition
    JOINT B
    {
      OFFSET 10 0 0
      CHANNELS 3 Yrotation Xrotation Zrotation
      End Site
      {
        OFFSET 0 0 5
      }
    }
  }
}
MOTION
Frames: 4
Frame Time: 0.02
1 2 3 0 0 0 0 0 0 0 0 0 0 0 0
0 0 0 90 0 0 0 0 0 0 0 0 0 0 0
0 0 0 0 0 0 0 0 0 1 0 0 90 90 0
0 0 0 0 0 0 90 0 90 0 0 0 0 0 0
"""

# Hand-computed global positions (Hips, A, B, B_End), file units = metres here.
# f0: translation (1,2,3), no rotation.
# f1: root Rz(90): x->y, y->-x. A = (0,0,0)+Rz(0,10,0) = (-10,0,0); B = A+Rz(10,0,0) = (-10,10,0);
#     end = B + Rz(0,0,5) = (-10,10,5).
# f2: A translated by its channels (1,0,0) on top of OFFSET: A = (1,10,0). B has Y=90 then X=90 in
#     YXZ order, R_B = Ry(90) Rx(90): Rx(90)(0,0,5) = (0,-5,0), Ry leaves it: end = B + (0,-5,0).
#     (The reverse order Rx Ry would give (5,0,0).) B = A + (10,0,0) = (11,10,0).
# f3: A has X=90, Z=0, Y=90 in XZY order: R_A = Rx(90) Rz(0) Ry(90). R_A (10,0,0):
#     Ry(90)(10,0,0) = (0,0,-10); Rx(90)(0,0,-10) = (0,10,0). So B = A + (0,10,0) = (0,20,0).
#     end = B + R_A (0,0,5): Ry(90)(0,0,5) = (5,0,0), Rx leaves it: (5,20,0).
CHAIN_EXPECTED = np.array([
    [[1, 2, 3], [1, 12, 3], [11, 12, 3], [11, 12, 8]],
    [[0, 0, 0], [-10, 0, 0], [-10, 10, 0], [-10, 10, 5]],
    [[0, 0, 0], [1, 10, 0], [11, 10, 0], [11, 5, 0]],
    [[0, 0, 0], [0, 10, 0], [0, 20, 0], [5, 20, 0]],
], dtype=float)


def test_bvh_chain_hand_computed(tmp_path):
    clip = read_bvh(write(tmp_path, "chain.bvh", CHAIN_BVH), units="m")
    assert clip.joint_names == ("Hips", "A", "B", "B_End")
    assert clip.parents == (-1, 0, 1, 2)
    assert clip.fps == pytest.approx(50.0)
    assert clip.source == "bvh"
    np.testing.assert_allclose(clip.positions, CHAIN_EXPECTED, atol=1e-9)


def test_bvh_crlf_tabs_and_glued_braces_read_the_same(tmp_path):
    messy = CHAIN_BVH.replace("  ", "\t \t").replace("ROOT Hips\n{", "ROOT Hips {")
    a = read_bvh(write(tmp_path, "lf.bvh", CHAIN_BVH), units="m")
    b = read_bvh(write(tmp_path, "crlf.bvh", messy, "\r\n"), units="m")
    c = read_bvh(write(tmp_path, "cr.bvh", CHAIN_BVH, "\r"), units="m")
    np.testing.assert_allclose(b.positions, a.positions)
    np.testing.assert_allclose(c.positions, a.positions)


def test_bvh_fps_argument_wins_and_units_scale(tmp_path):
    path = write(tmp_path, "chain.bvh", CHAIN_BVH)
    clip = read_bvh(path, fps=60.0, units="cm")
    assert clip.fps == 60.0
    np.testing.assert_allclose(clip.positions, CHAIN_EXPECTED * 0.01, atol=1e-12)
    np.testing.assert_allclose(read_bvh(path, units="0.5").positions, CHAIN_EXPECTED * 0.5, atol=1e-12)
    with pytest.raises(InputError, match="chain.bvh"):
        read_bvh(path, units="furlong")


def test_bvh_root_offset_adds_to_position_channels(tmp_path):
    # iClone style: hip height in the root OFFSET, motion in the channels.
    text = CHAIN_BVH.replace("ROOT Hips\n{\n  OFFSET 0 0 0", "ROOT Hips\n{\n  OFFSET 0 100 0")
    clip = read_bvh(write(tmp_path, "off.bvh", text), units="m")
    np.testing.assert_allclose(clip.positions[0, 0], [1, 102, 3])


HUMANOID_JOINTS = 18  # non-root joints of humanoid_bvh, 3 rotation channels each


def humanoid_bvh(scale: float, z_up: bool = False) -> str:
    """A 1.7-unit-tall T-pose (times `scale`) facing +Z, left = +X; optionally written Z-up."""
    def off(x, y, z):
        v = np.array([x, y, z]) * scale
        if z_up:  # Y-up (x, y, z) written in a Z-up file as (x, -z, y)
            v = np.array([v[0], -v[2], v[1]])
        return "OFFSET " + " ".join(f"{c:.6f}" for c in v)
    leg = lambda side, sx: f"""
  JOINT {side}UpLeg
  {{
    {off(sx * 0.1, -0.05, 0)}
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT {side}Leg
    {{
      {off(0, -0.42, 0)}
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT {side}Foot
      {{
        {off(0, -0.42, 0)}
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT {side}ToeBase
        {{
          {off(0, -0.05, 0.15)}
          CHANNELS 3 Zrotation Xrotation Yrotation
          End Site
          {{
            {off(0, 0, 0.05)}
          }}
        }}
      }}
    }}
  }}"""
    arm = lambda side, sx: f"""
      JOINT {side}Arm
      {{
        {off(sx * 0.2, 0.0, 0)}
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT {side}ForeArm
        {{
          {off(sx * 0.28, 0, 0)}
          CHANNELS 3 Zrotation Xrotation Yrotation
          JOINT {side}Hand
          {{
            {off(sx * 0.25, 0, 0)}
            CHANNELS 3 Zrotation Xrotation Yrotation
            End Site
            {{
              {off(sx * 0.1, 0, 0)}
            }}
          }}
        }}
      }}"""
    hips = np.array([0, 0.94, 0]) * scale
    if z_up:
        hips = np.array([hips[0], -hips[2], hips[1]])
    motion = " ".join(f"{c:.6f}" for c in hips) + " 0" * (3 + 3 * HUMANOID_JOINTS)
    return f"""HIERARCHY
ROOT Hips
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation{leg("Left", 1)}{leg("Right", -1)}
  JOINT Spine
  {{
    {off(0, 0.5, 0)}
    CHANNELS 3 Zrotation Xrotation Yrotation{arm("Left", 1)}{arm("Right", -1)}
    JOINT Neck
    {{
      {off(0, 0.1, 0)}
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT Head
      {{
        {off(0, 0.08, 0)}
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT HeadTop_End
        {{
          {off(0, 0.13, 0)}
          CHANNELS 3 Zrotation Xrotation Yrotation
          End Site
          {{
            {off(0, 0.01, 0)}
          }}
        }}
      }}
    }}
  }}
}}
MOTION
Frames: 2
Frame Time: 0.0333333
{motion}
{motion}
"""


@pytest.mark.parametrize("unit,scale", [("m", 1.0), ("cm", 100.0), ("inch", 1 / 0.0254), ("cmu", 1 / CMU_UNIT)])
def test_bvh_units_inferred_from_stature(tmp_path, unit, scale):
    path = write(tmp_path, "h.bvh", humanoid_bvh(scale))
    clip = read_bvh(path)
    # toe tip on the floor, head-top End Site at 0.94+0.5+0.1+0.08+0.13+0.01 = 1.76 m
    assert clip.positions[0, :, 1].max() == pytest.approx(1.76, abs=1e-5)
    assert infer_unit(clip.positions * scale)[0] == unit  # the file-unit positions


def test_bvh_z_up_file_is_turned_y_up_without_mirroring(tmp_path):
    y_up = read_bvh(write(tmp_path, "y.bvh", humanoid_bvh(100.0)), units="cm")
    z_up = read_bvh(write(tmp_path, "z.bvh", humanoid_bvh(100.0, z_up=True)), units="cm")
    np.testing.assert_allclose(z_up.positions, y_up.positions, atol=1e-6)
    # left stays at +X with the face towards +Z (toes ahead of the ankles)
    p = y_up.positions[0]
    assert p[y_up.index("LeftUpLeg"), 0] > 0 > p[y_up.index("RightUpLeg"), 0]
    assert p[y_up.index("LeftToeBase"), 2] > p[y_up.index("LeftFoot"), 2]


def test_bvh_matches_bvhio_on_synthetic_rig(tmp_path):
    pytest.importorskip("bvhio")
    text = humanoid_bvh(100.0)
    # give every joint some rotation so the comparison is not trivial
    rng = np.random.default_rng(3)
    angles = rng.uniform(-60, 60, size=(2, 3 + 3 * HUMANOID_JOINTS))
    lines = text.splitlines()
    head = "\n".join(lines[:-2])
    motion = "\n".join("0 94 0 " + " ".join(f"{a:.4f}" for a in row) for row in angles)
    path = write(tmp_path, "r.bvh", head + "\n" + motion + "\n")
    compare_with_bvhio(path, frames=[0, 1])


def compare_with_bvhio(path: Path, frames: list[int]) -> None:
    """Our FK in file units against bvhio's world positions (rigs with a zero root OFFSET and
    no position channels below the root, where the two conventions agree)."""
    import bvhio

    lines = split_lines(path)
    hierarchy, motion_index = parse_hierarchy(lines, path)
    values, _ = parse_motion(lines, motion_index, hierarchy.num_channels, path)
    ours = forward_kinematics(hierarchy, values)
    root = bvhio.readAsHierarchy(str(path))
    for frame in frames:
        root.loadPose(frame)
        for joint, _, _ in root.layout():
            i = hierarchy.names.index(joint.Name)
            np.testing.assert_allclose(np.array(joint.PositionWorld), ours[frame, i], atol=2e-3)


# Malformed files: every error names the file and the line.
MALFORMED = {
    "truncated": (CHAIN_BVH.rsplit("\n", 3)[0] + "\n", "truncated MOTION", None),
    "too_many": (CHAIN_BVH + "0 " * 15 + "\n", "4 frames but there are 5", 28),
    "short_row": (CHAIN_BVH.replace("1 2 3 0 0 0 0 0 0 0 0 0 0 0 0", "1 2 3 0 0 0"), "expected 15 values", 24),
    "non_numeric": (CHAIN_BVH.replace("0 0 0 90 0 0", "0 0 0 9x0 0 0"), "not a finite number: '9x0'", 25),
    "nan": (CHAIN_BVH.replace("0 0 0 90 0 0", "0 0 0 nan 0 0"), "not a finite number", 25),
    "missing_brace": (CHAIN_BVH.replace("      }\n    }\n  }\n}", "      }\n    }\n  }"), "missing '}'", 20),
    "bad_channel": (CHAIN_BVH.replace("Yrotation Xrotation Zrotation", "Yrotation Wrotation Zrotation"),
                    "unknown channel 'Wrotation'", 13),
    "bad_offset": (CHAIN_BVH.replace("OFFSET 10 0 0", "OFFSET 10 zero 0"), "expected a number", 12),
    "bad_frames": (CHAIN_BVH.replace("Frames: 4", "Frames: four"), "frame count", 22),
    "no_motion": (CHAIN_BVH.split("MOTION")[0], "no MOTION", None),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_bvh_malformed_raises_input_error_with_file_and_line(tmp_path, case, newline):
    text, message, line = MALFORMED[case]
    path = write(tmp_path, f"{case}.bvh", text, newline)
    with pytest.raises(InputError) as info:
        read_bvh(path)
    err = info.value
    assert err.path == path and f"{case}.bvh" in str(err)
    assert message in str(err)
    assert err.line is not None
    if line is not None:
        assert err.line == line, str(err)


def test_euler_matrices_match_scipy():
    angles = np.random.default_rng(0).uniform(-3, 3, size=(7, 3))
    for axes in ("ZXY", "XZY", "YXZ", "ZYX", "XYZ"):
        np.testing.assert_allclose(euler_matrices(axes, angles, intrinsic=True),
                                   Rotation.from_euler(axes, angles).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(euler_matrices(axes, angles, intrinsic=False),
                                   Rotation.from_euler(axes.lower(), angles).as_matrix(), atol=1e-12)


# -------------------------------------------------------------------------------- ASF/AMC ----

# Units: 1 unit = 1/0.5 inch = 0.0508 m. Bones: "up" (0,1,0) x2 with rx ry rz; "side" (1,0,0)
# x1 whose axis is rotated 90 deg about Z (so its local x is the world y axis), dof rx; "tip"
# (1,0,0) x1 with dofs listed rz ry (rz applied first).
TOY_ASF = """# toy skeleton
:version 1.10
:name toy
:units
  mass 1.0
  length 0.5
  angle deg
:documentation
  hand-made
:root
   order TX TY TZ RX RY RZ
   axis XYZ
   position 0 0 0
   orientation 0 0 0
:bonedata
  begin
     id 1
     name up
     direction 0 1 0
     length 2
     axis 0 0 0  XYZ
    dof rx ry rz
    limits (-180.0 180.0)
           (-180.0 180.0)
           (-180.0 180.0)
  end
  begin
     id 2
     name side
     direction 1 0 0
     length 1
     axis 0 0 90 XYZ
    dof rx
    limits (-180.0 180.0)
  end
  begin
     id 3
     name tip
     direction 1 0 0
     length 1
     axis 0 0 0 XYZ
    dof rz ry
  end
:hierarchy
  begin
    root up
    up side
    side tip
  end
"""

TOY_AMC = """# toy motion
:FULLY-SPECIFIED
:DEGREES
1
root 1 2 3 0 0 0
up 0 0 0
side 0
tip 0 0
2
root 0 0 0 0 0 0
up 0 0 0
side 90
tip 0 0
3
root 0 0 0 0 0 0
up 0 0 0
side 0
tip 90 90
4
root 0 0 0 0 90 0
up 0 0 0
side 0
tip 0 0
"""

# Joints (root, up end, side end, tip end) in file units:
# 1: translation (1,2,3): up end (1,4,3), side end (2,4,3), tip end (3,4,3).
# 2: side rx=90 about its C x axis = world Y: Ry(90)(1,0,0) = (0,0,-1): side end (0,2,-1);
#    tip inherits it: (0,2,-2). (With C ignored, rx about world X would leave (1,0,0).)
# 3: tip rz=90 first, then ry=90: Rz(1,0,0) = (0,1,0), Ry leaves it: tip end (1,3,0).
#    (ry first would give (0,0,-1).)
# 4: root ry=90: Ry(90) maps x -> -z: up end (0,2,0), side end (0,2,-1), tip end (0,2,-2).
TOY_EXPECTED = np.array([
    [[1, 2, 3], [1, 4, 3], [2, 4, 3], [3, 4, 3]],
    [[0, 0, 0], [0, 2, 0], [0, 2, -1], [0, 2, -2]],
    [[0, 0, 0], [0, 2, 0], [1, 2, 0], [1, 3, 0]],
    [[0, 0, 0], [0, 2, 0], [0, 2, -1], [0, 2, -2]],
], dtype=float) * (0.0254 / 0.5)


def test_asf_amc_hand_computed(tmp_path):
    skeleton = read_asf(write(tmp_path, "toy.asf", TOY_ASF))
    assert skeleton.metres_per_unit == pytest.approx(0.0508)
    assert [b.name for b in skeleton.bones] == ["up", "side", "tip"]
    assert skeleton.bone("tip").dofs == ("rz", "ry")
    clip = read_amc(write(tmp_path, "toy_01.amc", TOY_AMC), skeleton, fps=120)
    assert clip.joint_names == ("root", "up", "side", "tip")
    assert clip.parents == (-1, 0, 1, 2)
    assert clip.fps == 120 and clip.source == "asf/amc"
    np.testing.assert_allclose(clip.positions, TOY_EXPECTED, atol=1e-12)


def test_asf_amc_radians_crlf_and_mixed_line_endings(tmp_path):
    # HDM05 files mix CRLF bone lines with LF frame numbers; angles here in radians.
    asf = TOY_ASF.replace("angle deg", "angle rad").replace("axis 0 0 90 XYZ", f"axis 0 0 {math.pi / 2!r} XYZ")
    amc = TOY_AMC.replace(":DEGREES\n", "").replace(" 90", f" {math.pi / 2!r}")
    amc = re.sub(r"(?m)^([a-z].*)\n", r"\1\r\n", amc)
    skeleton = read_asf(write(tmp_path, "toy.asf", asf, "\r\n"))
    clip = read_amc(write(tmp_path, "toy.amc", amc), skeleton, fps=30)
    np.testing.assert_allclose(clip.positions, TOY_EXPECTED, atol=1e-12)


def test_asf_rest_clip_and_unit_from_file(tmp_path):
    skeleton = read_asf(write(tmp_path, "toy.asf", TOY_ASF.replace("length 0.5", "length 0.45")))
    rest = rest_clip(skeleton)
    np.testing.assert_allclose(rest.positions[0], np.array([[0, 0, 0], [0, 2, 0], [1, 2, 0], [2, 2, 0]]) * CMU_UNIT)


AMC_ERRORS = {
    "non_numeric": (TOY_AMC.replace("tip 90 90", "tip 90 abc"), "not a finite number: 'abc'", 18),
    "count": (TOY_AMC.replace("side 90", "side 90 1"), "expected 1 values, found 2", 12),
    "unknown_bone": (TOY_AMC.replace("up 0 0 0\nside 90", "upp 0 0 0\nside 90"), "'upp'", 11),
    "frame_gap": (TOY_AMC.replace("\n3\n", "\n5\n"), "frame 5 follows frame 2", 14),
    "missing_bone": (TOY_AMC.replace("side 90\n", ""), "misses bone 'side'", 9),
}


@pytest.mark.parametrize("case", sorted(AMC_ERRORS))
def test_amc_malformed_raises_input_error_with_file_and_line(tmp_path, case):
    skeleton = read_asf(write(tmp_path, "toy.asf", TOY_ASF))
    text, message, line = AMC_ERRORS[case]
    path = write(tmp_path, f"{case}.amc", text, "\r\n")
    with pytest.raises(InputError) as info:
        read_amc(path, skeleton, fps=120)
    assert info.value.path == path and message in str(info.value), str(info.value)
    assert info.value.line == line, str(info.value)


@pytest.mark.parametrize("edit,message", [
    (lambda t: t.replace("    dof rz ry\n  end\n", "    dof rz ry\n"), "bone 'tip' has no 'end'"),
    (lambda t: t.replace("side tip", "side tipp"), "unknown bone 'tipp'"),
    (lambda t: t.replace("direction 1 0 0\n     length 1\n     axis 0 0 90",
                         "direction 1 x 0\n     length 1\n     axis 0 0 90"),
     "direction: not a number"),
    (lambda t: t.replace("angle deg", "angle grad"), "unknown angle unit"),
])
def test_asf_malformed_raises_input_error(tmp_path, edit, message):
    path = write(tmp_path, "bad.asf", edit(TOY_ASF))
    with pytest.raises(InputError, match=re.escape(message)) as info:
        read_asf(path)
    assert "bad.asf" in str(info.value)


# ------------------------------------------------------------------------ read_mocap ----

def test_read_mocap_finds_asf_and_fps(tmp_path):
    amc = write(tmp_path, "toy_01.amc", TOY_AMC)
    write(tmp_path, "toy.asf", TOY_ASF)
    with pytest.raises(InputError, match="no frame rate"):
        read_mocap(amc)
    assert read_mocap(amc, fps=100).fps == 100
    # several ASFs: the one that prefixes the AMC name
    write(tmp_path, "other.asf", TOY_ASF)
    assert find_asf(amc).name == "toy.asf"
    write(tmp_path, "toy_0.asf", TOY_ASF)  # longer prefix wins
    assert find_asf(amc).name == "toy_0.asf"
    lonely = write(tmp_path, "zzz.amc", TOY_AMC)
    with pytest.raises(InputError, match="several .asf"):
        read_mocap(lonely, fps=120)
    with pytest.raises(InputError, match="unsupported"):
        read_mocap(tmp_path / "toy.asf")


def test_manifest_fps_wins_over_header(tmp_path):
    sub = tmp_path / "train"
    sub.mkdir()
    bvh = write(sub, "chain.bvh", CHAIN_BVH)
    amc = write(sub, "toy_01.amc", TOY_AMC)
    write(sub, "toy.asf", TOY_ASF)
    write(tmp_path, "manifest.csv",
          "path,source,format,subject,frames,fps,seconds,skeleton,license,split\n"
          "train/chain.bvh,synthetic,bvh,01,4,25.0,0.16,\"chain, 3 joints\",free,train\n"
          "train/toy_01.amc,synthetic,asf/amc,01,4,120.0,0.03,toy,free,val\n")
    entries = read_manifest(tmp_path / "manifest.csv")
    assert [(e.path, e.frames, e.fps, e.split, e.subject) for e in entries] == [
        (bvh.resolve(), 4, 25.0, "train", "01"), (amc.resolve(), 4, 120.0, "val", "01")]
    assert manifest_fps(bvh) == 25.0
    assert read_mocap(bvh).fps == 25.0  # manifest over the header's 50
    assert read_mocap(bvh, fps=10).fps == 10  # argument over both
    assert read_mocap(amc).fps == 120.0


def test_read_manifest_bad_row(tmp_path):
    path = write(tmp_path, "manifest.csv", "path,source,format,subject,frames,fps,split\n"
                 "a.bvh,s,bvh,1,10,60,train\nb.bvh,s,bvh,1,ten,60,train\n")
    with pytest.raises(InputError) as info:
        read_manifest(path)
    assert info.value.line == 3 and "manifest.csv" in str(info.value)


# ------------------------------------------------------------------------- joint map ----

def test_mixamo_rig_maps_to_17_joints(tmp_path):
    text = humanoid_bvh(100.0)
    for name in ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg",
                 "RightFoot", "RightToeBase", "Spine", "LeftArm", "LeftForeArm", "LeftHand", "RightArm",
                 "RightForeArm", "RightHand", "Neck", "Head", "HeadTop_End"):
        text = re.sub(rf"\b(ROOT|JOINT) {name}\b", rf"\1 mixamorig:{name}", text)
    clip = read_bvh(write(tmp_path, "mixamo.bvh", text), units="cm")
    mapping = map_rig(clip).mapping
    assert mapping.source("left_hip").rig == "mixamorig:LeftUpLeg"
    assert mapping.source("left_shoulder").rig == "mixamorig:LeftArm"  # the humerus, not the clavicle
    assert mapping.source("head").rig == "HeadTop_End" or mapping.source("head").rig.endswith("HeadTop_End")
    p = to_skeleton17(clip)[0]
    # hand positions of the T-pose (metres)
    expected = {
        "left_hip": [0.1, 0.89, 0], "right_hip": [-0.1, 0.89, 0], "root": [0, 0.89, 0],
        "left_knee": [0.1, 0.47, 0], "left_ankle": [0.1, 0.05, 0], "right_ankle": [-0.1, 0.05, 0],
        "left_shoulder": [0.2, 1.44, 0], "right_shoulder": [-0.2, 1.44, 0], "thorax": [0, 1.44, 0],
        "spine": [0, (0.89 + 1.44) / 2, 0], "left_elbow": [0.48, 1.44, 0], "right_wrist": [-0.73, 1.44, 0],
        "neck": [0, 1.62, 0], "head": [0, 1.75, 0],
    }
    for name, xyz in expected.items():
        np.testing.assert_allclose(p[J[name]], xyz, atol=1e-6, err_msg=name)
    np.testing.assert_allclose(toes(clip)[0], [[-0.1, 0.0, 0.15], [0.1, 0.0, 0.15]], atol=1e-6)


def test_renamed_rig_maps_by_structure_and_non_humanoid_says_what_is_missing(tmp_path):
    """Names no table knows (LeftShin, RightPaw) map by structure to the same joints; a rig
    with legs but no arms is refused in one line naming what it lacks."""
    base = read_bvh(write(tmp_path, "base.bvh", humanoid_bvh(100.0)), units="cm")
    text = humanoid_bvh(100.0).replace("LeftLeg", "LeftShin").replace("RightHand", "RightPaw")
    clip = read_bvh(write(tmp_path, "odd.bvh", text), units="cm")
    np.testing.assert_allclose(to_skeleton17(clip), to_skeleton17(base), atol=1e-9)
    assert map_rig(clip).mapping.source("right_wrist").rig == "RightPaw"
    armless = re.sub(r"JOINT (Left|Right)Arm\b", r"JOINT \1Stub", text)
    start = armless.index("JOINT LeftStub")
    armless = armless[:start] + "JOINT LeftStub\n{\nOFFSET 5 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 1 0 0\n}\n}\n" + armless[_block_end(armless, start):]
    start = armless.index("JOINT RightStub")
    armless = armless[:start] + "JOINT RightStub\n{\nOFFSET -5 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET -1 0 0\n}\n}\n" + armless[_block_end(armless, start):]
    with pytest.raises(InputError) as info:
        to_skeleton17(read_bvh(write(tmp_path, "armless.bvh", _fix_motion(armless)), units="cm"))
    message = str(info.value)
    assert "armless.bvh" in message and "no pair of arm chains" in message and "\n" not in message


def _block_end(text: str, start: int) -> int:
    """Index just past the closing brace of the joint block starting at `start`."""
    depth, i = 0, text.index("{", start)
    while True:
        depth += {"{": 1, "}": -1}.get(text[i], 0)
        i += 1
        if depth == 0:
            return i


def _fix_motion(text: str) -> str:
    """Rewrite the MOTION lines of a hand-edited BVH to zeros for its new channel count."""
    head, motion = text.split("MOTION", 1)
    channels = sum(int(n) for n in re.findall(r"CHANNELS (\d+)", head))
    lines = motion.strip().splitlines()
    frames = int(lines[0].split()[1])
    return head + "MOTION\n" + "\n".join(lines[:2] + [" ".join(["0"] * channels)] * frames) + "\n"


def cmu_like_asf() -> tuple[str, dict[str, np.ndarray]]:
    """An ASF with CMU bone names and simple directions; returns it and each bone's end position
    at rest (sum of direction * length along the chain), file units."""
    bones = [  # name, parent, direction, length
        ("lhipjoint", "root", (1, -1, 0), 2 ** 0.5), ("lfemur", "lhipjoint", (0, -1, 0), 7),
        ("ltibia", "lfemur", (0, -1, 0), 7), ("lfoot", "ltibia", (0, 0, 1), 2),
        ("rhipjoint", "root", (-1, -1, 0), 2 ** 0.5), ("rfemur", "rhipjoint", (0, -1, 0), 7),
        ("rtibia", "rfemur", (0, -1, 0), 7), ("rfoot", "rtibia", (0, 0, 1), 2),
        ("lowerback", "root", (0, 1, 0), 4), ("thorax", "lowerback", (0, 1, 0), 4),
        ("upperneck", "thorax", (0, 1, 0), 2), ("head", "upperneck", (0, 1, 0), 1.5),
        ("lclavicle", "thorax", (1, 0, 0), 3), ("lhumerus", "lclavicle", (1, 0, 0), 5),
        ("lradius", "lhumerus", (1, 0, 0), 4), ("lwrist", "lradius", (1, 0, 0), 1),
        ("rclavicle", "thorax", (-1, 0, 0), 3), ("rhumerus", "rclavicle", (-1, 0, 0), 5),
        ("rradius", "rhumerus", (-1, 0, 0), 4), ("rwrist", "rradius", (-1, 0, 0), 1),
    ]
    ends: dict[str, np.ndarray] = {"root": np.array([0.0, 16.0, 0.0])}
    text = [":units", "  length 0.45", "  angle deg", ":root", "  order TX TY TZ RX RY RZ", "  axis XYZ",
            "  position 0 0 0", "  orientation 0 0 0", ":bonedata"]
    hierarchy: dict[str, list[str]] = {}
    for name, parent, direction, length in bones:
        d = np.array(direction, float) / np.linalg.norm(direction)
        ends[name] = ends[parent] + d * length
        text += ["  begin", f"    name {name}", f"    direction {d[0]} {d[1]} {d[2]}", f"    length {length}",
                 "    axis 0 0 0 XYZ", "    dof rx ry rz", "  end"]
        hierarchy.setdefault(parent, []).append(name)
    text += [":hierarchy", "  begin"] + [f"    {p} {' '.join(c)}" for p, c in hierarchy.items()] + ["  end"]
    return "\n".join(text) + "\n", ends


def test_acclaim_map_uses_bone_starts_and_ends(tmp_path):
    asf_text, ends = cmu_like_asf()
    skeleton = read_asf(write(tmp_path, "cmu.asf", asf_text))
    bone_names = [b.name for b in skeleton.bones]
    amc = ["1", "root 0 16 0 0 0 0"] + [f"{n} 0 0 0" for n in bone_names]
    clip = read_amc(write(tmp_path, "cmu_01.amc", "\n".join(amc) + "\n"), skeleton, fps=120)
    mapping = map_rig(clip).mapping
    # Acclaim joints sit at bone ends: the hip is the end of lhipjoint, the knee of lfemur
    assert (mapping.source("left_hip").rig, mapping.source("left_knee").rig) == ("lhipjoint", "lfemur")
    p = to_skeleton17(clip)[0] / CMU_UNIT
    start = lambda bone: ends[skeleton.bone(bone).parent]
    checks = {
        "left_hip": start("lfemur"), "left_knee": start("ltibia"), "left_ankle": start("lfoot"),
        "right_hip": start("rfemur"), "left_shoulder": start("lhumerus"), "left_elbow": start("lradius"),
        "left_wrist": start("lwrist"), "right_wrist": start("rwrist"), "neck": start("head"),
        "head": ends["head"], "root": (start("lfemur") + start("rfemur")) / 2,
    }
    for name, xyz in checks.items():
        np.testing.assert_allclose(p[J[name]], xyz, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(toes(clip)[0, 1] / CMU_UNIT, ends["lfoot"], atol=1e-9)


def test_head_top_from_eyes_hand_case():
    base = np.zeros((1, 3))
    # eyes at (+-1, 1, 1): lateral +X, eye midpoint (0,1,1), 45 deg forward of vertical, |e| = sqrt 2
    top = head_top_from_eyes(base, np.array([[1.0, 1, 1]]), np.array([[-1.0, 1, 1]]), 45.0)
    np.testing.assert_allclose(top, [[0, 2 ** 0.5, 0]], atol=1e-12)
    # nodding the whole head by 30 deg about X nods the estimate with it
    r = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    top2 = head_top_from_eyes(base, np.array([[1.0, 1, 1]]) @ r.T, np.array([[-1.0, 1, 1]]) @ r.T, 45.0)
    np.testing.assert_allclose(top2, top @ r.T, atol=1e-12)


# ------------------------------------------------------------------------- real data ----

def anatomy_checks(clip: RawClip) -> dict[str, float]:
    """Plausibility of a clip mapped to 17 joints: stature (m), widths (m), and the fraction of
    frames where left/right agree with the direction the toes (planted feet) and bent knees
    point, in frames where the body is upright; a mirrored rig scores near 0."""
    p = to_skeleton17(clip)
    t = toes(clip)
    up = np.array([0.0, 1.0, 0.0])
    forward = np.cross(p[:, J["left_hip"]] - p[:, J["right_hip"]], up)  # left=+X, up=+Y -> +Z
    forward /= np.linalg.norm(forward, axis=-1, keepdims=True)
    torso = p[:, J["thorax"]] - p[:, J["root"]]
    upright = torso[:, 1] > 0.85 * np.linalg.norm(torso, axis=-1)
    toe_ok, knee_ok = [], []
    for side, (hip, knee, ankle) in enumerate((("right_hip", "right_knee", "right_ankle"),
                                                ("left_hip", "left_knee", "left_ankle"))):
        a = p[:, J[ankle]]
        planted = upright & (a[:, 1] < a[:, 1].min() + 0.05)
        if planted.any():
            toe_ok.append(np.mean(((t[:, side] - a) * forward).sum(-1)[planted] > 0))
        # a bent leg under an upright body (not kneeling) has its knee ahead of the hip-ankle line
        bend = ((p[:, J[knee]] - 0.5 * (p[:, J[hip]] + a)) * forward).sum(-1)
        standing = upright & (p[:, J[hip], 1] > p[:, J[knee], 1]) & (p[:, J[knee], 1] > a[:, 1] + 0.2)
        bent = standing & (np.abs(bend) > 0.03)
        if bent.any():
            knee_ok.append(np.mean(bend[bent] > 0))
    lengths = S.bone_lengths_from_positions(p)
    first_head = p[0, J["head"], 1] - p[0, [J["right_ankle"], J["left_ankle"]], 1].max()
    return {
        "stature": S.stature(lengths),
        "hip_width": float(np.median(np.linalg.norm(p[:, J["left_hip"]] - p[:, J["right_hip"]], axis=-1))),
        "shoulder_width": float(np.median(np.linalg.norm(
            p[:, J["left_shoulder"]] - p[:, J["right_shoulder"]], axis=-1))),
        "toes_forward": float(min(toe_ok)) if toe_ok else math.nan,  # nan: never stands upright
        "knees_forward": float(min(knee_ok)) if knee_ok else math.nan,
        "first_frame_head_above_feet": float(first_head),
        "first_frame_upright": bool(upright[0]),
        # the tallest moments (95th percentile of head above the lower ankle) show a standing body
        "standing_head_above_foot": float(np.percentile(
            p[:, J["head"], 1] - p[:, [J["right_ankle"], J["left_ankle"]], 1].min(axis=1), 95)),
    }


def assert_plausible(clip: RawClip, first_frame: bool = True, always_stands: bool = True) -> dict[str, float]:
    """Assert `anatomy_checks` are human. The first-frame head check only when `first_frame`
    (clips that start lying down have their head at the floor); the toe and knee checks may find
    no standing frame unless `always_stands`."""
    a = anatomy_checks(clip)
    where = f"{clip.path.name}: {a}"
    assert 1.4 < a["stature"] < 2.1, where
    assert 0.1 < a["hip_width"] < 0.3, where
    assert 0.2 < a["shoulder_width"] < 0.55, where
    # a left/right swap would make these near 0
    assert a["toes_forward"] > 0.75 or (not always_stands and math.isnan(a["toes_forward"])), where
    assert a["knees_forward"] > 0.75 or (not always_stands and math.isnan(a["knees_forward"])), where
    assert a["standing_head_above_foot"] > 1.0, where
    if first_frame:
        assert a["first_frame_head_above_feet"] > 0.5, where
    return a


@pytest.fixture(scope="module")
def manifest(shared_dir):
    return read_manifest(shared_dir / "data" / "mocap" / "manifest.csv")


def independent_frame_count(path: Path) -> int:
    """Frames by a plain text scan, independent of the readers: BVH 'Frames:', AMC frame lines."""
    text = path.read_bytes().decode("latin-1")
    if path.suffix.lower() == ".bvh":
        return int(re.search(r"Frames:\s*(\d+)", text).group(1))
    return len(re.findall(r"(?m)^\s*\d+\s*$", text))


def test_shared_manifest_frame_counts(manifest):
    assert len(manifest) > 300
    for e in manifest:
        assert e.path.is_file(), e.path
        assert independent_frame_count(e.path) == e.frames, e.path


def test_shared_first_clip_of_each_source(manifest):
    seen = set()
    for e in manifest:
        if e.source in seen:
            continue
        seen.add(e.source)
        clip = read_mocap(e.path)
        assert clip.num_frames == e.frames and clip.fps == e.fps, e.path
        assert clip.positions.shape == (e.frames, len(clip.joint_names), 3)
        assert np.isfinite(clip.positions).all()
        assert to_skeleton17(clip).shape == (e.frames, 17, 3)
        assert_plausible(clip)
    assert seen == {"cmu_asfamc", "hdm05_cut_amc", "cmu_bvh_fbxconv", "cmu_bvh_iclone_retargeted",
                    "cmu_bvh_daz_gpmat"}


def test_shared_every_asf_subject_has_plausible_stature(shared_dir):
    asfs = sorted((shared_dir / "data" / "mocap").rglob("*.asf"))
    assert len(asfs) == 13
    for path in asfs:
        skeleton = read_asf(path)
        assert skeleton.metres_per_unit == pytest.approx(CMU_UNIT), path  # from the file's units
        p = to_skeleton17(rest_clip(skeleton))
        stature = S.stature(S.bone_lengths_from_positions(p))
        assert 1.5 < stature < 2.0, (path, stature)


def test_shared_bvh_matches_bvhio(shared_dir):
    pytest.importorskip("bvhio")
    mocap = shared_dir / "data" / "mocap"
    compare_with_bvhio(mocap / "train/cmu_bvh_fbxconv/07/07_01.bvh", frames=[0, 150, 316])
    compare_with_bvhio(mocap / "train/cmu_bvh_daz_gpmat/10/10_03.bvh", frames=[0, 362])


def test_shared_fbxconv_matches_same_subject_asf(shared_dir):
    """cmu_bvh_fbxconv keeps each subject's ASF limb lengths; its torso lacks the ASF "thorax"
    bone (clavicles hang off the upperback end), so root-to-thorax is shorter by that bone."""
    mocap = shared_dir / "data" / "mocap"
    for subject, bvh, split in (("07", "07_01.bvh", "train"), ("09", "09_11.bvh", "val")):
        skeleton = read_asf(mocap / split / "cmu_asfamc" / subject / f"{subject}.asf")
        asf_bones = S.bone_lengths_from_positions(to_skeleton17(rest_clip(skeleton)))
        bvh_clip = read_bvh(mocap / split / "cmu_bvh_fbxconv" / subject / bvh)
        bvh_bones = S.bone_lengths_from_positions(to_skeleton17(bvh_clip))
        limbs = [S.BONE_NAMES.index(n)
                 for n in ("hip", "upper_leg", "lower_leg", "neck", "head", "upper_arm", "forearm")]
        np.testing.assert_allclose(bvh_bones[limbs], asf_bones[limbs], atol=0.01)
        torso_gap = 2 * (asf_bones[S.BONE_NAMES.index("spine")] - bvh_bones[S.BONE_NAMES.index("spine")])
        assert torso_gap == pytest.approx(skeleton.bone("thorax").length * CMU_UNIT, abs=0.02)
