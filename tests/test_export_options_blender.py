"""The export options and the GLB's frame timing as Blender (a real DCC importer, run as a
separate process in background mode) sees them. Skipped when `blender` is not on PATH.

- BVH with --fps 60 --in-place --tpose-frame, imported with the settings the README gives
  (scale 0.01, Forward -Z, Up Y, Update Scene FPS/Duration): the scene takes exactly 60 fps,
  one key per frame from frame 1, frame 1 is the rest pose, the hips stay on the spot.
- GLB: Blender's glTF importer converts sampler seconds to frames at the scene's rate, so a
  30 fps clip has one key per frame at 30 fps and keys 0.8 frames apart at the default 24.

Blender's Z-up world is (x, y, z)_ours -> (x, -z, y). The shims are those of
tests/test_export_blender.py (Debian's Blender 3.4 with Python 3.11 and numpy >= 1.24).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from blender_shims import BLENDER_PREAMBLE
from test_motion_edit import make_motion

from model import skeleton as S
from model.motion_edit import ExportEdits, apply_edits
from motionet_cli.export import write_bvh, write_glb

BLENDER = shutil.which("blender")
pytestmark = pytest.mark.skipif(BLENDER is None, reason="blender is not installed")

SCRIPT = BLENDER_PREAMBLE + r'''src, out, kind, scene_fps = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps = int(scene_fps)
if kind == "bvh":
    bpy.ops.import_anim.bvh(filepath=src, global_scale=0.01, axis_forward="-Z", axis_up="Y",
                            update_scene_fps=True, update_scene_duration=True)
else:
    bpy.ops.import_scene.gltf(filepath=src)
arm = [o for o in scene.objects if o.type == "ARMATURE"][0]
action = arm.animation_data.action
keys = sorted({k.co.x for fc in action.fcurves for k in fc.keyframe_points})
result = {"fps": scene.render.fps / scene.render.fps_base, "frame_start": scene.frame_start,
          "frame_end": scene.frame_end, "keys": keys, "names": [b.name for b in arm.pose.bones],
          "frames": []}
if kind == "bvh":
    for f in range(round(keys[0]), round(keys[-1]) + 1):
        scene.frame_set(f)
        result["frames"].append([list(arm.matrix_world @ pb.head) for pb in arm.pose.bones])
with _open(out, "w") as fh:
    json.dump(result, fh)
'''


def blender_import(tmp_path: Path, src: Path, kind: str, scene_fps: int) -> dict:
    script = tmp_path / "import_in_blender.py"
    script.write_text(SCRIPT)
    out = tmp_path / f"{src.stem}_{scene_fps}.json"
    proc = subprocess.run(
        [BLENDER, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(script), "--",
         str(src), str(out), kind, str(scene_fps)],
        capture_output=True, text=True, timeout=180,
    )
    if not out.exists():
        if kind == "glb" and "numpy" in proc.stdout + proc.stderr:
            pytest.skip("Blender's glTF importer needs numpy in Blender's Python")
        pytest.fail(f"Blender import failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return json.loads(out.read_text())


def test_blender_bvh_with_options_takes_the_rate_range_and_rest_pose(tmp_path):
    motion = make_motion(T=31, fps=30.0)
    edited, _ = apply_edits(motion, ExportEdits(fps=60.0, in_place=True, tpose_frame=True), on_floor=True)
    assert edited.num_frames == 1 + 61
    path = tmp_path / "cycle.bvh"
    write_bvh(edited, path)
    got = blender_import(tmp_path, path, "bvh", scene_fps=24)
    assert got["fps"] == 60  # from the file's Frame Time, with Update Scene FPS
    # One key per frame from frame 1 (the importer's default start); Update Scene Duration only
    # ever extends the scene (250 frames in the factory settings), so the range is the action's.
    np.testing.assert_allclose(got["keys"], np.arange(1, edited.num_frames + 1), atol=1e-6)
    assert got["frame_end"] >= edited.num_frames
    order = [got["names"].index(name) for name in S.EXPORT_NAMES]
    heads = np.array(got["frames"])[:, order]
    heads = np.stack([heads[..., 0], heads[..., 2], -heads[..., 1]], axis=-1)  # back to Y-up
    np.testing.assert_allclose(heads, edited.positions(), atol=1e-4, rtol=0)
    # Frame 1 is the T-pose (the skeleton's own rest pose), feet on the floor.
    rest = S.tpose_positions(motion.bones)
    np.testing.assert_allclose(heads[0] - heads[0, 0], rest, atol=1e-4)
    ankle = heads[0, S.JOINT_INDEX["right_ankle"], 1]
    assert ankle == pytest.approx(S.ANKLE_HEIGHT_FRACTION * S.stature(motion.bones), abs=1e-4)
    # In place: the hips never leave X = Z = 0, while their height follows the original.
    np.testing.assert_allclose(heads[:, 0][:, [0, 2]], 0.0, atol=1e-5)
    np.testing.assert_allclose(heads[1::2, 0, 1], motion.root_positions[:, 1], atol=1e-5)


@pytest.mark.parametrize(("scene_fps", "step"), [(30, 1.0), (24, 0.8)])
def test_blender_glb_keys_are_seconds_at_the_scene_rate(tmp_path, scene_fps, step):
    motion = make_motion(T=31, fps=30.0)
    path = tmp_path / "clip.glb"
    write_glb(motion, path)
    got = blender_import(tmp_path, path, "glb", scene_fps=scene_fps)
    keys = np.array(got["keys"])
    assert len(keys) == motion.num_frames
    np.testing.assert_allclose(keys, np.arange(motion.num_frames) * step, atol=1e-3)
    # Either way the last key is at the clip's last instant, 1 s: the timing is right in seconds.
    assert keys[-1] / scene_fps == pytest.approx((motion.num_frames - 1) / motion.fps, abs=1e-4)
