"""Synthetic humanoid BVH files in the rig conventions met in the wild (issue 19), all driven by one
known body motion, so a test knows where every anatomical joint truly is.

The body (`CANON`): canonical joints with rest positions in metres (Y-up, T-pose facing +Z, the
performer's left = +X) and a smooth random motion (`canonical_motion`) of the joints in
`ROTATING`; the others are rigid on their parent (so a rig may leave them out or split a bone
with helpers without changing anything else). A convention (`CONVENTIONS`) is a list of rows
(name, parent, anchor): the anchor is a canonical joint, `Mid(a, b, f)` (a helper on the a-b
bone), or `Off(base, dx, dy, dz)` (a point rigid on `base`: decoys, face bones, twist leaves);
name "" is an End Site. Each row takes the global rotation of the canonical joint that owns its
anchor, so the file's forward kinematics reproduces the canonical positions exactly.

`write_rig(convention, ...)` renders it as BVH text in any unit, scale, up axis, channel order,
frame rate and line ending; `truth17(...)` gives the 17 project joints `(T, 17, 3)` metres.
`motion_from_positions` drives the same conventions with real mocap instead (a body built on the
clip's own bones), to score the network on real motion in every convention
(bench/eval_rig_conventions.py). Used by the tests (tests/test_rig_mapper.py); beside
model/synthetic.py, the procedural motion of the training tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from model import skeleton as S


@dataclass(frozen=True)
class Mid:
    """A helper joint on the bone between canonical joints `a` and `b`, the fraction `f` of the
    way from `a` (a twist or spine helper): it moves with `a`'s segment."""

    a: str
    b: str
    f: float = 0.5


@dataclass(frozen=True)
class Off:
    """A point rigid on the canonical joint `base`, offset by `(dx, dy, dz)` metres in the rest
    pose (decoy leaves, face bones, twist leaves)."""

    base: str
    dx: float
    dy: float
    dz: float


def _sides(table: dict[str, tuple[str | None, tuple[float, float, float]]]) -> dict:
    out = {}
    for name, (parent, xyz) in table.items():
        if name.startswith("l_"):
            for side, sx in (("l", 1.0), ("r", -1.0)):
                out[side + name[1:]] = ((side + parent[1:]) if parent and parent.startswith("l_") else parent,
                                        (sx * xyz[0], xyz[1], xyz[2]))
        else:
            out[name] = (parent, xyz)
    return out


CANON: dict[str, tuple[str | None, tuple[float, float, float]]] = _sides({
    "pelvis": (None, (0.0, 0.95, 0.0)),
    "l_hip": ("pelvis", (0.09, 0.90, 0.0)),
    "l_knee": ("l_hip", (0.09, 0.48, 0.01)),
    "l_ankle": ("l_knee", (0.09, 0.07, -0.01)),
    "l_ball": ("l_ankle", (0.09, 0.015, 0.12)),
    "l_toe_tip": ("l_ball", (0.09, 0.015, 0.18)),
    "spine1": ("pelvis", (0.0, 1.05, -0.01)),
    "spine2": ("spine1", (0.0, 1.18, -0.01)),
    "chest": ("spine2", (0.0, 1.32, 0.0)),
    "neck_base": ("chest", (0.0, 1.45, 0.0)),
    "skull": ("neck_base", (0.0, 1.545, 0.01)),
    "head_top": ("skull", (0.0, 1.655, 0.02)),
    "l_eye": ("skull", (0.032, 1.62, 0.09)),
    "l_clav": ("chest", (0.02, 1.41, 0.02)),
    "l_shoulder": ("l_clav", (0.19, 1.42, 0.0)),
    "l_elbow": ("l_shoulder", (0.47, 1.42, -0.01)),
    "l_wrist": ("l_elbow", (0.72, 1.42, 0.0)),
    "l_hand_end": ("l_wrist", (0.82, 1.42, 0.0)),
})
CANON_NAMES = tuple(CANON)
# Joints that move relative to their parent; amplitude of their random local rotation (degrees).
ROTATING = {"pelvis": 25.0, "l_hip": 30.0, "r_hip": 30.0, "l_knee": 35.0, "r_knee": 35.0,
            "l_ankle": 12.0, "r_ankle": 12.0, "spine1": 10.0, "chest": 8.0, "skull": 8.0,
            "l_clav": 6.0, "r_clav": 6.0, "l_shoulder": 40.0, "r_shoulder": 40.0,
            "l_elbow": 40.0, "r_elbow": 40.0, "l_wrist": 20.0, "r_wrist": 20.0}
