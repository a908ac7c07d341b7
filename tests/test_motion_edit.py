"""Export options (`model.motion_edit`: trim, resample, in place, T-pose frame), checked on what
independent readers see in the written files: bvhio for BVH (its own hierarchy and Euler maths),
pygltflib for the GLB's sampler times, and the real CLI with the fake network (test_cli_fakes)
for the options, the summary and the one-line errors."""

from __future__ import annotations

import math
from pathlib import Path

import bvhio
import numpy as np
import pygltflib
import pytest
from scipy.spatial.transform import Rotation
from test_cli_fakes import FakePredictor, install_fake_video_stack, write_fake_video, write_openpose_folder

from model import quaternion as Q
from model import skeleton as S
from model.motion import Motion
from model.motion_edit import (
    ExportEdits, apply_edits, check_edits, in_place, prepend_tpose, resample, standing_root_height, trim,
)
from motionet_cli.app import main
from motionet_cli.export import write_bvh, write_glb

BONES = np.array([0.11, 0.44, 0.41, 0.24, 0.26, 0.11, 0.19, 0.17, 0.29, 0.25])  # m


def make_motion(T: int = 31, fps: float = 30.0, seed: int = 3) -> Motion:
    """Smoothly varying rotations (a random walk of small steps, so neighbouring frames are close
    and slerp is well defined) and a wandering root; identity at the end effectors."""
    rng = np.random.default_rng(seed)
    steps = Rotation.from_rotvec(rng.normal(scale=0.08, size=(T * S.NUM_JOINTS, 3))).as_rotvec().reshape(T, S.NUM_JOINTS, 3)
    start = Rotation.random(S.NUM_JOINTS, random_state=seed)
    rots = [start]
    for t in range(1, T):
        rots.append(Rotation.from_rotvec(steps[t]) * rots[-1])
    rot = np.stack([Q.from_scipy(r, (S.NUM_JOINTS,)) for r in rots])
    rot[:, list(S.END_EFFECTORS)] = [1.0, 0.0, 0.0, 0.0]
    root = np.cumsum(rng.normal(scale=0.03, size=(T, 3)), axis=0) + [0.3, 0.95, -0.2]
    contacts = (rng.uniform(size=(T, 2)) > 0.5).astype(float)
    return Motion(bones=BONES, rotations=rot, root_positions=root, contacts=contacts, fps=fps,
                  root_depth=np.linspace(4.0, 5.0, T))


def bvhio_read(path: Path, scale: float = 100.0) -> tuple[int, float, np.ndarray, np.ndarray]:
    """(frames, frame time s, joint world positions (T, 17, 3) m, rest-pose positions (17, 3) m),
    as bvhio evaluates the file, joints in EXPORT_NAMES order."""
    bvh = bvhio.readAsBvh(str(path))
    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    out = np.zeros((bvh.FrameCount, S.NUM_JOINTS, 3))
    for t in range(bvh.FrameCount):
        root.loadPose(t)
        out[t] = [list(joints[name].PositionWorld) for name in S.EXPORT_NAMES]
    root.loadRestPose()
    rest = np.array([list(joints[name].PositionWorld) for name in S.EXPORT_NAMES])
    return bvh.FrameCount, bvh.FrameTime, out / scale, rest / scale


def write_and_read(tmp_path: Path, motion: Motion, name: str):
    path = tmp_path / f"{name}.bvh"
    write_bvh(motion, path)
    return bvhio_read(path)


# ------------------------------------------------------------------------------ through bvhio


def test_trim_keeps_the_original_frames_in_the_half_open_range(tmp_path):
    motion = make_motion(T=31)
    _, _, full, _ = write_and_read(tmp_path, motion, "full")
    edited, report = apply_edits(motion, ExportEdits(start_s=0.2, end_s=0.7))
    frames, frame_time, got, _ = write_and_read(tmp_path, edited, "trim")
    # Frames whose time i / 30 lies in [0.2, 0.7): 6 .. 20 (0.7 s is frame 21, excluded).
    expected = [i for i in range(31) if 0.2 - 1e-9 <= i / 30 < 0.7 - 1e-9]
    assert frames == len(expected) == 15
    assert frame_time == pytest.approx(1 / 30, abs=1e-7)
    np.testing.assert_allclose(got, full[expected], atol=1e-4, rtol=0)
    assert (report.first_frame, report.last_frame) == (expected[0], expected[-1])


