"""FBX export, checked by readers that are not ours:

- Blender's own FBX importer (run as a separate process in background mode; skipped without
  `blender`) and assimp (`assimp info` and `assimp export ... .assxml`, a plain-text dump of the
  imported scene; skipped without `assimp`) read the file; bone names and count, frame rate and
  frame count, joint positions and uprightness are compared with the BVH export of the same
  Motion as bvhio evaluates it, an independent BVH parser.
- The binary encoder against bytes worked out by hand from the format description, and a round
  trip through a small reader written here from that description (not from the encoder).

Blender's importer converts FBX's Y-up to its Z-up world, (x, y, z) -> (x, -z, y), and the file's
centimetres to metres. assimp keeps the file's axes and units (Y up, cm).
"""

from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from model import quaternion as Q
from model import skeleton as S
from model.motion import Motion
from model.postprocess.world import standing_ankle_height
from motionet_cli.export import export_motion, write_bvh, write_fbx
from motionet_cli.export.fbx_binary import Node, encode
from test_export_bvh import bvhio_positions  # bvhio evaluates the BVH: not our own code

BLENDER = shutil.which("blender")
ASSIMP = shutil.which("assimp")
needs_blender = pytest.mark.skipif(BLENDER is None, reason="blender is not installed")
needs_assimp = pytest.mark.skipif(ASSIMP is None, reason="assimp (assimp-utils) is not installed")

BONES = np.array([0.11, 0.44, 0.41, 0.24, 0.26, 0.11, 0.19, 0.17, 0.29, 0.25])  # m
TICKS = 46186158000  # FBX time units per second
TOL = 1e-4  # m: 0.1 mm, inside the 1 mm the issue asks for


def random_motion(T: int = 12, seed: int = 11, fps: float = 30.0) -> Motion:
    """Arbitrary rotations at every rotated joint: exercises every Euler range and gimbal case."""
    rng = np.random.default_rng(seed)
    rot = Q.from_scipy(Rotation.random(T * S.NUM_JOINTS, random_state=seed), (T, S.NUM_JOINTS))
    rot[:, list(S.END_EFFECTORS)] = [1.0, 0.0, 0.0, 0.0]
    root = np.cumsum(rng.normal(scale=0.05, size=(T, 3)), axis=0) + [0.2, 0.95, -0.4]
    return Motion(bones=BONES, rotations=rot, root_positions=root, contacts=np.zeros((T, 2)), fps=fps)


def standing_motion(T: int = 10, seed: int = 3, fps: float = 15.0) -> Motion:
    """A person standing and swaying (rotations within ~25 degrees of the T-pose), walking +Z."""
    rng = np.random.default_rng(seed)
    rotvec = rng.normal(scale=0.15, size=(T * S.NUM_JOINTS, 3))
    rot = Q.from_scipy(Rotation.from_rotvec(rotvec), (T, S.NUM_JOINTS))
    rot[:, list(S.END_EFFECTORS)] = [1.0, 0.0, 0.0, 0.0]
    root = np.stack([np.zeros(T), np.full(T, 0.93), np.linspace(0.0, 0.6, T)], axis=1)
    return Motion(bones=BONES, rotations=rot, root_positions=root, contacts=np.zeros((T, 2)), fps=fps)


def bvh_reference(tmp_path: Path, motion: Motion) -> np.ndarray:
    """Joint positions `(T, 17, 3)` metres of the motion's BVH export, evaluated by bvhio."""
    path = tmp_path / "reference.bvh"
    write_bvh(motion, path)
    return bvhio_positions(path, 100.0)


# --------------------------------------------------------------------------- Blender

BLENDER_SCRIPT = r'''
import json, sys
import bpy
src, out, frames = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
bpy.ops.import_scene.fbx(filepath=src)
armatures = [o for o in scene.objects if o.type == "ARMATURE"]
arm = armatures[0]
action = arm.animation_data.action
first, last = action.frame_range
result = {
    "armatures": len(armatures),
    "objects": len(scene.objects),
    "bones": [b.name for b in arm.data.bones],
    "names": [b.name for b in arm.pose.bones],
    "fps": scene.render.fps / scene.render.fps_base,
    "frame_range": [first, last],
    "rest": [list(arm.matrix_world @ pb.bone.head_local) for pb in arm.pose.bones],
    "frames": [],
}
for f in json.loads(frames):
    scene.frame_set(int(first) + f)
    result["frames"].append([list(arm.matrix_world @ pb.head) for pb in arm.pose.bones])
with open(out, "w") as fh:
    json.dump(result, fh)
'''