# project joint -> canonical joint
PROJECT = {"right_hip": "r_hip", "right_knee": "r_knee", "right_ankle": "r_ankle",
           "left_hip": "l_hip", "left_knee": "l_knee", "left_ankle": "l_ankle",
           "neck": "skull", "head": "head_top",
           "left_shoulder": "l_shoulder", "left_elbow": "l_elbow", "left_wrist": "l_wrist",
           "right_shoulder": "r_shoulder", "right_elbow": "r_elbow", "right_wrist": "r_wrist"}


@dataclass(frozen=True)
class Motion:
    """Canonical motion: global rotations `(T, C, 3, 3)` and positions `(T, C, 3)` metres of the
    `CANON_NAMES` joints; body: the rest table (name -> (parent, xyz)) and which joints rotate."""

    rotations: np.ndarray
    positions: np.ndarray
    body: dict = field(default_factory=lambda: CANON)
    rotating: frozenset = frozenset(ROTATING)

    def owner(self, c: str | None) -> str | None:
        """The canonical joint whose rotation canonical joint `c` carries."""
        while c is not None and c not in self.rotating:
            c = self.body[c][0]
        return c

    def rest(self, anchor) -> np.ndarray:
        if isinstance(anchor, str):
            return np.array(self.body[anchor][1])
        if isinstance(anchor, Mid):
            return (1 - anchor.f) * self.rest(anchor.a) + anchor.f * self.rest(anchor.b)
        if isinstance(anchor, Off):
            return self.rest(anchor.base) + np.array([anchor.dx, anchor.dy, anchor.dz])
        return np.asarray(anchor, float)  # a fixed world point (a static root)

    def anchor_owner(self, anchor) -> str | None:
        if isinstance(anchor, str):
            return self.owner(anchor)
        if isinstance(anchor, (Mid, Off)):
            return self.owner(anchor.a if isinstance(anchor, Mid) else anchor.base)
        return None  # static