@pytest.mark.parametrize(("fps_out", "step_in", "step_out"), [(15.0, 2, 1), (60.0, 1, 2), (20.0, 3, 2)])
def test_resampling_matches_the_original_at_shared_instants(tmp_path, fps_out, step_in, step_out):
    """Every `step_in`-th input frame and every `step_out`-th output frame are the same instant:
    there the resampled file must reproduce the original joints."""
    motion = make_motion(T=31, fps=30.0)
    _, _, full, _ = write_and_read(tmp_path, motion, "full")
    edited, _ = apply_edits(motion, ExportEdits(fps=fps_out))
    frames, frame_time, got, _ = write_and_read(tmp_path, edited, f"at{fps_out:g}")
    span = 30 / 30.0  # seconds from the first to the last input frame (frame 30)
    assert frames == math.floor(span * fps_out + 1e-9) + 1  # every output instant within that span
    assert frame_time == pytest.approx(1 / fps_out, abs=1e-7)
    shared_in = np.arange(0, 31, step_in)
    shared_out = np.arange(0, frames, step_out)[: len(shared_in)]
    np.testing.assert_allclose(shared_out / fps_out, shared_in / 30.0, atol=1e-12)
    np.testing.assert_allclose(got[shared_out], full[shared_in], atol=1e-4, rtol=0)


def test_resampled_midpoints_are_the_normalised_quaternion_mean():
    """Half-way between two frames, slerp equals the normalised sum of the two (same
    hemisphere), an identity independent of scipy's Slerp; the root is the plain mean."""
    motion = make_motion(T=9)
    up = resample(motion, 60.0)
    assert up.num_frames == 17 and up.fps == 60.0
    a, b = motion.rotations[:-1], motion.rotations[1:]
    b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -b, b)
    mid = (a + b) / np.linalg.norm(a + b, axis=-1, keepdims=True)
    got = up.rotations[1::2]
    same = np.abs(np.sum(got * mid, axis=-1))  # |cos| of half the angle between them
    np.testing.assert_allclose(same, 1.0, atol=1e-9)
    np.testing.assert_allclose(up.root_positions[1::2], 0.5 * (motion.root_positions[:-1] + motion.root_positions[1:]), atol=1e-12)
    np.testing.assert_allclose(up.root_depth[1::2], 0.5 * (motion.root_depth[:-1] + motion.root_depth[1:]), atol=1e-12)
    # Contacts are per-frame decisions: each output frame takes the nearest input frame's.
    np.testing.assert_array_equal(up.contacts[::2], motion.contacts)
    assert set(np.unique(up.contacts)) <= {0.0, 1.0}


def test_in_place_holds_the_root_x_z_and_keeps_height_and_pose(tmp_path):
    motion = make_motion()
    _, _, full, _ = write_and_read(tmp_path, motion, "full")
    edited, report = apply_edits(motion, ExportEdits(in_place=True), on_floor=True)
    _, _, got, _ = write_and_read(tmp_path, edited, "in_place")
    hips = got[:, 0]
    np.testing.assert_allclose(hips[:, [0, 2]], 0.0, atol=1e-6)  # world X and Z at the origin
    np.testing.assert_allclose(hips[:, 1], full[:, 0, 1], atol=1e-6)  # the height is untouched
    # The body relative to the hips is the same: only the horizontal path is gone.
    np.testing.assert_allclose(got - got[:, :1], full - full[:, :1], atol=1e-4, rtol=0)
    assert report.in_place and "in place" in report.applied[0]
    # In camera space the first frame's X/Z is held instead of the origin.
    held = in_place(motion)
    np.testing.assert_allclose(held.root_positions[:, [0, 2]], np.tile(motion.root_positions[0, [0, 2]], (motion.num_frames, 1)))


