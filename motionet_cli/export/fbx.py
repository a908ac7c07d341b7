"""FBX export: the 17-joint skeleton as an animated FBX 7.4 binary armature, for studio and
game-engine pipelines (Unity, Unreal, Maya, MotionBuilder) and retargeting tools; the tests import
it with Blender's own importer and with assimp.

Written by our own encoder (`fbx_binary.py`), so no Blender or Autodesk SDK is needed at export.

Layout of the file:
- GlobalSettings: Y up, front axis Z, X right (right-handed, Maya's Y-up axis system, which the
  Motion already is in: performer facing +Z), unit centimetres (UnitScaleFactor 1), the clip's
  frame rate (a named FBX TimeMode when there is one, else TimeMode custom + CustomFrameRate).
- One Model "LimbNode" per joint, named `skeleton.EXPORT_NAMES` (as in the BVH export) and
  parented like `skeleton.PARENTS`; Hips is a child of the scene root. Each has a LimbNode
  NodeAttribute. Rest (static) transforms are the T-pose: Lcl Translation = the T-pose offset in
  cm, Lcl Rotation 0, with Hips standing on the floor (ankles at their standing height).
- Pose "BindPose": the global T-pose matrix of every joint, so importers build the T-pose rest.
- One AnimationStack "Take 001" with one layer: Hips' Lcl Translation (the absolute root
  position, cm) and the Lcl Rotation of every joint that carries a rotation, one key per frame
  at time frame / fps (FBX ticks, 46186158000 per second), linear interpolation. End effectors
  keep their rest (zero) rotation and have no curves.
- Rotations are FBX's default order eEulerXYZ, in degrees: R = Rz * Ry * Rx applied to column
  vectors (X first, about the parent's axes), i.e. intrinsic "ZYX" angles read backwards. With
  no pre/post rotations or pivots a node's local matrix is T * R, which is exactly the BVH's
  joint transform, so both files give the same joint positions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from model import skeleton as S
from model.atomic import write_bytes_atomic
from model.motion import Motion
from model.postprocess.world import standing_ankle_height
from motionet_cli import __version__

from .bvh import continuous_euler
from .fbx_binary import CREATION_TIME, FILE_ID, VERSION, Node, encode, object_name, property_70

TICKS_PER_SECOND = 46_186_158_000  # FBX KTime units
CM_PER_M = 100.0
TAKE_NAME = "Take 001"

# FbxTime::EMode values for the frame rates FBX names (checked in this order); any other rate
# is written as eCustom (14) with CustomFrameRate.
_TIME_MODES: tuple[tuple[float, int], ...] = (
    (120.0, 1), (100.0, 2), (60.0, 3), (50.0, 4), (48.0, 5), (30.0, 6),
    (30.0 / 1.001, 9), (25.0, 10), (24.0, 11), (24.0 / 1.001, 13), (96.0, 15), (72.0, 16),
    (60.0 / 1.001, 17), (120.0 / 1.001, 18),
)
TIME_MODE_CUSTOM = 14

# AnimationCurve key attributes: eInterpolationLinear. Our keys are samples, one per frame, so
# straight lines between them are the honest interpolation (cubic would overshoot).
_KEY_FLAGS_LINEAR = 0x00000004
# The per-key data block: right slope, next left slope, tangent weights, velocity. The third
# entry is two int16 weights (3333/10000 each, the SDK default) packed into the float's bits.
_KEY_DATA = np.array([0, 0, 0x0D050D05, 0], dtype="<i4").view("<f4")


def time_mode(fps: float) -> int:
    """FbxTime::EMode for `fps`: the named mode within 1e-6 fps, else eCustom (14)."""
    for rate, mode in _TIME_MODES:
        if abs(fps - rate) < 1e-6:
            return mode
    return TIME_MODE_CUSTOM


def key_times(num_frames: int, fps: float) -> np.ndarray:
    """FBX KTime of every frame `(T,)` int64: round(frame * 46186158000 / fps)."""
    return np.round(np.arange(num_frames) * (TICKS_PER_SECOND / fps)).astype(np.int64)


def rest_translations(bones: np.ndarray) -> np.ndarray:
    """Lcl Translation of every joint in the T-pose `(17, 3)` cm: the T-pose offsets, and for Hips
    its standing height (ankle centres `standing_ankle_height` above the floor at Y = 0)."""
    bones = np.asarray(bones, dtype=np.float64)
    rest = S.tpose_offsets(bones)
    ankle_y = S.tpose_positions(bones)[S.FEET[0], 1]  # negative: below the root
    rest[0] = [0.0, standing_ankle_height(bones) - ankle_y, 0.0]
    return rest * CM_PER_M


def fbx_euler(rotations: np.ndarray) -> np.ndarray:
    """FBX eEulerXYZ angles `(T, J, 3)` degrees (X, Y, Z) from local unit quaternions `(T, J, 4)`
    wxyz, continuous over time: R = Rz * Ry * Rx is intrinsic "ZYX" with the angles reversed."""
    return continuous_euler(rotations, "ZYX")[..., ::-1]


class _Ids:
    """Deterministic, distinct int64 object ids (0 is the scene root), so the same Motion always
    gives a byte-identical file."""

    def __init__(self) -> None:
        self._next = 1_000_000

    def __call__(self) -> int:
        self._next += 1
        return self._next


def _properties(*entries: Node) -> Node:
    return Node("Properties70", children=list(entries))


def _vector(name: str, values) -> Node:
    x, y, z = (float(v) for v in values)
    return property_70(name, name, "", "A", x, y, z)


def _ktime(name: str, ticks: int) -> Node:
    return property_70(name, "KTime", "Time", "", ("L", int(ticks)))


def _header(now_fields: tuple[int, ...]) -> list[Node]:
    stamp = Node("CreationTimeStamp", children=[
        Node(name, [int(v)]) for name, v in zip(
            ("Version", "Year", "Month", "Day", "Hour", "Minute", "Second", "Millisecond"), now_fields)
    ])
    creator = f"motionet {__version__}"
    extension = Node("FBXHeaderExtension", children=[
        Node("FBXHeaderVersion", [1003]),
        Node("FBXVersion", [VERSION]),
        Node("EncryptionType", [0]),
        stamp,
        Node("Creator", [creator]),
    ])
    return [extension, Node("FileId", [FILE_ID]), Node("CreationTime", [CREATION_TIME]),
            Node("Creator", [creator])]


def _global_settings(fps: float, stop: int) -> Node:
    return Node("GlobalSettings", children=[
        Node("Version", [1000]),
        _properties(
            property_70("UpAxis", "int", "Integer", "", 1),
            property_70("UpAxisSign", "int", "Integer", "", 1),
            property_70("FrontAxis", "int", "Integer", "", 2),
            property_70("FrontAxisSign", "int", "Integer", "", 1),
            property_70("CoordAxis", "int", "Integer", "", 0),
            property_70("CoordAxisSign", "int", "Integer", "", 1),
            property_70("OriginalUpAxis", "int", "Integer", "", 1),
            property_70("OriginalUpAxisSign", "int", "Integer", "", 1),
            property_70("UnitScaleFactor", "double", "Number", "", 1.0),
            property_70("OriginalUnitScaleFactor", "double", "Number", "", 1.0),
            property_70("TimeMode", "enum", "", "", time_mode(fps)),
            _ktime("TimeSpanStart", 0),
            _ktime("TimeSpanStop", stop),
            property_70("CustomFrameRate", "double", "Number", "", float(fps)),
        ),
    ])


def fbx_nodes(motion: Motion, creation: tuple[int, ...] = (1000, 1970, 1, 1, 10, 0, 0, 0)) -> list[Node]:
    """The top-level FBX nodes for `motion` (pure: no clock, no I/O).

    creation: the CreationTimeStamp fields (Version, Year, Month, Day, Hour, Minute, Second,
    Millisecond); the default is the fixed time the FileId belongs to, so output is reproducible.
    """
    T = motion.num_frames
    fps = float(motion.fps)
    times = key_times(T, fps)  # (T,) int64 ticks
    stop = int(times[-1]) if T else 0
    rest = rest_translations(motion.bones)  # (17, 3) cm
    rest_world = np.zeros_like(rest)
    for j in range(S.NUM_JOINTS):
        rest_world[j] = rest[j] + (rest_world[S.PARENTS[j]] if j else 0.0)

    ids = _Ids()
    model_ids = [ids() for _ in range(S.NUM_JOINTS)]
    objects: list[Node] = []
    connections: list[Node] = []

    def connect(child: int, parent: int, prop: str | None = None) -> None:
        kind = "OO" if prop is None else "OP"
        extra = [] if prop is None else [prop]
        connections.append(Node("C", [kind, ("L", child), ("L", parent), *extra]))

    for j, name in enumerate(S.EXPORT_NAMES):
        attr = ids()
        objects.append(Node("NodeAttribute", [("L", attr), object_name(name, "NodeAttribute"), "LimbNode"],
                            children=[Node("TypeFlags", ["Skeleton"])]))
        objects.append(Node("Model", [("L", model_ids[j]), object_name(name, "Model"), "LimbNode"], children=[
            Node("Version", [232]),
            _properties(
                property_70("DefaultAttributeIndex", "int", "Integer", "", 0),
                _vector("Lcl Translation", rest[j]),
                _vector("Lcl Rotation", (0.0, 0.0, 0.0)),
                _vector("Lcl Scaling", (1.0, 1.0, 1.0)),
            ),
            Node("Culling", ["CullingOff"]),
        ]))
        connect(attr, model_ids[j])
        connect(model_ids[j], model_ids[S.PARENTS[j]] if j else 0)

    pose = Node("Pose", [("L", ids()), object_name("BindPose", "Pose"), "BindPose"], children=[
        Node("Type", ["BindPose"]),
        Node("Version", [100]),
        Node("NbPoseNodes", [S.NUM_JOINTS]),
    ])
    for j in range(S.NUM_JOINTS):
        matrix = np.eye(4)
        matrix[3, :3] = rest_world[j]  # FBX stores matrices with the translation in 12..14
        pose.add("PoseNode", children=[Node("Node", [("L", model_ids[j])]), Node("Matrix", [matrix.ravel()])])
    objects.append(pose)

    stack = ids()
    layer = ids()
    objects.append(Node("AnimationStack", [("L", stack), object_name(TAKE_NAME, "AnimStack"), ""], children=[
        _properties(_ktime("LocalStart", 0), _ktime("LocalStop", stop),
                    _ktime("ReferenceStart", 0), _ktime("ReferenceStop", stop)),
    ]))
    objects.append(Node("AnimationLayer", [("L", layer), object_name("BaseLayer", "AnimLayer"), ""], children=[]))
    connect(layer, stack)

    def animate(j: int, prop: str, short: str, values: np.ndarray) -> None:
        """Curves for one vector property of joint j; values `(T, 3)` in the property's unit."""
        node_id = ids()
        objects.append(Node("AnimationCurveNode", [("L", node_id), object_name(short, "AnimCurveNode"), ""],
                            children=[_properties(*(
                                property_70(f"d|{axis}", "Number", "", "A", float(values[0, k]))
                                for k, axis in enumerate("XYZ")))]))
        connect(node_id, layer)
        connect(node_id, model_ids[j], prop)
        for k, axis in enumerate("XYZ"):
            curve = ids()
            objects.append(Node("AnimationCurve", [("L", curve), object_name("", "AnimCurve"), ""], children=[
                Node("Default", [float(values[0, k])]),
                Node("KeyVer", [4008]),
                Node("KeyTime", [times]),
                Node("KeyValueFloat", [values[:, k].astype(np.float32)]),
                Node("KeyAttrFlags", [np.array([_KEY_FLAGS_LINEAR], dtype=np.int32)]),
                Node("KeyAttrDataFloat", [_KEY_DATA]),
                Node("KeyAttrRefCount", [np.array([T], dtype=np.int32)]),
            ]))
            connect(curve, node_id, f"d|{axis}")

    curve_nodes = 0
    if T:
        animate(0, "Lcl Translation", "T", np.asarray(motion.root_positions, dtype=np.float64) * CM_PER_M)
        angles = fbx_euler(np.asarray(motion.rotations, dtype=np.float64)[:, list(S.ROTATED_JOINTS)])
        for k, j in enumerate(S.ROTATED_JOINTS):
            animate(j, "Lcl Rotation", "R", angles[:, k])
        curve_nodes = 1 + S.NUM_ROTATED

    counts = {
        "GlobalSettings": 1, "NodeAttribute": S.NUM_JOINTS, "Model": S.NUM_JOINTS, "Pose": 1,
        "AnimationStack": 1, "AnimationLayer": 1,
        "AnimationCurveNode": curve_nodes, "AnimationCurve": 3 * curve_nodes,
    }
    definitions = Node("Definitions", children=[Node("Version", [100]), Node("Count", [sum(counts.values())])])
    for kind, count in counts.items():
        if count:
            definitions.add("ObjectType", kind, children=[Node("Count", [count])])

    document = Node("Document", [("L", ids()), "", "Scene"], children=[
        _properties(property_70("SourceObject", "object", "", ""),
                    property_70("ActiveAnimStackName", "KString", "", "", TAKE_NAME)),
        Node("RootNode", [("L", 0)]),
    ])
    takes = Node("Takes", children=[
        Node("Current", [TAKE_NAME]),
        Node("Take", [TAKE_NAME], children=[
            Node("FileName", ["Take_001.tak"]),
            Node("LocalTime", [("L", 0), ("L", stop)]),
            Node("ReferenceTime", [("L", 0), ("L", stop)]),
        ]),
    ])
    return [
        *_header(creation),
        _global_settings(fps, stop),
        Node("Documents", children=[Node("Count", [1]), document]),
        Node("References", children=[]),
        definitions,
        Node("Objects", children=objects),
        Node("Connections", children=connections),
        takes,
    ]


def fbx_bytes(motion: Motion) -> bytes:
    """The whole binary FBX file for `motion` (pure; `write_fbx` adds checks and the atomic write)."""
    return encode(fbx_nodes(motion))


def write_fbx(motion: Motion, path: str | Path) -> None:
    """Write `motion` as a binary FBX 7.4 file at `path` (atomically), Y-up, centimetres.

    Raises ValueError for a Motion with NaN/Inf (nothing is written).
    """
    motion.check_finite()
    write_bytes_atomic(Path(path), fbx_bytes(motion))