def canonical_motion(frames: int = 24, seed: int = 0) -> Motion:
    """A smooth random motion: each rotating joint turns about a random axis by a sum of two
    sinusoids within its amplitude; the pelvis walks forward and bobs."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, frames)
    local = {}
    for c, amp in ROTATING.items():
        axis = rng.normal(size=(2, 3))
        phase = rng.uniform(0, 2 * np.pi, size=2)
        rotvec = (np.sin(2 * np.pi * t[:, None] + phase[0]) * axis[0] * 0.6
                  + np.sin(4 * np.pi * t[:, None] + phase[1]) * axis[1] * 0.4)
        norms = np.linalg.norm(axis, axis=1).sum()
        local[c] = Rotation.from_rotvec(np.radians(amp) * rotvec / norms * 1.5).as_matrix()
    count = len(CANON_NAMES)
    glob = np.zeros((frames, count, 3, 3))
    pos = np.zeros((frames, count, 3))
    for i, c in enumerate(CANON_NAMES):
        parent, xyz = CANON[c]
        mine = local.get(c, np.broadcast_to(np.eye(3), (frames, 3, 3)))
        if parent is None:
            glob[:, i] = mine
            pos[:, i] = np.array(xyz) + np.stack([0.1 * np.sin(2 * np.pi * t), 0.03 * np.sin(4 * np.pi * t), 0.8 * t], 1)
            continue
        p = CANON_NAMES.index(parent)
        glob[:, i] = glob[:, p] @ mine
        pos[:, i] = pos[:, p] + np.einsum("tij,j->ti", glob[:, p], np.array(xyz) - np.array(CANON[parent][1]))
    return Motion(glob, pos)


def truth(motion: Motion) -> dict[str, np.ndarray]:
    """True positions `(T, 3)` metres of the 14 anatomical project joints and the toes."""
    idx = CANON_NAMES.index
    out = {k: motion.positions[:, idx(v)] for k, v in PROJECT.items()}
    out["left_toe"], out["right_toe"] = motion.positions[:, idx("l_ball")], motion.positions[:, idx("r_ball")]
    return out


def truth17(motion: Motion) -> np.ndarray:
    """(T, 17, 3) metres, model.skeleton order (root, spine, thorax derived as the mapper does)."""
    t = truth(motion)
    out = np.zeros((motion.positions.shape[0], S.NUM_JOINTS, 3))
    for k, v in t.items():
        if k in S.JOINT_INDEX:
            out[:, S.JOINT_INDEX[k]] = v
    J = S.JOINT_INDEX
    out[:, J["root"]] = 0.5 * (out[:, J["left_hip"]] + out[:, J["right_hip"]])
    out[:, J["thorax"]] = 0.5 * (out[:, J["left_shoulder"]] + out[:, J["right_shoulder"]])
    out[:, J["spine"]] = 0.5 * (out[:, J["root"]] + out[:, J["thorax"]])
    return out


Row = tuple[str, str | None, object]


def _leg(names: tuple[str, str, str, str], side: str, parent: str, helper: str | None = None) -> list[Row]:
    hip, knee, ankle, toe = names
    rows: list[Row] = []
    top = parent
    if helper:
        rows.append((helper, parent, "pelvis"))
        top = helper
    rows += [(hip, top, f"{side}_hip"), (knee, hip, f"{side}_knee"), (ankle, knee, f"{side}_ankle"),
             (toe, ankle, f"{side}_ball"), ("", toe, f"{side}_toe_tip")]
    return rows


def _arm(names: tuple[str | None, str, str, str], side: str, parent: str) -> list[Row]:
    clav, shoulder, elbow, wrist = names
    rows: list[Row] = []
    top = parent
    if clav:
        rows.append((clav, parent, f"{side}_clav"))
        top = clav
    rows += [(shoulder, top, f"{side}_shoulder"), (elbow, shoulder, f"{side}_elbow"), (wrist, elbow, f"{side}_wrist"),
             ("", wrist, f"{side}_hand_end")]
    return rows


def _limbs(fmt, parent_legs: str, parent_arms: str, legs: tuple, arms: tuple, helper=None) -> list[Row]:
    """Both legs and arms; `fmt(side_word, name)` builds a joint name, names in the tuples."""
    rows: list[Row] = []
    for side in ("l", "r"):
        rows += _leg(tuple(fmt(side, n) for n in legs), side, parent_legs,
                     fmt(side, helper) if helper else None)
    for side in ("l", "r"):
        rows += _arm(tuple(fmt(side, n) if n else None for n in arms), side, parent_arms)
    return rows


def _word(side: str, name: str) -> str:  # Left/Right prefix
    return ("Left" if side == "l" else "Right") + name


@dataclass(frozen=True)
class Convention:
    """One rig convention: rows, and how its files are usually written."""

    name: str
    rows: tuple[Row, ...]
    unit: float = 0.01  # metres per file unit
    z_up: bool = False
    order: str = "ZXY"
    fps: float = 30.0
    frame_time: str | None = None  # exact header text, e.g. ".0083333"
    six_everywhere: bool = False
    newline: str = "\n"
    scale: float = 1.0  # character scale (2.0: twice a human)
    has_head_top: bool = True
    has_skull: bool = True


def _mixamo_rows(prefix: str = "", head: bool = True, neck: bool = True, skull: bool = True) -> list[Row]:
    p = prefix
    rows: list[Row] = [(p + "Hips", None, "pelvis"), (p + "Spine", p + "Hips", "spine1"),
                       (p + "Spine1", p + "Spine", "spine2"), (p + "Spine2", p + "Spine1", "chest")]
    top = p + "Spine2"
    if neck:
        rows.append((p + "Neck", top, "neck_base"))
        top = p + "Neck"
    if skull:
        rows.append((p + "Head", top, "skull"))
        if head:
            rows += [(p + "HeadTop_End", p + "Head", "head_top"), ("", p + "HeadTop_End", Off("head_top", 0, 0.01, 0))]
        else:
            rows.append(("", p + "Head", "skull"))  # a zero-length End Site
    else:
        rows.append(("", top, Mid("neck_base", "neck_base")))  # zero-length End Site
    rows += _limbs(lambda s, n: p + _word(s, n), p + "Hips", p + "Spine2",
                   ("UpLeg", "Leg", "Foot", "ToeBase"), ("Shoulder", "Arm", "ForeArm", "Hand"))
    return rows


def _cmu_rows() -> list[Row]:
    rows: list[Row] = [("Hips", None, "pelvis"), ("LowerBack", "Hips", "spine1"), ("Chest", "LowerBack", "spine2"),
                       ("Chest2", "Chest", "chest"), ("Neck", "Chest2", "neck_base"), ("Head", "Neck", "skull"),
                       ("", "Head", "head_top")]
    rows += _limbs(lambda s, n: ("L" if s == "l" else "R") + n if n == "HipJoint" else _word(s, n), "Hips", "Chest2",
                   ("Hip", "Knee", "Ankle", "Toe"), ("Collar", "Shoulder", "Elbow", "Wrist"), helper="HipJoint")
    return rows


def _bandai_rows() -> list[Row]:
    rows: list[Row] = [("joint_Root", None, (0.0, 0.0, 0.0)), ("Hips", "joint_Root", "pelvis"),
                       ("Spine", "Hips", "spine1"), ("Chest", "Spine", "chest"), ("Neck", "Chest", "neck_base"),
                       ("Head", "Neck", "skull"), ("", "Head", "head_top")]
    rows += _limbs(lambda s, n: f"{n}_{s.upper()}", "Hips", "Chest",
                   ("UpperLeg", "LowerLeg", "Foot", "Toe"), ("Shoulder", "UpperArm", "LowerArm", "Hand"))
    return rows


def _xsens_rows() -> list[Row]:
    rows: list[Row] = [("Hips", None, "pelvis"), ("Chest", "Hips", "spine1"), ("Chest2", "Chest", "spine2"),
                       ("Chest3", "Chest2", Mid("spine2", "chest")), ("Chest4", "Chest3", "chest"),
                       ("Neck", "Chest4", "neck_base"), ("Head", "Neck", "skull"), ("", "Head", "head_top")]
    rows += _limbs(_word, "Hips", "Chest4", ("Hip", "Knee", "Ankle", "Toe"), ("Collar", "Shoulder", "Elbow", "Wrist"))
    return rows


def _face(rows: list[Row], head: str, count: int, seed: int = 1) -> None:
    """`count` face bones on the front of the face (35+ degrees off the neck axis), some nested."""
    rng = np.random.default_rng(seed)
    for k in range(count):
        dx, dy, dz = rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.07), rng.uniform(0.08, 0.11)
        parent = head if k % 3 == 0 or k == 0 else f"face{k - 1:02d}"
        rows.append((f"face{k:02d}", parent, Off("skull", dx, dy, dz)))
        if k % 3 == 2:
            rows.append(("", f"face{k:02d}", Off("skull", dx, dy + 0.005, dz + 0.01)))


def _makehuman_rows() -> list[Row]:
    rows: list[Row] = [("hip", None, "pelvis"), ("abdomen", "hip", "spine1"), ("chest", "abdomen", "chest"),
                       ("neck", "chest", "neck_base"), ("head", "neck", "skull")]
    for side, sx in (("L", 1), ("R", -1)):
        rows += [(f"eye.{side}", "head", f"{side.lower()}_eye"), ("", f"eye.{side}", Off(f"{side.lower()}_eye", 0, 0, 0.012))]
    _face(rows, "head", 70)
    rows += _limbs(lambda s, n: s + n, "hip", "chest", ("hip", "knee", "foot", "toe"),
                   ("collar", "shldr", "forearm", "hand"))
    for side in ("l", "r"):  # fingers: 5 x 3 per hand, 5 toes per foot
        sx = 1 if side == "l" else -1
        for f in range(5):
            parent = f"{side}hand"
            for k in range(3):
                name = f"{side}finger{f}{k}"
                rows.append((name, parent, Off(f"{side}_wrist", sx * (0.03 + 0.025 * k + 0.01 * f), 0.0, 0.03 - 0.015 * f)))
                parent = name
            rows.append(("", parent, Off(f"{side}_wrist", sx * (0.11 + 0.01 * f), 0.0, 0.03 - 0.015 * f)))
            rows += [(f"{side}toe{f}", f"{side}toe", Off(f"{side}_ball", sx * 0.01 * (f - 2), 0.0, 0.03)),
                     ("", f"{side}toe{f}", Off(f"{side}_ball", sx * 0.01 * (f - 2), 0.0, 0.05))]
    return rows


def _humanik_rows() -> list[Row]:
    rows = [(r[0].replace("mixamorig:", "Character1_") if r[0] else "", r[1].replace("mixamorig:", "Character1_") if r[1] else None, r[2])
            for r in _mixamo_rows("mixamorig:")]
    decoys = [("Neck", "Character1_Hips", Off("pelvis", 0.0, -0.9, -0.6)),
              ("Spine", "Character1_LeftUpLeg", Off("l_hip", 0.5, 0.3, -0.8)),
              ("Pelvis", "Character1_Head", Off("skull", 0.0, 0.9, 0.0)),
              ("L_Femur", "Character1_Spine1", Off("chest", 0.9, -0.6, 0.0))]
    for name, parent, anchor in decoys:
        rows += [(name, parent, anchor), ("", name, anchor)]
    return rows


def _asf_rows() -> list[Row]:
    rows: list[Row] = [("root", None, "pelvis"), ("lowerback", "root", "spine1"), ("upperback", "lowerback", "spine2"),
                       ("thorax", "upperback", "chest"), ("lowerneck", "thorax", "neck_base"),
                       ("upperneck", "lowerneck", Mid("neck_base", "skull")), ("head", "upperneck", "skull"),
                       ("", "head", "head_top")]
    rows += _limbs(lambda s, n: s + n, "root", "thorax", ("hip", "knee", "ankle", "toes"),
                   ("clavicle", "shoulder", "elbow", "wrist"))
    return rows


def _unreal_rows() -> list[Row]:
    rows: list[Row] = [("root", None, (0.0, 0.0, 0.0)), ("pelvis", "root", "pelvis"), ("spine_01", "pelvis", "spine1"),
                       ("spine_02", "spine_01", "spine2"), ("spine_03", "spine_02", "chest"),
                       ("neck_01", "spine_03", "neck_base"), ("head", "neck_01", "skull"), ("", "head", "head_top")]
    rows += _limbs(lambda s, n: f"{n}_{s}", "pelvis", "spine_03", ("thigh", "calf", "foot", "ball"),
                   ("clavicle", "upperarm", "lowerarm", "hand"))
    for side in ("l", "r"):  # twist leaves half-way along the long bones
        for bone, a, b in (("thigh", "hip", "knee"), ("calf", "knee", "ankle"), ("upperarm", "shoulder", "elbow"),
                           ("lowerarm", "elbow", "wrist")):
            rows += [(f"{bone}_twist_01_{side}", f"{bone}_{side}", Mid(f"{side}_{a}", f"{side}_{b}")),
                     ("", f"{bone}_twist_01_{side}", Mid(f"{side}_{a}", f"{side}_{b}", 0.55))]
    return rows


def _rigify_rows() -> list[Row]:
    rows: list[Row] = [("root", None, (0.0, 0.0, 0.0)), ("spine", "root", "pelvis"), ("spine.001", "spine", "spine1"),
                       ("spine.002", "spine.001", "spine2"), ("spine.003", "spine.002", "chest"),
                       ("spine.004", "spine.003", "neck_base"), ("spine.005", "spine.004", Mid("neck_base", "skull")),
                       ("spine.006", "spine.005", "skull"), ("", "spine.006", "head_top")]
    rows += _limbs(lambda s, n: f"{n}.{s.upper()}", "spine", "spine.003", ("thigh", "shin", "foot", "toe"),
                   ("shoulder", "upper_arm", "forearm", "hand"))
    return rows


def _smpl_rows() -> list[Row]:
    rows: list[Row] = [("Pelvis", None, "pelvis"), ("Spine1", "Pelvis", "spine1"), ("Spine2", "Spine1", "spine2"),
                       ("Spine3", "Spine2", "chest"), ("Neck", "Spine3", "neck_base"), ("Head", "Neck", "skull"),
                       ("", "Head", "skull")]  # SMPL has no head top: a zero-length End Site
    rows += _limbs(lambda s, n: f"{s.upper()}_{n}", "Pelvis", "Spine3", ("Hip", "Knee", "Ankle", "Foot"),
                   ("Collar", "Shoulder", "Elbow", "Wrist"))
    return rows


CONVENTIONS: dict[str, Convention] = {c.name: c for c in (
    Convention("cmu_bvh", tuple(_cmu_rows()), unit=0.0254 / 0.45, order="ZYX", fps=120.0, frame_time=".0083333"),
    Convention("bandai_namco", tuple(_bandai_rows()), unit=0.01, fps=25.0, six_everywhere=True),
    Convention("xsens_mvn", tuple(_xsens_rows()), unit=0.01, order="YXZ", fps=240.0),
    Convention("makehuman_daz", tuple(_makehuman_rows()), unit=0.01, fps=100.0, has_head_top=False),
    Convention("humanik_decoys", tuple(_humanik_rows()), unit=0.01, fps=30.0, newline="\r\n"),
    Convention("mixamo7_x2", tuple(_mixamo_rows("mixamorig7:")), unit=0.01, scale=2.0),
    Convention("asf_lowercase_zup", tuple(_asf_rows()), unit=0.0254 / 0.45, z_up=True, order="XYZ", fps=120.0),
    Convention("no_head", tuple(_mixamo_rows("", skull=False)), unit=1.0, has_head_top=False, has_skull=False),
    Convention("no_neck", tuple(_mixamo_rows("", neck=False)), unit=0.01),
    Convention("unreal", tuple(_unreal_rows()), unit=0.01, z_up=True, fps=239.98),
    Convention("rigify", tuple(_rigify_rows()), unit=1.0, z_up=True, fps=25.0),
    Convention("smpl", tuple(_smpl_rows()), unit=1.0, fps=30.0, has_head_top=False),
    Convention("motionbuilder_inches", tuple(_mixamo_rows("")), unit=0.0254, fps=30.0, newline="\r\n"),
)}

_M_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # Y-up (x, y, z) -> Z-up (x, -z, y)


def write_rig(conv: Convention, motion: Motion, **changes) -> str:
    """BVH text of `conv` (fields overridable by `changes`) playing `motion`."""
    conv = replace(conv, **changes)
    rows = list(conv.rows)
    named = {r[0]: i for i, r in enumerate(rows) if r[0]}
    cidx = CANON_NAMES.index
    frames = motion.positions.shape[0]
    eye = np.broadcast_to(np.eye(3), (frames, 3, 3))
    k = conv.scale / conv.unit
    m = _M_Z_UP if conv.z_up else np.eye(3)

    rest, anchor_owner = motion.rest, motion.anchor_owner

    def glob(anchor):
        o = anchor_owner(anchor)
        return eye if o is None else motion.rotations[:, cidx(o)]

    children: dict[int | None, list[int]] = {}
    for i, (name, parent, anchor) in enumerate(rows):
        children.setdefault(None if parent is None else named[parent], []).append(i)
    order_rows: list[int] = []
    lines: list[str] = ["HIERARCHY"]
    axes = conv.order

    def emit(i: int, depth: int) -> None:
        name, parent, anchor = rows[i]
        pad = "  " * depth
        p_rest = np.zeros(3) if parent is None else rest(rows[named[parent]][2])
        offset = m @ (rest(anchor) - p_rest) * k if parent is not None else m @ rest(anchor) * k
        text = " ".join(f"{v:.9f}" for v in offset)
        if not name:
            lines.extend([f"{pad}End Site", f"{pad}{{", f"{pad}  OFFSET {text}", f"{pad}}}"])
            return
        order_rows.append(i)
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {text}")
        rot = " ".join(f"{a}rotation" for a in axes)
        six = parent is None or conv.six_everywhere or _carries_translation(i)
        lines.append(f"{pad}  CHANNELS {6 if six else 3} " + ("Xposition Yposition Zposition " if six else "") + rot)
        for c in children.get(i, []):
            emit(c, depth + 1)
        lines.append(f"{pad}}}")

    def _carries_translation(i: int) -> bool:
        name, parent, anchor = rows[i]
        return parent is not None and anchor == "pelvis" and anchor_owner(rows[named[parent]][2]) is None

    (root,) = children[None]
    emit(root, 0)
    columns = []
    for i in order_rows:
        name, parent, anchor = rows[i]
        g = glob(anchor)
        gp = eye if parent is None else glob(rows[named[parent]][2])
        local = np.einsum("tji,tjk->tik", gp, g)  # gp^T g
        local = m @ local @ m.T
        angles = Rotation.from_matrix(local).as_euler(axes, degrees=True)
        six = parent is None or conv.six_everywhere or _carries_translation(i)
        if six:
            if anchor == "pelvis":
                translation = motion.positions[:, cidx("pelvis")] - rest("pelvis")
            else:
                translation = np.zeros((frames, 3))
            columns.append((translation @ m.T) * k)
        columns.append(angles)
    values = np.concatenate(columns, axis=1)
    frame_time = conv.frame_time or f"{1.0 / conv.fps:.7f}"
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {frame_time}"]
    lines += [" ".join(f"{v:.9f}" for v in row) for row in values]
    return conv.newline.join(lines) + conv.newline


# Which project joint's rotation each rotating canonical joint takes (motion_from_positions):
# the others are rigid on their parent, as they are in the 17-joint skeleton (ankles, wrists and
# the head carry no rotation; clavicles turn with the thorax).
_FROM_PROJECT = {"pelvis": "root", "l_hip": "left_hip", "r_hip": "right_hip", "l_knee": "left_knee",
                 "r_knee": "right_knee", "spine1": "spine", "chest": "thorax", "skull": "neck",
                 "l_shoulder": "left_shoulder", "r_shoulder": "right_shoulder",
                 "l_elbow": "left_elbow", "r_elbow": "right_elbow"}


def motion_from_positions(positions: np.ndarray, fps: float) -> Motion:
    """A canonical motion playing real mocap: `positions (T, 17, 3)` metres (model.skeleton order)
    are reduced to bones and local rotations (model.mocap.features), and the canonical body is
    rebuilt on the project T-pose of those bones, with toes, clavicles, neck base and eyes added
    rigidly. The 17 joints of the result (`truth17`) are the rotations' forward kinematics, i.e.
    the input up to the rotation fit's residual."""
    from model.mocap.features import extract_features

    feats = extract_features(positions, fps, target_fps=fps)
    J = S.JOINT_INDEX
    p0 = S.tpose_positions(feats.bones)  # (17, 3), root at the origin, facing +Z, left +X
    at = lambda name: p0[J[name]]  # noqa: E731
    neck_up = at("neck") - at("thorax")
    body: dict = {"pelvis": (None, at("root")), "spine1": ("pelvis", at("spine")),
                  "spine2": ("spine1", 0.5 * (at("spine") + at("thorax"))), "chest": ("spine2", at("thorax")),
                  "neck_base": ("chest", at("thorax") + 0.25 * neck_up), "skull": ("neck_base", at("neck")),
                  "head_top": ("skull", at("head"))}
    for side, word, sx in (("l", "left", 1.0), ("r", "right", -1.0)):
        ankle, wrist = at(f"{word}_ankle"), at(f"{word}_wrist")
        body.update({
            f"{side}_hip": ("pelvis", at(f"{word}_hip")), f"{side}_knee": (f"{side}_hip", at(f"{word}_knee")),
            f"{side}_ankle": (f"{side}_knee", ankle), f"{side}_ball": (f"{side}_ankle", ankle + [0, -0.05, 0.12]),
            f"{side}_toe_tip": (f"{side}_ball", ankle + [0, -0.05, 0.18]),
            f"{side}_eye": ("skull", at("neck") + [sx * 0.032, 0.07, 0.08]),
            f"{side}_clav": ("chest", at("thorax") + [sx * 0.02, -0.01, 0.02]),
            f"{side}_shoulder": (f"{side}_clav", at(f"{word}_shoulder")),
            f"{side}_elbow": (f"{side}_shoulder", at(f"{word}_elbow")), f"{side}_wrist": (f"{side}_elbow", wrist),
            f"{side}_hand_end": (f"{side}_wrist", wrist + [sx * 0.1, 0, 0]),
        })
    body = {name: body[name] for name in CANON_NAMES}  # parents before children, CANON's order
    frames = feats.rotations.shape[0]
    local = Rotation.from_quat(feats.rotations.reshape(-1, 4)[:, [1, 2, 3, 0]]).as_matrix().reshape(frames, -1, 3, 3)
    glob17 = np.zeros_like(local)
    for j, p in enumerate(S.PARENTS):
        glob17[:, j] = local[:, j] if p < 0 else glob17[:, p] @ local[:, j]
    count = len(CANON_NAMES)
    glob = np.zeros((frames, count, 3, 3))
    pos = np.zeros((frames, count, 3))
    for i, c in enumerate(CANON_NAMES):
        parent, xyz = body[c]
        if parent is None:
            glob[:, i] = glob17[:, J["root"]]
            pos[:, i] = feats.root_positions
            continue
        p = CANON_NAMES.index(parent)
        glob[:, i] = glob17[:, J[_FROM_PROJECT[c]]] if c in _FROM_PROJECT else glob[:, p]
        pos[:, i] = pos[:, p] + np.einsum("tij,j->ti", glob[:, p], np.asarray(xyz) - np.asarray(body[parent][1]))
    return Motion(glob, pos, body=body, rotating=frozenset(_FROM_PROJECT))
