"""The general rig mapper (model/mocap/rig_mapper.py) on the conventions met in the wild.

Ground truth is independent of the mapper: synthetic rigs (model/synthetic_rigs.py, checked
against bvhio as an independent BVH parser) are written
from one canonical body whose joint positions come from scipy rotations, so the 17 project
joints are known exactly; real shared clips are compared with themselves after transforms that
must not change the anatomy (renaming, namespaces, units, Z-up, decoys, CRLF). Geometry must
match to 1e-6 m; a joint the rig lacks must be estimated within 2 cm on average (except a head
on a rig with no head at all, which is measured and bounded at 3 cm: nothing on such a rig says
how the head nods).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from model import skeleton as S
from model.errors import InputError
from model.mocap import NotHumanoid, map_rig, read_bvh, read_joint_map, read_mocap
from model.mocap.rig_mapper import JointMap, name_tokens, side_of
from model.synthetic_rigs import CONVENTIONS, Mid, Off, canonical_motion, truth, truth17, write_rig

J = S.JOINT_INDEX
MOTION = canonical_motion(20, seed=3)
TRUTH = truth17(MOTION)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode())
    return path


def _check(mapped, truth17_m: np.ndarray, scale: float = 1.0, head_tolerance: float = 0.02) -> None:
    """Mapped joints equal the truth to 1e-6 m; estimated ones within 2 cm on average."""
    est = set(mapped.mapping.estimated)
    got = mapped.positions * mapped.mapping.scale / scale
    for j, name in enumerate(S.JOINT_NAMES):
        err = np.linalg.norm(got[:, j] - truth17_m[:, j], axis=-1)
        if name in est:
            limit = head_tolerance if name == "head" else 0.02
            assert err.mean() < limit, (mapped.path.name, name, err.mean())
        else:
            assert err.max() < 1e-6, (mapped.path.name, name, err.max())


# ----------------------------------------------------------------------------- names ----

@pytest.mark.parametrize("name,side", [
    ("LeftUpLeg", "L"), ("mixamorig7:RightArm", "R"), ("UpperLeg_L", "L"), ("thigh.L", "L"), ("thigh_r", "R"),
    ("L_Hip", "L"), ("lShldr", "L"), ("rButtock", "R"), ("lhip", "L"), ("lclavicle", "L"),
    ("Character1_LeftUpLeg", "L"), ("CC_Base_R_Thigh", "R"), ("lowerback", None), ("LHipJoint", "L"),
    ("Spine", None), ("Head", None), ("leftEye", "L"), ("eye.R", "R"),
])
def test_side_markers(name, side):
    assert side_of(name) == side


def test_name_tokens_drop_namespaces_and_split_camel_case():
    assert name_tokens("mixamorig7:LeftForeArm") == ["left", "fore", "arm"]
    assert name_tokens("Character1_LeftUpLeg") == ["character", "left", "up", "leg"]
    assert name_tokens("spine.004") == ["spine"]


# ------------------------------------------------------------------------ conventions ----

@pytest.mark.parametrize("name", sorted(CONVENTIONS))
def test_every_convention_maps_onto_the_true_joints(tmp_path, name):
    conv = CONVENTIONS[name]
    clip = read_bvh(_write(tmp_path, f"{name}.bvh", write_rig(conv, MOTION)))
    mapped = map_rig(clip)
    m = mapped.mapping
    _check(mapped, TRUTH, conv.scale, head_tolerance=0.03 if not conv.has_skull else 0.02)
    assert m.up_axis == ("+Z" if conv.z_up else "+Y")
    assert m.metres_per_unit == pytest.approx(conv.unit)
    assert m.sides == "geometry"
    assert mapped.fps == pytest.approx(conv.fps, rel=1e-4)
    expected_estimates = set()
    if not conv.has_head_top:
        expected_estimates.add("head")
    if not conv.has_skull:
        expected_estimates.add("neck")
    assert set(m.estimated) == expected_estimates
    t = truth(MOTION)
    np.testing.assert_allclose(mapped.toes * m.scale / conv.scale, np.stack([t["right_toe"], t["left_toe"]], 1), atol=1e-6)


def test_cmu_leftshoulder_is_the_humerus_and_mixamo_leftshoulder_the_clavicle(tmp_path):
    cmu = map_rig(read_bvh(_write(tmp_path, "cmu.bvh", write_rig(CONVENTIONS["cmu_bvh"], MOTION)))).mapping
    mix = map_rig(read_bvh(_write(tmp_path, "mb.bvh", write_rig(CONVENTIONS["motionbuilder_inches"], MOTION)))).mapping
    assert cmu.source("left_shoulder").rig == "LeftShoulder" and cmu.source("left_elbow").rig == "LeftElbow"
    assert mix.source("left_shoulder").rig == "LeftArm"  # Mixamo's LeftShoulder is the clavicle
    assert cmu.source("left_hip").rig == "LeftHip"


def test_a_2x_character_reads_as_a_scaled_human_not_a_3_5_m_person(tmp_path):
    conv = CONVENTIONS["mixamo7_x2"]
    mapped = map_rig(read_bvh(_write(tmp_path, "big.bvh", write_rig(conv, MOTION))))
    true_stature = S.stature(S.bone_lengths_from_positions(TRUTH))
    m = mapped.mapping
    assert m.unit == "cm"  # not mm: 3.5 m is nearer 1.7 m than 0.35 m is
    assert m.stature_m == pytest.approx(2 * true_stature, rel=1e-6)  # reported honestly
    assert m.scale == pytest.approx(2 * true_stature / 1.7, rel=1e-6)
    assert S.stature(S.bone_lengths_from_positions(mapped.positions)) == pytest.approx(1.7, rel=1e-6)
    assert any("scaled" in n for n in m.notes)
    # the same human at 1x is not rescaled
    normal = map_rig(read_bvh(_write(tmp_path, "n.bvh", write_rig(conv, MOTION, scale=1.0)))).mapping
    assert normal.scale == 1.0 and normal.stature_m == pytest.approx(true_stature, rel=1e-6)


# ------------------------------------------------------------------ transformations ----

ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


@st.composite
def transformed(draw):
    """A convention with random renames, namespaces, sibling order, unit, up axis, channel
    order, decoys and face bones."""
    name = draw(st.sampled_from(sorted(CONVENTIONS)))
    conv = CONVENTIONS[name]
    rows = list(conv.rows)
    rename = draw(st.sampled_from(["none", "namespace", "opaque"]))
    names = [r[0] for r in rows if r[0]]
    if rename == "namespace":
        new = {n: f"ns{draw(st.integers(0, 99))}:{n}" for n in names}
    elif rename == "opaque":  # names that say nothing: structure alone must do
        new = {n: f"bone{i:03d}" for i, n in enumerate(draw(st.permutations(names)))}
    else:
        new = {n: n for n in names}
    rows = [(new.get(a, a) if a else a, new.get(b, b) if b else b, anchor) for a, b, anchor in rows]
    # Decoys: long leaves on any joint of the anatomy. Not on the convention's own decoys, face
    # bones or fingers (the rows anchored by `Off`): a leaf hung on a decoy turns it into a
    # two-bone side chain, which the mapper does not claim to tell from a limb (a HumanIK
    # "Pelvis" decoy on the head, given a leaf, took the neck's place).
    joints = [r[0] for r in rows if r[0] and not isinstance(r[2], Off)]
    for k in range(draw(st.integers(0, 3))):
        parent = draw(st.sampled_from(joints))
        anchor = next(r[2] for r in rows if r[0] == parent)
        base = anchor if isinstance(anchor, str) else anchor.a if isinstance(anchor, Mid) else anchor.base if isinstance(anchor, Off) else None
        if base is None:
            continue
        direction = np.array(draw(st.tuples(*[st.floats(-1, 1)] * 3)))
        if np.linalg.norm(direction) < 0.3:
            continue
        offset = direction / np.linalg.norm(direction) * draw(st.floats(0.6, 1.5))
        rows += [(f"decoy{k}", parent, Off(base, *offset)), ("", f"decoy{k}", Off(base, *offset))]
    head = next((r[0] for r in rows if r[2] == "skull" and r[0]), None)
    if head is not None and draw(st.booleans()):
        for k in range(draw(st.integers(3, 12))):  # face bones in front of the face
            rows.append((f"face{k}", head, Off("skull", 0.01 * (k % 5 - 2), 0.01 * (k % 4), 0.09)))
    # A 2x character in inches is 1.37 m in cm: geometry cannot tell (rig_mapper docstring, step 7)
    units = [0.001, 0.01, 0.0254, 1.0] if conv.scale == 1.0 else [0.001, 0.01, 1.0]
    tail = rows[1:]
    order = draw(st.permutations(range(len(tail))))  # sibling order (and row order) shuffled
    rows = [rows[0]] + [tail[i] for i in order]
    changes = dict(rows=tuple(rows), order=draw(st.sampled_from(ORDERS)),
                   unit=draw(st.sampled_from(units)), z_up=draw(st.booleans()),
                   newline=draw(st.sampled_from(["\n", "\r\n"])))
    return conv, changes


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=transformed())
def test_property_transforms_do_not_change_the_mapped_joints(tmp_path, case):
    conv, changes = case
    text = write_rig(conv, MOTION, **changes)
    mapped = map_rig(read_bvh(_write(tmp_path, "t.bvh", text)))
    _check(mapped, TRUTH, conv.scale, head_tolerance=0.03 if not conv.has_skull else 0.02)
    assert mapped.mapping.up_axis == ("+Z" if changes["z_up"] else "+Y")
    assert mapped.mapping.metres_per_unit == pytest.approx(changes["unit"])


def test_a_decoy_on_each_side_is_told_from_the_limbs(tmp_path):
    """A case the property test above once drew: on the Unreal rig with eight face bones, one
    long decoy hung on the left forearm's twist bone and one on the right calf's. Each outweighs
    the real limb in its chain, so no two chains agreed and no leg length was known yet to tell
    decoys by (the rig was refused as "no pair of leg chains"); taking the longest leaves for
    decoys first finds the limbs."""
    conv = CONVENTIONS["unreal"]
    rows = list(conv.rows)
    for k, (parent, base) in enumerate((("lowerarm_twist_01_l", "l_elbow"), ("calf_twist_01_r", "r_knee"))):
        rows += [(f"decoy{k}", parent, Off(base, 0.0, 0.0, 1.0)), ("", f"decoy{k}", Off(base, 0.0, 0.0, 1.0))]
    rows += [(f"face{k}", "head", Off("skull", 0.01 * (k % 5 - 2), 0.01 * (k % 4), 0.09)) for k in range(8)]
    mapped = map_rig(read_bvh(_write(tmp_path, "decoys.bvh", write_rig(conv, MOTION, rows=tuple(rows)))))
    _check(mapped, TRUTH, conv.scale)
    assert {mapped.mapping.source(j).rig for j in ("right_knee", "left_elbow")} == {"calf_r", "lowerarm_l"}


def test_dropping_the_head_end_site_estimates_the_head_within_2_cm(tmp_path):
    conv = CONVENTIONS["cmu_bvh"]
    rows = tuple(r for r in conv.rows if r[2] != "head_top")
    mapped = map_rig(read_bvh(_write(tmp_path, "nohead.bvh", write_rig(conv, MOTION, rows=rows))))
    assert mapped.mapping.estimated == ("head",)
    _check(mapped, TRUTH)
    assert any("head" in n for n in mapped.mapping.notes)


def test_a_zero_length_head_end_site_is_no_head_top(tmp_path):
    conv = CONVENTIONS["xsens_mvn"]
    rows = tuple(("", r[1], "skull") if r[2] == "head_top" else r for r in conv.rows)
    mapped = map_rig(read_bvh(_write(tmp_path, "zero.bvh", write_rig(conv, MOTION, rows=rows))))
    assert mapped.mapping.estimated == ("head",) and mapped.mapping.source("neck").rig == "Head"
    _check(mapped, TRUTH)


def test_a_mirrored_file_is_mapped_by_geometry_and_says_so(tmp_path):
    """Swap every Left/Right in the names: the toes still point forward, so geometry decides."""
    text = write_rig(CONVENTIONS["motionbuilder_inches"], MOTION)
    swapped = re.sub(r"Left|Right", lambda m: "Right" if m.group() == "Left" else "Left", text)
    mapped = map_rig(read_bvh(_write(tmp_path, "mirror.bvh", swapped)))
    _check(mapped, TRUTH)
    assert mapped.mapping.source("left_hip").rig == "RightUpLeg"
    assert any("disagree" in n for n in mapped.mapping.notes)


# --------------------------------------------------------------------- non-humanoids ----

def _chain_bvh(names: list[str], step=(0.0, 30.0, 0.0)) -> str:
    text = "HIERARCHY\n"
    for depth, name in enumerate(names):
        pad = "  " * depth
        text += f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}\n{pad}{{\n{pad}  OFFSET {' '.join(map(str, step))}\n"
        text += f"{pad}  CHANNELS {6 if depth == 0 else 3} " + ("Xposition Yposition Zposition " if depth == 0 else "")
        text += "Zrotation Xrotation Yrotation\n"
    text += "  " * len(names) + "End Site\n" + "  " * len(names) + "{\n" + "  " * len(names) + "  OFFSET 0 10 0\n"
    text += "  " * len(names) + "}\n"
    for depth in reversed(range(len(names))):
        text += "  " * depth + "}\n"
    channels = 6 + 3 * (len(names) - 1)
    return text + "MOTION\nFrames: 2\nFrame Time: 0.04\n" + ("0 " * channels + "\n") * 2


def test_a_robot_arm_is_not_a_humanoid_in_one_line(tmp_path):
    clip = read_bvh(_write(tmp_path, "robot.bvh", _chain_bvh(["Base", "Link1", "Link2", "Link3", "Gripper"])))
    with pytest.raises(NotHumanoid) as info:
        map_rig(clip)
    message = str(info.value)
    assert "robot.bvh" in message and "no pair of leg chains" in message and "\n" not in message


def _lopsided_rows():
    """Mixamo rows whose right elbow sits 4 cm from the shoulder: the arms are no mirror pair."""
    rows = []
    for name, parent, anchor in CONVENTIONS["motionbuilder_inches"].rows:
        if name == "RightForeArm":
            anchor = Off("r_shoulder", -0.04, 0.0, 0.0)
        rows.append((name, parent, anchor))
    return tuple(rows)


def test_a_joint_map_alone_maps_a_rig_the_structure_cannot(tmp_path):
    conv = CONVENTIONS["motionbuilder_inches"]
    path = _write(tmp_path, "lopsided.bvh", write_rig(conv, MOTION, rows=_lopsided_rows()))
    with pytest.raises(NotHumanoid, match="no pair of arm chains"):
        map_rig(read_bvh(path))
    names = {"left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot", "right_hip": "RightUpLeg",
             "right_knee": "RightLeg", "right_ankle": "RightFoot", "left_shoulder": "LeftArm",
             "left_elbow": "LeftForeArm", "left_wrist": "LeftHand", "right_shoulder": "RightArm",
             "right_elbow": "RightForeArm", "right_wrist": "RightHand", "neck": "Head", "head": "HeadTop_End",
             "left_toe": "LeftToeBase", "right_toe": "RightToeBase"}
    toml = _write(tmp_path, "map.toml", "[joints]\n" + "".join(f'{k} = "{v}"\n' for k, v in names.items()))
    mapped = map_rig(read_bvh(path), read_joint_map(toml))
    assert all(mapped.mapping.source(k).how == "map" for k in names if k in J)
    for name in ("left_wrist", "left_elbow", "head", "right_hip"):  # the right hand is where the file puts it
        np.testing.assert_allclose(mapped.positions[:, J[name]], TRUTH[:, J[name]], atol=1e-6)


def test_a_joint_map_overrides_one_joint_and_sets_the_unit(tmp_path):
    conv = CONVENTIONS["unreal"]
    path = _write(tmp_path, "ue.bvh", write_rig(conv, MOTION))
    jm = _write(tmp_path, "fix.json", '{"joints": {"left_wrist": "lowerarm_twist_01_l"}, "units": "cm"}')
    mapped = map_rig(read_bvh(path), read_joint_map(jm))
    assert mapped.mapping.source("left_wrist").rig == "lowerarm_twist_01_l"
    assert mapped.mapping.source("left_wrist").how == "map" and not mapped.mapping.unit_inferred
    mid = 0.5 * (truth(MOTION)["left_elbow"] + truth(MOTION)["left_wrist"])
    np.testing.assert_allclose(mapped.positions[:, J["left_wrist"]], mid, atol=1e-6)
    np.testing.assert_allclose(mapped.positions[:, J["right_wrist"]], TRUTH[:, J["right_wrist"]], atol=1e-6)


@pytest.mark.parametrize("name,text,expected", [
    ("bad.toml", "left_knee = ", "not valid TOML"),
    ("bad.json", "{", "not valid JSON"),
    ("unknown.toml", 'left_paw = "X"', "unknown project joints left_paw"),
    ("number.toml", "left_knee = 3", "must be rig joint names"),
    ("units.toml", 'units = "furlong"', "units 'furlong' unknown"),
])
def test_bad_joint_maps_are_one_line_naming_the_file(tmp_path, name, text, expected):
    path = _write(tmp_path, name, text)
    with pytest.raises(InputError) as info:
        read_joint_map(path)
    assert expected in str(info.value) and name in str(info.value) and "\n" not in str(info.value)


def test_a_joint_map_naming_an_absent_joint_is_refused(tmp_path):
    path = _write(tmp_path, "mb.bvh", write_rig(CONVENTIONS["motionbuilder_inches"], MOTION))
    with pytest.raises(InputError, match="'LeftShin'.*no joint"):
        map_rig(read_bvh(path), JointMap({"left_knee": "LeftShin"}))


# ------------------------------------------------------------------------ real clips ----

def _real(shared_dir: Path, rel: str) -> Path:
    return shared_dir / "data" / "mocap" / rel


def _z_up_wrap(text: str) -> str:
    """The same clip in a Z-up world: a new static root turned +90 degrees about X holds it."""
    head, motion = text.split("MOTION", 1)
    body = head.split("HIERARCHY", 1)[1].replace("ROOT ", "JOINT ", 1)
    lines = re.split(r"\r\n|\n", motion.strip())
    rows = [f"90 0 0 {line}" for line in lines[2:] if line.strip()]
    return ("HIERARCHY\nROOT World\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xrotation Yrotation Zrotation\n" + body
            + "}\nMOTION\n" + lines[0] + "\n" + lines[1] + "\n" + "\n".join(rows) + "\n")


def _rescale(text: str, factor: float) -> str:
    """Every OFFSET and every position channel times `factor` (file units change)."""
    head, motion = text.split("MOTION", 1)
    head2 = re.sub(r"OFFSET\s+(\S+)\s+(\S+)\s+(\S+)",
                   lambda m: "OFFSET " + " ".join(f"{float(v) * factor:.9g}" for v in m.groups()), head)
    columns = []
    for chans in re.findall(r"CHANNELS\s+\d+\s+([^\n\r]+)", head):
        columns += ["position" in c.lower() for c in chans.split()]
    lines = re.split(r"\r\n|\n", motion.strip())
    mask = np.array(columns)
    rows = []
    for line in lines[2:]:
        if line.strip():
            v = np.array(line.split(), float)
            v[mask] *= factor
            rows.append(" ".join(f"{x:.9g}" for x in v))
    return head2 + "MOTION\n" + lines[0] + "\n" + lines[1] + "\n" + "\n".join(rows) + "\n"


def _decoys(text: str) -> str:
    """Two HumanIK-style decoy leaves named like body joints, 0.8 m away, as the root's last
    children (so their channels are the last columns)."""
    block = ("  JOINT Neck_decoy\n  {\n    OFFSET 0 0 -60\n    CHANNELS 3 Zrotation Yrotation Xrotation\n"
             "    End Site\n    {\n      OFFSET 0 0 0\n    }\n  }\n")
    head, motion = text.split("MOTION", 1)
    i = head.rindex("}")
    head = head[:i] + block + block.replace("Neck_decoy", "L_Femur").replace("0 0 -60", "50 -40 0") + head[i:]
    lines = re.split(r"\r\n|\n", motion.strip())
    rows = [line + " 0 0 0 0 0 0" for line in lines[2:] if line.strip()]
    return head + "MOTION\n" + lines[0] + "\n" + lines[1] + "\n" + "\n".join(rows) + "\n"


@pytest.mark.shared
@pytest.mark.parametrize("rel", ["train/cmu_bvh_fbxconv/07/07_01.bvh", "train/cmu_bvh_daz_gpmat/10/10_03.bvh"])
def test_real_clips_survive_renames_units_z_up_decoys_and_crlf(shared_dir, tmp_path, rel):
    path = _real(shared_dir, rel)
    text = path.read_bytes().decode("latin-1")
    frames = slice(0, 90)
    original = map_rig(read_bvh(path))
    names = re.findall(r"(?:ROOT|JOINT)\s+(\S+)", text)
    renamed = text
    for n in sorted(names, key=len, reverse=True):
        renamed = re.sub(rf"((?:ROOT|JOINT)\s+){re.escape(n)}\b", rf"\1mixamorig7:{n}", renamed)
    variants = {
        "namespace": renamed,
        "mm": _rescale(text, 10.0 if "daz" in rel else 56.444),  # cm -> mm, CMU unit -> mm
        "metres": _rescale(text, 0.01 if "daz" in rel else 0.056444),
        "inches": _rescale(text, 1 / 2.54 if "daz" in rel else 0.056444 / 0.0254),
        "z_up": _z_up_wrap(text),
        "decoys": _decoys(text),
        "crlf": re.sub(r"Frame Time:\s*0\.", "Frame Time: .", text.replace("\r\n", "\n").replace("\n", "\r\n")),
    }
    for label, variant in variants.items():
        mapped = map_rig(read_bvh(_write(tmp_path, f"{label}.bvh", variant)))
        err = np.abs(mapped.positions[frames] - original.positions[frames]).max()
        tol = 1e-6 if label in ("namespace", "z_up", "decoys", "crlf") else 2e-5  # 9 digits written
        assert err < tol, (label, err)
        assert mapped.mapping.stature_m == pytest.approx(original.mapping.stature_m, rel=1e-5), label
        assert mapped.mapping.up_axis == ("+Z" if label == "z_up" else "+Y"), label


@pytest.mark.shared
def test_real_cmu_head_end_site_dropped_is_estimated(shared_dir, tmp_path):
    """CMU subjects' head bones lean 10-20 degrees off their neck axis, which the estimate cannot
    know: measured mean errors 0.7-3.7 cm over the five fbxconv clips; bounded here at 4 cm."""
    for rel in ("train/cmu_bvh_fbxconv/07/07_01.bvh", "val/cmu_bvh_fbxconv/09/09_11.bvh"):
        path = _real(shared_dir, rel)
        text = path.read_text()
        start = text.index("End Site", text.index("JOINT Head"))
        cut = text[:start] + text[text.index("}", start) + 1:]
        a = map_rig(read_bvh(path))
        b = map_rig(read_bvh(_write(tmp_path, "cut.bvh", cut)))
        assert b.mapping.estimated == ("head",)
        err = np.linalg.norm(a.positions[:, J["head"]] - b.positions[:, J["head"]], axis=-1)
        assert err.mean() < 0.04, (rel, err.mean())
        others = [j for j in range(17) if j != J["head"]]
        assert np.abs(a.positions[:, others] - b.positions[:, others]).max() < 1e-9


@pytest.mark.shared
def test_read_mocap_amc_maps_with_the_acclaim_structure(shared_dir):
    clip = read_mocap(_real(shared_dir, "train/cmu_asfamc/07/07_05.amc"))
    m = map_rig(clip).mapping
    assert [m.source(k).rig for k in ("left_hip", "left_knee", "left_ankle", "left_shoulder", "neck", "head")] == \
        ["lhipjoint", "lfemur", "ltibia", "lclavicle", "upperneck", "head"]
    assert m.unit == "cmu" and not m.unit_inferred  # declared by the ASF


@pytest.mark.shared
@pytest.mark.parametrize("rel", ["val/cmu_bvh_fbxconv/09/09_11.bvh", "val/hdm05_amc/tr/HDM_tr_depositFloorR_027_120.amc"])
def test_real_motion_in_every_convention_maps_back_exactly(shared_dir, tmp_path, rel):
    """bench/eval_rig_conventions.py's conversion: a real clip rebuilt on its own bones plays in
    all 13 conventions, and each maps back onto the same 17 joints (estimates within 4 cm on
    real head motion; SMPL and no-head rigs measured 3.4 and 3.8 cm on CMU 09_11). HDM05's wide
    shoulders make clavicles 0.83 of the humerus: proportions, not a length ratio, tell them."""
    from model.synthetic_rigs import motion_from_positions

    clip = read_mocap(_real(shared_dir, rel))
    positions = map_rig(clip).positions[:120]
    motion = motion_from_positions(positions, clip.fps)
    truth_real = truth17(motion)
    # the rebuilt body plays the clip, up to its median bone lengths and the least-squares root
    # and thorax rotations (HDM05's moving clavicles: up to 8 cm at the wrists)
    residual = np.linalg.norm(truth_real - positions, axis=-1)
    assert residual.mean() < 0.02
    for name, conv in CONVENTIONS.items():
        mapped = map_rig(read_bvh(_write(tmp_path, f"{name}.bvh", write_rig(conv, motion, fps=clip.fps))))
        _check(mapped, truth_real, conv.scale, head_tolerance=0.04)


def test_names_tell_long_arms_from_legs(tmp_path):
    """Arms 1.8x a human's are longer than the legs: the structure alone would take them for the
    legs, the names (ForeArm, Hand against UpLeg, Leg) do not."""
    rows = []
    for name, parent, anchor in CONVENTIONS["motionbuilder_inches"].rows:
        for side, sx in (("Left", 1), ("Right", -1)):
            base = f"{side[0].lower()}_shoulder"
            if name == f"{side}ForeArm":
                anchor = Off(base, sx * 0.50, 0, 0)
            elif name == f"{side}Hand":
                anchor = Off(base, sx * 0.95, 0, 0)
            elif parent == f"{side}Hand" and not name:
                anchor = Off(base, sx * 1.05, 0, 0)
        rows.append((name, parent, anchor))
    mapping = map_rig(read_bvh(_write(tmp_path, "ape.bvh", write_rig(CONVENTIONS["motionbuilder_inches"], MOTION,
                                                                         rows=tuple(rows))))).mapping
    assert [mapping.source(k).rig for k in ("left_hip", "left_knee", "left_ankle", "left_elbow", "right_wrist")] == \
        ["LeftUpLeg", "LeftLeg", "LeftFoot", "LeftForeArm", "RightHand"]


@pytest.mark.parametrize("names,kind", [
    (["LeftUpLeg", "LeftLeg", "LeftFoot"], "leg"), (["lfemur", "ltibia", "lfoot"], "leg"),
    (["thigh.L", "shin.L"], "leg"), (["UpperLeg_L", "LowerLeg_L"], "leg"), (["L_Hip", "L_Knee"], "leg"),
    (["LeftShoulder", "LeftArm", "LeftForeArm"], "arm"), (["lShldr", "lForeArm", "lHand"], "arm"),
    (["clavicle_l", "upperarm_l", "lowerarm_l"], "arm"), (["bone001", "bone002"], None),
])
def test_limb_kind_by_token_synonyms(names, kind):
    from model.mocap.rig_mapper import limb_kind

    assert limb_kind(names) == kind


@pytest.mark.parametrize("name", ["xsens_mvn", "makehuman_daz", "smpl"])
def test_synthetic_rigs_read_the_same_in_bvhio(tmp_path, name):
    """The generator's files are plain BVH: bvhio, an independent parser, puts every joint where
    the generator's own kinematics says (root-relative: bvhio lets position channels replace the
    root OFFSET, see model/mocap/bvh.py)."""
    bvhio = pytest.importorskip("bvhio")
    from model.synthetic_rigs import CANON_NAMES

    conv = CONVENTIONS[name]
    path = _write(tmp_path, f"{name}.bvh", write_rig(conv, MOTION))
    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    canon = {r[0]: r[2] for r in conv.rows if r[0] and isinstance(r[2], str)}
    frames = [0, 7, 19]
    for t in frames:
        root.loadPose(t)
        base = np.array(list(joints[conv.rows[0][0]].PositionWorld)) * conv.unit
        for joint, anchor in canon.items():
            got = np.array(list(joints[joint].PositionWorld)) * conv.unit - base
            want = MOTION.positions[t, CANON_NAMES.index(anchor)] - MOTION.positions[t, CANON_NAMES.index("pelvis")]
            np.testing.assert_allclose(got, want, atol=1e-6, err_msg=f"{name} {joint} frame {t}")