def blender_import(tmp_path: Path, fbx: Path, frames: list[int]) -> dict:
    """Import `fbx` with Blender's FBX importer; bone heads come back in our Y-up frame, metres,
    ordered like EXPORT_NAMES: "rest" `(17, 3)` and "heads" `(len(frames), 17, 3)`."""
    script = tmp_path / "import_fbx_in_blender.py"
    script.write_text(BLENDER_SCRIPT)
    out = tmp_path / "blender.json"
    proc = subprocess.run(
        [BLENDER, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(script), "--",
         str(fbx), str(out), json.dumps(frames)],
        capture_output=True, text=True, timeout=300,
    )
    if not out.exists():
        pytest.fail(f"Blender's FBX import failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    result = json.loads(out.read_text())
    order = [result["names"].index(name) for name in S.EXPORT_NAMES]

    def y_up(a: np.ndarray) -> np.ndarray:
        return np.stack([a[..., 0], a[..., 2], -a[..., 1]], axis=-1)

    result["rest"] = y_up(np.array(result["rest"])[order])
    result["heads"] = y_up(np.array(result["frames"])[:, order])
    return result


def assert_upright(heads: np.ndarray) -> None:
    """Head top above the hips and the hips above the feet along +Y in every frame `(T, 17, 3)`."""
    y = heads[..., 1]
    hips, top = y[:, S.JOINT_INDEX["root"]], y[:, S.JOINT_INDEX["head"]]
    feet = y[:, list(S.FEET)].max(axis=1)
    assert np.all(top > hips + 0.3) and np.all(hips > feet + 0.3), (top, hips, feet)


@needs_blender
def test_blender_imports_skeleton_and_motion(tmp_path):
    motion = random_motion()
    fbx = tmp_path / "clip.fbx"
    write_fbx(motion, fbx)
    frames = list(range(motion.num_frames))
    got = blender_import(tmp_path, fbx, frames)
    assert got["armatures"] == 1 and got["objects"] == 1  # one armature, nothing else
    assert sorted(got["bones"]) == sorted(S.EXPORT_NAMES) and len(got["bones"]) == S.NUM_JOINTS
    assert got["fps"] == pytest.approx(30.0)
    first, last = got["frame_range"]
    assert last - first + 1 == motion.num_frames
    np.testing.assert_allclose(got["heads"], bvh_reference(tmp_path, motion), atol=TOL, rtol=0)


@needs_blender
def test_blender_custom_frame_rate_upright_and_tpose_rest(tmp_path):
    # 15 fps is not one of FBX's named rates: TimeMode custom + CustomFrameRate. (A fractional
    # rate would be off here: Blender 3.4's importer places keys at time * round(fps).)
    motion = standing_motion(fps=15.0)
    fbx = tmp_path / "clip.fbx"
    write_fbx(motion, fbx)
    got = blender_import(tmp_path, fbx, [0, 4, 9])
    assert got["fps"] == pytest.approx(15.0)
    first, last = got["frame_range"]
    assert last - first + 1 == motion.num_frames
    np.testing.assert_allclose(got["heads"], bvh_reference(tmp_path, motion)[[0, 4, 9]], atol=TOL, rtol=0)
    assert_upright(got["heads"])
    # The rest pose is the T-pose, standing with the ankles at their height above the floor.
    rest = got["rest"]
    np.testing.assert_allclose(rest - rest[0], S.tpose_positions(BONES), atol=TOL, rtol=0)
    assert rest[S.JOINT_INDEX["right_ankle"], 1] == pytest.approx(standing_ankle_height(BONES), abs=TOL)


# --------------------------------------------------------------------------- assimp

def assimp_scene(tmp_path: Path, fbx: Path) -> dict:
    """The scene assimp imports from `fbx`, via its assxml dump: node parents and rest matrices,
    and the one animation's duration (ticks), ticks per second and per-node keys."""
    out = tmp_path / "scene.assxml"
    proc = subprocess.run([ASSIMP, "export", str(fbx), str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and out.exists(), proc.stdout[-2000:] + proc.stderr[-2000:]
    scene = ET.parse(out).getroot().find("Scene")
    nodes: dict[str, tuple[str | None, np.ndarray]] = {}

    def walk(el: ET.Element, parent: str | None) -> None:
        # assxml prints each node's local matrix row by row (translation in the last column)
        nodes[el.get("name")] = (parent, np.array(el.find("Matrix4").text.split(), float).reshape(4, 4))
        children = el.find("NodeList")
        for child in [] if children is None else children.findall("Node"):
            walk(child, el.get("name"))

    walk(scene.find("Node"), None)
    animations = scene.find("AnimationList").findall("Animation")
    channels = {}
    for na in animations[0].find("NodeAnimList").findall("NodeAnim"):
        def keys(kind: str) -> tuple[np.ndarray, np.ndarray]:
            items = na.find(f"{kind}KeyList").findall(f"{kind}Key")
            return (np.array([float(k.get("time")) for k in items]),
                    np.array([k.text.split() for k in items], float))
        channels[na.get("node")] = {kind: keys(kind) for kind in ("Position", "Rotation", "Scaling")}
    return {"nodes": nodes, "animations": len(animations), "channels": channels,
            "duration": float(animations[0].get("duration")), "tps": float(animations[0].get("tick_cnt"))}


def assimp_positions(scene: dict, frames: list[int]) -> np.ndarray:
    """World joint positions `(len(frames), 17, 3)` metres from assimp's nodes and keys (cm)."""
    out = np.zeros((len(frames), S.NUM_JOINTS, 3))
    for i, f in enumerate(frames):
        world: dict[str, np.ndarray] = {}

        def matrix(name: str) -> np.ndarray:
            if name not in world:
                parent, local = scene["nodes"][name]
                if name in scene["channels"]:
                    ch = scene["channels"][name]
                    for kind in ch:
                        assert ch[kind][0][f] == pytest.approx(f)  # one key per frame, time = frame
                    local = np.eye(4)
                    # assxml writes rotation keys as x y z w
                    local[:3, :3] = Rotation.from_quat(ch["Rotation"][1][f]).as_matrix() * ch["Scaling"][1][f]
                    local[:3, 3] = ch["Position"][1][f]
                world[name] = (matrix(parent) if parent else np.eye(4)) @ local
            return world[name]

        out[i] = [matrix(name)[:3, 3] for name in S.EXPORT_NAMES]
    return out / 100.0


@needs_assimp
def test_assimp_info_lists_the_skeleton_and_one_animation(tmp_path):
    motion = random_motion(T=7)
    fbx = tmp_path / "clip.fbx"
    write_fbx(motion, fbx)
    proc = subprocess.run([ASSIMP, "info", str(fbx)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert re.search(r"Animations:\s+1\b", text)
    assert re.search(rf"Animation Channels:\s+{S.NUM_ROTATED}\b", text)
    hierarchy = text.split("Node hierarchy:")[1]
    names = re.findall(r"[└├]╴(\S+)", hierarchy)
    assert sorted(names) == sorted(S.EXPORT_NAMES)


@needs_assimp
@pytest.mark.parametrize("fps", [30.0, 30000 / 1001, 12.5])  # named, named fractional, custom
def test_assimp_positions_rate_and_duration(tmp_path, fps):
    motion = random_motion(T=9, seed=int(fps), fps=fps)
    fbx = tmp_path / "clip.fbx"
    write_fbx(motion, fbx)
    scene = assimp_scene(tmp_path, fbx)
    assert set(scene["nodes"]) == set(S.EXPORT_NAMES) | {"RootNode"}
    for j, name in enumerate(S.EXPORT_NAMES):  # the hierarchy is the skeleton's
        assert scene["nodes"][name][0] == (S.EXPORT_NAMES[S.PARENTS[j]] if j else "RootNode")
    assert scene["animations"] == 1
    assert scene["tps"] == pytest.approx(fps)
    assert scene["duration"] == pytest.approx(motion.num_frames - 1)  # first to last frame, in frames
    frames = list(range(motion.num_frames))
    got = assimp_positions(scene, frames)
    np.testing.assert_allclose(got, bvh_reference(tmp_path, motion), atol=TOL, rtol=0)


@needs_assimp
def test_assimp_upright_and_tpose_rest(tmp_path):
    motion = standing_motion()
    fbx = tmp_path / "clip.fbx"
    write_fbx(motion, fbx)
    scene = assimp_scene(tmp_path, fbx)
    assert_upright(assimp_positions(scene, list(range(motion.num_frames))))
    rest = np.zeros((S.NUM_JOINTS, 3))  # the nodes' static transforms: the T-pose
    for j, name in enumerate(S.EXPORT_NAMES):
        local = scene["nodes"][name][1]
        np.testing.assert_allclose(local[:3, :3], np.eye(3), atol=1e-6)
        rest[j] = local[:3, 3] / 100.0 + (rest[S.PARENTS[j]] if j else 0.0)
    np.testing.assert_allclose(rest - rest[0], S.tpose_positions(BONES), atol=TOL, rtol=0)


@needs_assimp
def test_assimp_reads_a_clip_without_frames_as_a_bare_skeleton(tmp_path):
    motion = random_motion(T=3)
    motion = motion.with_(rotations=motion.rotations[:0], root_positions=motion.root_positions[:0],
                          contacts=motion.contacts[:0])
    fbx = tmp_path / "empty.fbx"
    write_fbx(motion, fbx)
    proc = subprocess.run([ASSIMP, "info", str(fbx)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"Animations:\s+0\b", proc.stdout)
    assert sorted(re.findall(r"[└├]╴(\S+)", proc.stdout.split("Node hierarchy:")[1])) == sorted(S.EXPORT_NAMES)


# --------------------------------------------------------------------------- real clip, CLI

@pytest.mark.slow
@pytest.mark.shared
@needs_blender
@needs_assimp
def test_cli_real_clip_to_fbx_matches_its_bvh(tmp_path, shared_dir):
    """`motionet keypoints` on the MotioNet authors' OpenPose example writes FBX and BVH; Blender
    and assimp read the FBX as the same, upright, 441-frame, 30 fps clip that bvhio reads from
    the BVH."""
    keypoints = shared_dir / "data" / "openpose" / "motionet_example_0"
    fbx, bvh = tmp_path / "walk.fbx", tmp_path / "walk.bvh"
    proc = subprocess.run(
        [sys.executable, "-m", "motionet_cli.app", "keypoints", str(keypoints), "-o", str(fbx), "-o", str(bvh),
         "--fps", "30"], capture_output=True, text=True, timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    reference = bvhio_positions(bvh, 100.0)
    T = reference.shape[0]
    frames = [0, T // 4, T // 2, 3 * T // 4, T - 1]
    got = blender_import(tmp_path, fbx, frames)
    assert got["fps"] == pytest.approx(30.0)
    first, last = got["frame_range"]
    assert last - first + 1 == T
    np.testing.assert_allclose(got["heads"], reference[frames], atol=TOL, rtol=0)
    head_above_hips = got["heads"][:, S.JOINT_INDEX["head"], 1] > got["heads"][:, 0, 1]
    assert head_above_hips.all()
    scene = assimp_scene(tmp_path, fbx)
    assert scene["duration"] == pytest.approx(T - 1) and scene["tps"] == pytest.approx(30.0)
    np.testing.assert_allclose(assimp_positions(scene, frames), reference[frames], atol=TOL, rtol=0)


# --------------------------------------------------------------------------- writer contract

def test_dispatch_writes_fbx_and_refuses_nan(tmp_path):
    motion = random_motion(T=3)
    path = export_motion(motion, tmp_path / "a.FBX")
    assert path.read_bytes().startswith(b"Kaydara FBX Binary  \x00\x1a\x00")
    again = tmp_path / "b.fbx"
    write_fbx(motion, again)
    assert again.read_bytes() == path.read_bytes()  # reproducible: no clock in the file
    bad = motion.with_(root_positions=np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="NaN"):
        write_fbx(bad, tmp_path / "bad.fbx")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.FBX", "b.fbx"]  # nothing partial left


# --------------------------------------------------------------------------- encoder

def test_minimal_node_bytes_worked_out_by_hand():
    data = encode([Node("A", [("I", 7)])])
    header = b"Kaydara FBX Binary  \x00\x1a\x00" + (7400).to_bytes(4, "little")
    # node at 27: 13-byte header + 1-byte name + 5-byte property 'I' 7 -> ends at 46
    node = (46).to_bytes(4, "little") + (1).to_bytes(4, "little") + (5).to_bytes(4, "little") + b"\x01" + b"A"
    node += b"I" + (7).to_bytes(4, "little")
    assert data[:46] == header + node
    assert data[46:59] == b"\x00" * 13  # null record ending the top-level list
    rest = data[59:]
    assert rest[:16] == bytes.fromhex("fabcab09d0c8d466b176fb831cf7267e")  # footer id
    assert len(data) % 16 == 0
    assert rest[-16:] == bytes.fromhex("f85a8c6adef5d97eece90ce3758f290b")
    assert rest[-140:-136] == (7400).to_bytes(4, "little") and rest[-136:-16] == b"\x00" * 120


SCALARS = {"Y": "<h", "C": "<?", "I": "<i", "F": "<f", "D": "<d", "L": "<q"}
ARRAYS = {"f": "<f4", "d": "<f8", "l": "<i8", "i": "<i4", "b": "u1"}


def read_fbx(data: bytes) -> list[tuple]:
    """A minimal binary FBX (< 7500) reader from the format description: the top-level nodes as
    (name, [(code, value)], children or None). Checks every end offset and null record."""
    assert data[:23] == b"Kaydara FBX Binary  \x00\x1a\x00"

    def prop(p: int) -> tuple[tuple, int]:
        code = chr(data[p])
        p += 1
        if code in SCALARS:
            return (code, struct.unpack_from(SCALARS[code], data, p)[0]), p + struct.calcsize(SCALARS[code])
        if code in "SR":
            (n,) = struct.unpack_from("<I", data, p)
            raw = data[p + 4:p + 4 + n]
            return (code, raw.decode() if code == "S" else raw), p + 4 + n
        count, encoding, length = struct.unpack_from("<III", data, p)
        raw = data[p + 12:p + 12 + length]
        raw = zlib.decompress(raw) if encoding == 1 else raw
        values = np.frombuffer(raw, dtype=ARRAYS[code])
        assert values.size == count
        return (code, values, encoding), p + 12 + length

    def node(p: int) -> tuple[tuple | None, int]:
        end, nprops, plen, nlen = struct.unpack_from("<IIIB", data, p)
        if end == 0:
            return None, p + 13
        name = data[p + 13:p + 13 + nlen].decode()
        p += 13 + nlen
        start, props = p, []
        for _ in range(nprops):
            value, p = prop(p)
            props.append(value)
        assert p - start == plen
        children = None
        if p < end:
            children = []
            while True:
                child, p = node(p)
                if child is None:
                    break
                children.append(child)
        assert p == end, name
        return (name, props, children), p

    p, top = 27, []
    while True:
        item, p = node(p)
        if item is None:
            return top
        top.append(item)


def test_encoder_round_trips_every_type_through_an_independent_reader():
    big = np.linspace(-1.0, 1.0, 300)
    tree = [
        Node("Header", [("Y", -3), True, 7, ("F", 0.5), 2.25, ("L", -(2 ** 40)), "héllo", b"\x00\x01raw"],
             children=[Node("Inner", [np.arange(5, dtype=np.int32)], children=[Node("Deep", [1])])]),
        Node("Arrays", [big, big.astype(np.float32), np.arange(64, dtype=np.int64), np.array([1, 0, 1], bool),
                        np.arange(3, dtype=np.int32)]),
        Node("Empty"),
        Node("Scope", ["x"], children=[]),
    ]
    back = read_fbx(encode(tree))
    assert [n[0] for n in back] == ["Header", "Arrays", "Empty", "Scope"]
    header = back[0]
    assert header[1][:7] == [("Y", -3), ("C", True), ("I", 7), ("F", 0.5), ("D", 2.25), ("L", -(2 ** 40)),
                             ("S", "héllo")]
    assert header[1][7] == ("R", b"\x00\x01raw")
    inner = header[2][0]
    assert inner[0] == "Inner" and inner[1][0][0] == "i" and list(inner[1][0][1]) == [0, 1, 2, 3, 4]
    assert inner[2] == [("Deep", [("I", 1)], None)]
    codes = [(p[0], p[2]) for p in back[1][1]]
    assert codes == [("d", 1), ("f", 1), ("l", 1), ("b", 0), ("i", 0)]  # large arrays zlib-compressed
    np.testing.assert_array_equal(back[1][1][0][1], big)
    np.testing.assert_array_equal(back[1][1][1][1], big.astype(np.float32))
    np.testing.assert_array_equal(back[1][1][3][1], [1, 0, 1])
    assert back[2] == ("Empty", [], []) and back[3] == ("Scope", [("S", "x")], [])
