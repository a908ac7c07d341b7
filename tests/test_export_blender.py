"""Import the exported BVH and GLB in Blender (a real DCC importer, run as a separate process in
background mode) and compare the armature's bone heads with the Motion's joint positions.
Skipped when `blender` is not on PATH.

Blender's importers convert Y-up to its Z-up world: (x, y, z) -> (x, -z, y).
Debian's Blender 3.4 needs two shims inside its own Python (patched in the script, never on disk):
the BVH importer opens files with mode 'rU' (invalid in Python 3.11) and the glTF importer uses
`numpy.bool` (removed in numpy 1.24).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from blender_shims import BLENDER_PREAMBLE

from model import quaternion as Q
from model import skeleton as S
from model.motion import Motion
from motionet_cli.export import write_bvh, write_glb

BLENDER = shutil.which("blender")
pytestmark = pytest.mark.skipif(BLENDER is None, reason="blender is not installed")

BONES = np.array([0.11, 0.44, 0.41, 0.24, 0.26, 0.11, 0.19, 0.17, 0.29, 0.25])  # m
FPS = 30

SCRIPT = BLENDER_PREAMBLE + r'''src, out, kind, scale, frames, fps = sys.argv[sys.argv.index("--") + 1:]
frames, fps, scale = int(frames), int(fps), float(scale)
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps = fps
if kind == "bvh":
    bpy.ops.import_anim.bvh(filepath=src, global_scale=scale, frame_start=1, use_fps_scale=False,
                            rotate_mode="NATIVE", axis_forward="-Z", axis_up="Y")
    first = 1
else:
    bpy.ops.import_scene.gltf(filepath=src)
    first = 0
arm = [o for o in scene.objects if o.type == "ARMATURE"][0]
result = {"names": [b.name for b in arm.pose.bones], "frames": []}
for f in range(frames):
    scene.frame_set(first + f)
    result["frames"].append([list(arm.matrix_world @ pb.head) for pb in arm.pose.bones])
with _open(out, "w") as fh:
    json.dump(result, fh)
'''


def make_motion(T: int = 12, seed: int = 11) -> Motion:
    rng = np.random.default_rng(seed)
    rot = Q.from_scipy(Rotation.random(T * S.NUM_JOINTS, random_state=seed), (T, S.NUM_JOINTS))
    rot[:, list(S.END_EFFECTORS)] = [1.0, 0.0, 0.0, 0.0]
    root = np.cumsum(rng.normal(scale=0.05, size=(T, 3)), axis=0) + [0.2, 0.95, -0.4]
    return Motion(bones=BONES, rotations=rot, root_positions=root, contacts=np.zeros((T, 2)), fps=FPS)


def blender_bone_heads(tmp_path: Path, src: Path, kind: str, scale: float, frames: int) -> np.ndarray:
    """Bone head world positions `(frames, 17, 3)` in our Y-up frame, ordered like EXPORT_NAMES."""
    script = tmp_path / "import_in_blender.py"
    script.write_text(SCRIPT)
    out = tmp_path / f"{kind}.json"
    proc = subprocess.run(
        [BLENDER, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(script), "--",
         str(src), str(out), kind, str(scale), str(frames), str(FPS)],
        capture_output=True, text=True, timeout=120,
    )
    if not out.exists():
        if kind == "glb" and "numpy" in proc.stdout + proc.stderr:
            pytest.skip("Blender's glTF importer needs numpy in Blender's Python")
        pytest.fail(f"Blender import failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    result = json.loads(out.read_text())
    order = [result["names"].index(name) for name in S.EXPORT_NAMES]
    heads = np.array(result["frames"])[:, order]
    return np.stack([heads[..., 0], heads[..., 2], -heads[..., 1]], axis=-1)


@pytest.mark.parametrize(("units", "order"), [("cm", "ZXY"), ("m", "YXZ")])
def test_blender_bvh_import_matches(tmp_path, units, order):
    motion = make_motion()
    path = tmp_path / "clip.bvh"
    write_bvh(motion, path, units=units, rotation_order=order)
    heads = blender_bone_heads(tmp_path, path, "bvh", 0.01 if units == "cm" else 1.0, motion.num_frames)
    np.testing.assert_allclose(heads, motion.positions(), atol=1e-4, rtol=0)


def test_blender_glb_import_matches(tmp_path):
    motion = make_motion(seed=12)
    path = tmp_path / "clip.glb"
    write_glb(motion, path)
    heads = blender_bone_heads(tmp_path, path, "glb", 1.0, motion.num_frames)
    np.testing.assert_allclose(heads, motion.positions(), atol=1e-4, rtol=0)