def test_tpose_frame_is_the_rest_pose_standing_on_the_floor(tmp_path):
    motion = make_motion()
    _, _, full, _ = write_and_read(tmp_path, motion, "full")
    edited, report = apply_edits(motion, ExportEdits(tpose_frame=True), on_floor=True)
    frames, _, got, rest = write_and_read(tmp_path, edited, "tpose")
    assert frames == motion.num_frames + 1 and report.frames_out == frames
    # Frame 0 is bvhio's rest pose (the file's OFFSETs) moved to the frame's root position.
    np.testing.assert_allclose(got[0] - got[0, 0], rest - rest[0], atol=1e-6)
    # ... standing on the floor: the ankle centres at ANKLE_HEIGHT_FRACTION * stature above y = 0.
    ankles = got[0, [S.JOINT_INDEX["right_ankle"], S.JOINT_INDEX["left_ankle"]], 1]
    np.testing.assert_allclose(ankles, S.ANKLE_HEIGHT_FRACTION * S.stature(BONES), atol=1e-6)
    assert standing_root_height(BONES) == pytest.approx(got[0, 0, 1], abs=1e-6)
    np.testing.assert_allclose(got[1:], full, atol=1e-4, rtol=0)  # the motion follows unchanged


def test_all_options_together_in_their_order(tmp_path):
    motion = make_motion(T=61)
    _, _, full, _ = write_and_read(tmp_path, motion, "full")
    edits = ExportEdits(start_s=0.5, end_s=1.5, fps=15.0, in_place=True, tpose_frame=True)
    edited, report = apply_edits(motion, edits, on_floor=True)
    frames, frame_time, got, rest = write_and_read(tmp_path, edited, "all")
    # Trim keeps frames 15..44 (30 frames, 0.967 s from first to last), 15 fps gives 15 instants.
    assert (report.first_frame, report.last_frame) == (15, 44)
    assert frames == 1 + 15 and frame_time == pytest.approx(1 / 15, abs=1e-7)
    np.testing.assert_allclose(got[0] - got[0, 0], rest - rest[0], atol=1e-6)
    np.testing.assert_allclose(got[1:, 0][:, [0, 2]], 0.0, atol=1e-6)
    shared = full[15:45:2]  # input frames 15, 17, ... are the output instants
    np.testing.assert_allclose(got[1:] - got[1:, :1], shared - shared[:, :1], atol=1e-4, rtol=0)
    np.testing.assert_allclose(got[1:, 0, 1], shared[:, 0, 1], atol=1e-6)
    assert len(report.applied) == 4


def test_no_options_is_the_identity():
    motion = make_motion()
    edited, report = apply_edits(motion, ExportEdits())
    assert edited is motion and report.applied == () and report.frames_out == motion.num_frames


@pytest.mark.parametrize(("edits", "duration", "message"), [
    (ExportEdits(start_s=2.0, end_s=1.0), None, "--start (2 s) must be before --end (1 s)"),
    (ExportEdits(start_s=1.0, end_s=1.0), None, "must be before --end"),
    (ExportEdits(start_s=-0.5), None, "--start must be 0 s or later"),
    (ExportEdits(end_s=0.0), None, "--end must be after 0 s"),
    (ExportEdits(fps=0.0), None, "--fps must be above 0"),
    (ExportEdits(fps=-24.0), None, "--fps must be above 0"),
    (ExportEdits(fps=float("nan")), None, "--fps must be a finite number"),
    (ExportEdits(fps=0.0, fps_option="--output-fps"), None, "--output-fps must be above 0"),
    (ExportEdits(start_s=8.0), 7.67, "--start 8 s is beyond the clip, which lasts 7.67 s"),
    (ExportEdits(end_s=9.0), 7.67, "--end 9 s is beyond the clip"),
])
def test_bad_values_are_one_line_errors(edits, duration, message):
    with pytest.raises(ValueError) as info:
        check_edits(edits, duration)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_range_between_two_frames_is_refused():
    motion = make_motion(T=10, fps=10.0)
    with pytest.raises(ValueError, match="holds no frame"):
        trim(motion, 0.31, 0.35)
    with pytest.raises(ValueError, match="needs at least one frame"):
        prepend_tpose(trim(motion, 0.0, 0.1).with_(rotations=np.zeros((0, 17, 4)), root_positions=np.zeros((0, 3)),
                                                    contacts=np.zeros((0, 2)), root_depth=None))


