"""GLB export (binary glTF 2.0 via pygltflib): a skinned stick figure whose armature is the
17-joint skeleton, animated by root translation and per-joint rotations.

Layout:
- Nodes 0..16 are the joints (node index = joint index, names `skeleton.EXPORT_NAMES`, end
  effectors included as leaf nodes), parented like `skeleton.PARENTS`; rest translation = T-pose
  offset in metres (glTF's unit), rest rotation identity, so the bind pose is the T-pose.
- A skin lists those nodes with inverse bind matrices of the T-pose, and node 17 ("Body") holds
  a minimal mesh bound to it: one thin tetrahedron per bone, rigidly weighted to the bone's
  parent joint. Importers such as Unreal's and Unity's only build a skeleton for a skinned mesh,
  and the sticks make the motion visible in any viewer.
- One animation: the root's translation plus every joint's rotation, LINEAR, time = frame / fps
  seconds, computed in float64 and stored as the nearest float32, so `time * fps` is a whole
  frame number to within 1e-5 frames: an importer set to the clip's rate puts every key on a
  frame. glTF has no frame rate, so the animation's `extras` carry `{"fps", "frames"}`, and
  importers with a rate of their own resample: Blender imports at its scene rate (24 fps by
  default), keys then land between frames (0, 0.8, 1.6, ... for 30 fps) at the right seconds;
  set the scene to the clip's rate before importing to get one key per frame (README).
  glTF quaternions are (x, y, z, w); signs are made continuous so slerp takes the short way.
- One buffer, every bufferView 4-byte aligned.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib as G

from model import quaternion as Q
from model import skeleton as S
from model.motion import Motion
from motionet_cli import __version__
from model.atomic import write_bytes_atomic

MESH_NODE = S.NUM_JOINTS  # index of the skinned-mesh node, after the 17 joint nodes
_STICK_WIDTH = 0.08  # tetrahedron base half-width as a fraction of the bone length


class _Blob:
    """Accumulates arrays into one little-endian binary buffer with 4-byte-aligned views."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[G.BufferView] = []
        self.accessors: list[G.Accessor] = []

    def add(self, array: np.ndarray, component: int, kind: str, target: int | None = None,
            bounds: bool = False) -> int:
        """Append `array` (rows = elements) and return its accessor index."""
        dtype = {G.FLOAT: "<f4", G.UNSIGNED_SHORT: "<u2", G.UNSIGNED_BYTE: "u1"}[component]
        arr = np.ascontiguousarray(array, dtype=dtype)
        raw = arr.tobytes()
        self.views.append(G.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(raw),
                                       target=target))
        self.data += raw + b"\0" * (-len(raw) % 4)
        count = arr.shape[0]
        accessor = G.Accessor(bufferView=len(self.views) - 1, componentType=component, count=count,
                              type=kind)
        if bounds:  # required for POSITION and animation inputs
            flat = arr.reshape(count, -1).astype(np.float64)
            accessor.min = [float(v) for v in flat.min(axis=0)]
            accessor.max = [float(v) for v in flat.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1


def _stick_mesh(tpose: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bind-pose stick figure: vertices `(V, 3)` m, owning joint per vertex `(V,)`, triangles `(F, 3)`.

    Each bone parent->child becomes a tetrahedron: apex at the child joint, a small triangular
    base around the parent joint; all four vertices follow the parent joint's rotation.
    """
    verts, owners, faces = [], [], []
    for c in range(1, S.NUM_JOINTS):
        p = S.PARENTS[c]
        bone = offsets[c]
        length = float(np.linalg.norm(bone))
        if length < 1e-9:
            continue
        axis = bone / length
        helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        u = np.cross(axis, helper)
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        r = _STICK_WIDTH * length
        angles = 2.0 * np.pi * np.arange(3) / 3.0
        corners = [tpose[c]] + [tpose[p] + r * (np.cos(a) * u + np.sin(a) * v) for a in angles]
        centre = np.mean(corners, axis=0)
        k = len(verts)
        for tri in ((0, 1, 2), (0, 2, 3), (0, 3, 1), (1, 3, 2)):
            a, b, d = (corners[i] for i in tri)
            outward = np.dot(np.cross(b - a, d - a), (a + b + d) / 3.0 - centre) > 0
            faces.append(tuple(k + i for i in (tri if outward else tri[::-1])))  # CCW seen from outside
        verts += corners
        owners += [p] * 4
    return np.array(verts), np.array(owners), np.array(faces)


def build_gltf(motion: Motion) -> G.GLTF2:
    """The glTF document for `motion` with its binary blob attached (pure, no I/O)."""
    bones = np.asarray(motion.bones, dtype=np.float64)
    offsets = S.tpose_offsets(bones)  # (17, 3) m
    tpose = S.tpose_positions(bones)  # (17, 3) m
    blob = _Blob()

    nodes = []
    for j in range(S.NUM_JOINTS):
        node = G.Node(name=S.EXPORT_NAMES[j], children=list(S.CHILDREN[j]))
        node.translation = [float(v) for v in offsets[j]]
        nodes.append(node)

    # Skin: the bind pose is the T-pose, where every joint's global transform is a translation.
    ibm = np.tile(np.eye(4), (S.NUM_JOINTS, 1, 1))
    ibm[:, :3, 3] = -tpose
    ibm_accessor = blob.add(np.transpose(ibm, (0, 2, 1)).reshape(S.NUM_JOINTS, 16),  # column-major
                            G.FLOAT, G.MAT4)
    skin = G.Skin(name="Armature", joints=list(range(S.NUM_JOINTS)), skeleton=0,
                  inverseBindMatrices=ibm_accessor)

    verts, owners, faces = _stick_mesh(tpose, offsets)
    joints = np.zeros((len(verts), 4), dtype=np.uint8)
    joints[:, 0] = owners
    weights = np.zeros((len(verts), 4))
    weights[:, 0] = 1.0
    attributes = G.Attributes(
        POSITION=blob.add(verts, G.FLOAT, G.VEC3, G.ARRAY_BUFFER, bounds=True),
        JOINTS_0=blob.add(joints, G.UNSIGNED_BYTE, G.VEC4, G.ARRAY_BUFFER),
        WEIGHTS_0=blob.add(weights, G.FLOAT, G.VEC4, G.ARRAY_BUFFER),
    )
    indices = blob.add(faces.reshape(-1), G.UNSIGNED_SHORT, G.SCALAR, G.ELEMENT_ARRAY_BUFFER)
    mesh = G.Mesh(name="Body", primitives=[G.Primitive(attributes=attributes, indices=indices,
                                                       mode=G.TRIANGLES)])
    nodes.append(G.Node(name="Body", mesh=0, skin=0))

    animations = []
    T = motion.num_frames
    if T > 0:
        times = blob.add(np.arange(T) / float(motion.fps), G.FLOAT, G.SCALAR, bounds=True)
        samplers = [G.AnimationSampler(input=times, interpolation=G.ANIM_LINEAR,
                                       output=blob.add(motion.root_positions, G.FLOAT, G.VEC3))]
        channels = [G.AnimationChannel(sampler=0, target=G.AnimationChannelTarget(node=0,
                                                                                  path=G.TRANSLATION))]
        quats = Q.np_qcontinuous(Q.np_qnormalize(motion.rotations))  # (T, 17, 4) wxyz
        for j in range(S.NUM_JOINTS):
            xyzw = quats[:, j][:, [1, 2, 3, 0]]
            samplers.append(G.AnimationSampler(input=times, interpolation=G.ANIM_LINEAR,
                                               output=blob.add(xyzw, G.FLOAT, G.VEC4)))
            channels.append(G.AnimationChannel(sampler=len(samplers) - 1,
                                               target=G.AnimationChannelTarget(node=j, path=G.ROTATION)))
        animations.append(G.Animation(name="motion", samplers=samplers, channels=channels,
                                      extras={"fps": float(motion.fps), "frames": T}))

    gltf = G.GLTF2(
        asset=G.Asset(version="2.0", generator=f"motionet {__version__}"),
        scene=0,
        scenes=[G.Scene(name="Scene", nodes=[0, MESH_NODE])],
        nodes=nodes,
        meshes=[mesh],
        skins=[skin],
        animations=animations,
        accessors=blob.accessors,
        bufferViews=blob.views,
        buffers=[G.Buffer(byteLength=len(blob.data))],
    )
    gltf.set_binary_blob(bytes(blob.data))
    return gltf


def glb_bytes(motion: Motion) -> bytes:
    """The binary GLB file for `motion`."""
    return b"".join(build_gltf(motion).save_to_bytes())


def write_glb(motion: Motion, path: str | Path) -> None:
    """Write `motion` as a binary glTF (.glb) at `path` (atomically), metres, Y up.

    Raises ValueError for a Motion with NaN/Inf (nothing is written).
    """
    motion.check_finite()
    write_bytes_atomic(Path(path), glb_bytes(motion))