# --------------------------------------------------------------------------- GLB sampler times


@pytest.mark.parametrize(("fps", "edits"), [(30.0, ExportEdits()), (30.0, ExportEdits(fps=24.0)),
                                            (25.0, ExportEdits(tpose_frame=True))])
def test_glb_sampler_times_land_on_whole_frames(tmp_path, fps, edits):
    motion, _ = apply_edits(make_motion(T=31, fps=fps), edits)
    path = tmp_path / "clip.glb"
    write_glb(motion, path)
    gltf = pygltflib.GLTF2().load(str(path))
    blob = gltf.binary_blob()
    (anim,) = gltf.animations
    inputs = {s.input for s in anim.samplers}
    assert len(inputs) == 1  # one time line for every channel
    acc = gltf.accessors[inputs.pop()]
    view = gltf.bufferViews[acc.bufferView]
    times = np.frombuffer(blob[view.byteOffset + (acc.byteOffset or 0):][: acc.count * 4], dtype="<f4")
    assert acc.count == motion.num_frames
    frames = times.astype(np.float64) * motion.fps
    np.testing.assert_allclose(frames, np.arange(motion.num_frames), atol=1e-5, rtol=0)
    assert acc.max[0] == pytest.approx((motion.num_frames - 1) / motion.fps, abs=1e-6)
    assert anim.extras == {"fps": motion.fps, "frames": motion.num_frames}


# ------------------------------------------------------------------------- the CLI, end to end


def run(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(autouse=True)
def _wide_terminal(monkeypatch):
    monkeypatch.setenv("COLUMNS", "250")


def test_keypoints_options_reach_every_output(tmp_path, capsys, monkeypatch):
    install_fake_video_stack(monkeypatch, FakePredictor())
    folder = write_openpose_folder(tmp_path / "kp", 40)
    plain, edited = tmp_path / "plain.bvh", tmp_path / "edited.bvh"
    code, _, err = run(capsys, "keypoints", folder, "-o", plain, "--fps", "20", "--quiet")
    assert code == 0, err
    code, out, err = run(capsys, "keypoints", folder, "-o", edited, "-o", tmp_path / "edited.glb",
                         "-o", tmp_path / "edited.npz", "--fps", "20", "--start", "0.5", "--end", "1.5",
                         "--output-fps", "10", "--in-place", "--tpose-frame")
    assert code == 0, err
    _, _, full, _ = bvhio_read(plain)
    frames, frame_time, got, rest = bvhio_read(edited)
    # Trim keeps input frames 10..29 (20 fps), 10 fps keeps 10, 12, ..., 28, plus the T-pose.
    assert frames == 1 + 10 and frame_time == pytest.approx(0.1, abs=1e-7)
    np.testing.assert_allclose(got[0] - got[0, 0], rest - rest[0], atol=1e-6)
    np.testing.assert_allclose(got[1:, 0][:, [0, 2]], 0.0, atol=1e-6)
    shared = full[10:30:2]
    np.testing.assert_allclose(got[1:] - got[1:, :1], shared - shared[:, :1], atol=1e-4, rtol=0)
    with np.load(tmp_path / "edited.npz") as z:  # the same edit reached the NPZ ...
        assert z["rotations"].shape[0] == 11 and float(z["fps"]) == 10.0
        np.testing.assert_allclose(z["positions"], got, atol=1e-4, rtol=0)
    gltf = pygltflib.GLTF2().load(str(tmp_path / "edited.glb"))  # ... and the GLB
    assert gltf.animations[0].extras == {"fps": 10.0, "frames": 11}
    # The summary says where the root is and what was applied.
    assert "Hips (the root joint of every output); in place (--in-place): held at X = Z = 0" in out
    assert "trimmed to frames 10-29 (0.50-1.45 s)" in out
    assert "resampled 20 -> 10 fps (20 -> 10 frames)" in out and "T-pose frame 0 added" in out
    assert "11 at 10 fps (1.10 s)" in out and "20 in, 10 out" in out


def test_video_fps_resamples_and_the_summary_names_the_root(tmp_path, capsys, monkeypatch):
    install_fake_video_stack(monkeypatch, FakePredictor())
    clip = write_fake_video(tmp_path / "walk.mp4", 31)  # the fake video is 30 fps
    out_path = tmp_path / "walk.bvh"
    code, out, err = run(capsys, clip, "-o", out_path, "--fps", "15")
    assert code == 0, err
    frames, frame_time, _, _ = bvhio_read(out_path)
    assert frames == 16 and frame_time == pytest.approx(1 / 15, abs=1e-7)
    assert "Hips (the root joint of every output); carries the root motion" in out
    assert "30 in, 15 out" in out


@pytest.mark.parametrize(("args", "message"), [
    (["--start", "2", "--end", "1"], "--start (2 s) must be before --end (1 s)"),
    (["--fps", "0"], "--fps must be above 0"),
    (["--start", "5"], "--start 5 s is beyond the clip, which lasts 1.03 s"),
    (["--end", "3"], "--end 3 s is beyond the clip"),
])
def test_video_option_errors_are_one_line_before_any_work(tmp_path, capsys, monkeypatch, args, message):
    predictor = FakePredictor()
    install_fake_video_stack(monkeypatch, predictor)
    clip = write_fake_video(tmp_path / "walk.mp4", 31)
    code, _, err = run(capsys, "--quiet", clip, "-o", tmp_path / "walk.bvh", *args)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("motionet: error: ") and message in lines[0], err
    assert predictor.calls == [] and sorted(p.name for p in tmp_path.iterdir()) == ["walk.mp4"]


def test_keypoints_output_fps_error_names_its_option(tmp_path, capsys, monkeypatch):
    install_fake_video_stack(monkeypatch, FakePredictor())
    folder = write_openpose_folder(tmp_path / "kp", 5)
    code, _, err = run(capsys, "--quiet", "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30",
                       "--output-fps", "-1")
    assert code == 2 and "--output-fps must be above 0" in err and len(err.strip().splitlines()) == 1, err
    code, _, err = run(capsys, "--quiet", "keypoints", folder, "-o", tmp_path / "a.bvh", "--fps", "30",
                       "--start", "1")  # 5 frames at 30 fps last 0.17 s
    assert code == 2 and "--start 1 s is beyond the clip" in err and str(folder) in err, err


def test_preview_shows_the_whole_estimate_frame_for_frame_with_the_input(tmp_path, capsys, monkeypatch):
    """--preview lays the 3D skeleton beside the input frames, so it renders the estimate before
    the export options: every input frame, while the BVH holds only the trimmed, resampled clip."""
    import cv2

    install_fake_video_stack(monkeypatch, FakePredictor())
    folder = write_openpose_folder(tmp_path / "kp", 12)
    out, preview = tmp_path / "a.bvh", tmp_path / "check.mp4"
    code, _, err = run(capsys, "--quiet", "keypoints", folder, "-o", out, "--fps", "20", "--start", "0.2",
                       "--end", "0.5", "--output-fps", "10", "--preview", preview)
    assert code == 0, err
    assert bvhio_read(out)[0] == 3  # input frames 4, 6, 8 of 4..9
    cap = cv2.VideoCapture(str(preview))
    count = 0
    while cap.read()[0]:
        count += 1
    cap.release()
    assert count == 12
