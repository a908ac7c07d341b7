"""A mocap folder in the wild: mixed rig conventions, a few bad files, a user's joint map.

`build_library` and `motionet train` / `evaluate` skip what cannot be used and name it with its
reason, refuse only when nothing is left (or on the first bad file with --strict); `motionet rig`
reports a mapping and writes its check image. Files are synthetic (model/synthetic_rigs.py), so
everything runs without ../shared; the end-to-end keypoints step uses the shared OpenPose example.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from model.errors import InputError
from model.library import build_library
from motionet_cli.app import main
from model.synthetic_rigs import CONVENTIONS, canonical_motion, write_rig

MIXED = ("cmu_bvh", "bandai_namco", "unreal", "mixamo7_x2")


def _folder(tmp_path: Path, bad: bool = True, frames: int = 90) -> Path:
    """Four conventions at 30 fps (one clip each), and with `bad` four unusable files."""
    folder = tmp_path / "mocap"
    folder.mkdir()
    for k, name in enumerate(MIXED):
        motion = canonical_motion(frames, seed=k)
        (folder / f"{name}.bvh").write_bytes(write_rig(CONVENTIONS[name], motion, fps=30.0, frame_time=None).encode())
    if bad:
        text = write_rig(CONVENTIONS["xsens_mvn"], canonical_motion(frames, seed=9), fps=30.0)
        head, motion = text.split("MOTION\n", 1)
        lines = motion.splitlines()
        values = lines[5].split()
        values[7] = "nan"
        lines[5] = " ".join(values)
        (folder / "has_nan.bvh").write_text(head + "MOTION\n" + "\n".join(lines) + "\n")
        (folder / "truncated.bvh").write_text(text[: len(text) // 2])
        (folder / "robot.bvh").write_text(
            "HIERARCHY\nROOT Base\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
            " JOINT Arm\n {\n  OFFSET 0 50 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 40 0\n  }\n }\n}\n"
            "MOTION\nFrames: 60\nFrame Time: 0.0333333\n" + "0 0 0 0 0 0 0 0 0\n" * 60)
        (folder / "empty.bvh").write_text("")
    return folder


def test_a_folder_with_bad_files_keeps_the_good_ones_and_names_the_bad(tmp_path):
    library = build_library([_folder(tmp_path)])
    assert sorted(c.name for c in library.clips) == sorted(MIXED)
    reasons = {s.path.name: s.reason for s in library.skipped}
    assert set(reasons) == {"has_nan.bvh", "truncated.bvh", "robot.bvh", "empty.bvh"}
    assert "not a finite number" in reasons["has_nan.bvh"]
    assert "not a humanoid" in reasons["robot.bvh"] and "leg chains" in reasons["robot.bvh"]
    assert all("\n" not in r for r in reasons.values())
    # every convention became a library clip of the same human: bone vectors agree across rigs,
    # and the x2 character is that human at 1.70 m
    from model import skeleton as S

    # (the rigid bones: the clips move differently, so torso medians differ)
    rigid = [S.BONE_NAMES.index(n) for n in ("hip", "upper_leg", "lower_leg", "head", "upper_arm", "forearm")]
    bones = {c.name: c.bones.astype(np.float64) for c in library.clips}
    big = bones.pop("mixamo7_x2")
    assert np.ptp(np.stack(list(bones.values()))[:, rigid], axis=0).max() < 1e-5
    human = bones["unreal"]
    assert S.stature(big) == pytest.approx(1.7, rel=2e-3)  # its stature medians are its own motion's
    np.testing.assert_allclose(big[rigid], human[rigid] * 1.7 / S.stature(human), rtol=2e-3)


def test_strict_refuses_on_the_first_bad_file_and_an_all_bad_folder_is_refused(tmp_path):
    folder = _folder(tmp_path)
    with pytest.raises(InputError) as info:
        build_library([folder], strict=True)
    assert Path(info.value.path).name in {"empty.bvh", "has_nan.bvh"}  # sorted: the first bad one
    for good in MIXED:
        (folder / f"{good}.bvh").unlink()
    with pytest.raises(InputError, match="no usable mocap: all 4 files were skipped"):
        build_library([folder])


def test_cache_key_follows_the_joint_map(tmp_path):
    """A joint map changes the mapping, so a clip cached without it is not reused; a map naming a
    joint a rig lacks skips that file with the name in its reason."""
    from model.mocap.rig_mapper import JointMap

    folder = _folder(tmp_path, bad=False)
    cache = tmp_path / "cache"
    plain = {c.name: c for c in build_library([folder], cache_dir=cache).clips}
    remapped = build_library([folder], cache_dir=cache, joint_map=JointMap({"left_wrist": "LeftForeArm"}))
    (clip,) = remapped.clips  # only the Mixamo rig has a LeftForeArm (namespace ignored)
    assert clip.name == "mixamo7_x2"
    forearm = list(__import__("model.skeleton", fromlist=["BONE_NAMES"]).BONE_NAMES).index("forearm")
    # the left wrist now sits on the elbow: the L/R-averaged forearm is half as long
    assert clip.bones[forearm] == pytest.approx(0.5 * plain["mixamo7_x2"].bones[forearm], rel=1e-4)
    assert {s.path.name for s in remapped.skipped} == {"cmu_bvh.bvh", "bandai_namco.bvh", "unreal.bvh"}
    assert all("'LeftForeArm'" in s.reason for s in remapped.skipped)


def run(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_rig_command_prints_the_mapping_and_writes_a_check_image(tmp_path, capsys):
    folder = _folder(tmp_path, bad=False)
    png = tmp_path / "check.png"
    code, out, err = run(capsys, "rig", folder / "mixamo7_x2.bvh", "-o", png)
    assert code == 0, err
    assert "units cm (inferred from stature)" in out and "up axis +Y" in out
    assert "character scaled x2.05" in out
    assert "left_shoulder   mixamorig7:LeftArm" in out and "30 fps" in out and "90 frames" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    code, out, err = run(capsys, "rig", folder / "unreal.bvh")
    assert code == 0 and "up axis +Z" in out and "thigh_l" in out


def test_rig_command_marks_estimates_and_joint_map_entries(tmp_path, capsys):
    conv = CONVENTIONS["smpl"]
    bvh = tmp_path / "smpl.bvh"
    bvh.write_text(write_rig(conv, canonical_motion(30)))
    jm = tmp_path / "map.toml"
    jm.write_text('[joints]\nleft_wrist = "L_Elbow"\n')
    code, out, err = run(capsys, "rig", bvh, "--joint-map", jm)
    assert code == 0, err
    assert "head            (estimated: neck axis extended" in out and "[estimated]" in out
    assert "left_wrist      L_Elbow  [from joint map]" in out


@pytest.mark.parametrize("args,expected", [
    (["--joint-map", "nope.toml"], "cannot read joint map"),
    (["-o", "check.jpg"], "must be a .png"),
])
def test_rig_command_errors_are_one_line(tmp_path, capsys, args, expected):
    bvh = tmp_path / "x.bvh"
    bvh.write_text(write_rig(CONVENTIONS["rigify"], canonical_motion(5)))
    args = [str(tmp_path / a) if a.endswith((".toml", ".jpg")) else a for a in args]
    code, out, err = run(capsys, "rig", bvh, *args)
    assert code == 2 and expected in err and err.count("\n") == 1


def test_rig_command_on_a_robot_names_what_is_missing(tmp_path, capsys):
    folder = _folder(tmp_path)
    code, out, err = run(capsys, "rig", folder / "robot.bvh")
    assert code == 2 and "robot.bvh" in err and "not a humanoid" in err and err.count("\n") == 1


def test_train_refuses_a_bad_joint_map_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    code, out, err = run(capsys, "train", "--data", _folder(tmp_path, bad=False), "--val", tmp_path,
                         "--out", tmp_path / "run", "--joint-map", bad)
    assert code == 2 and "bad.json" in err and "not valid JSON" in err and err.count("\n") == 1


@pytest.mark.slow
def test_one_epoch_on_four_conventions_then_keypoints_run_end_to_end(tmp_path, shared_dir):
    """`motionet train` on a folder mixing four conventions and four bad files writes a
    checkpoint that `motionet keypoints ... --weights` runs on real OpenPose keypoints."""
    folder = _folder(tmp_path)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "motionet_cli.app"]
    train = subprocess.run(cmd + ["train", "--data", str(folder), "--val", str(folder), "--out", str(out),
                                  "--epochs", "1", "--steps-per-epoch", "2", "--batch-size", "2", "--channels", "16",
                                  "--stages", "1", "--threads", "1"], capture_output=True, text=True, timeout=600)
    assert train.returncode == 0, train.stderr
    for name in ("has_nan.bvh", "truncated.bvh", "robot.bvh", "empty.bvh"):
        assert f"skipped {folder / name}" in train.stderr.replace("\n", " ") or name in train.stderr
    checkpoint = out / "last.pt"
    assert checkpoint.is_file()
    bvh = tmp_path / "x.bvh"
    keypoints = subprocess.run(cmd + ["keypoints", str(shared_dir / "data/openpose/motionet_example_0"),
                                      "--weights", str(checkpoint), "-o", str(bvh), "--fps", "30", "--quiet"],
                               capture_output=True, text=True, timeout=600)
    assert keypoints.returncode == 0, keypoints.stderr
    assert bvh.read_text().startswith("HIERARCHY") and "Frames: 441" in bvh.read_text()


def test_evaluate_json_names_skipped_files_and_scores_each_clip(tmp_path, capsys):
    """The shipped weights on the mixed folder: every convention scored, bad files listed."""
    from model.inference import DEFAULT_WEIGHTS

    if not DEFAULT_WEIGHTS.exists():
        pytest.skip("no shipped weights")
    folder = _folder(tmp_path, frames=60)
    code, out, err = run(capsys, "evaluate", folder, "--json", "--threads", "1", "--no-refine")
    assert code == 0, err
    report = json.loads(out)
    assert sorted(c["name"] for c in report["per_clip"]) == sorted(MIXED)
    assert {Path(p).name for p, _ in report["skipped"]} == {"has_nan.bvh", "truncated.bvh", "robot.bvh", "empty.bvh"}
    assert all(np.isfinite(c["pmpjpe_clean_mm"]) for c in report["per_clip"])
    # Every clip here is 60 frames: all of them short (issue 20 asks for short clips apart).
    short = report["subsets_noisy"]["short_clips"]
    assert (short["clips"], short["frames"]) == (len(MIXED), report["frames"])
    assert short["pmpjpe_mm"] == pytest.approx(report["noisy"]["pmpjpe_mm"])
    assert report["subsets_noisy"]["long_clips"]["pmpjpe_mm"] is None
    world = report["world_clean"]  # the path through the room and the planted feet, beside the pose
    assert world["root_error_mm"] > 0 and world["root_accel_error_mm"] > 0 and world["foot_slide_truth_mm"] >= 0
    code, out, err = run(capsys, "evaluate", folder, "--per-clip", "--threads", "1", "--no-refine", "--strict")
    assert code == 2 and err.count("\n") == 1 and "empty.bvh" in err  # --strict: the first bad file
    for name in ("has_nan.bvh", "truncated.bvh", "robot.bvh", "empty.bvh"):
        (folder / name).unlink()
    code, out, err = run(capsys, "evaluate", folder, "--per-clip", "--threads", "1", "--no-refine")
    assert code == 0, err
    assert "short clips (<= 180 frames)" in out[out.index("by clip length and pose"):]
    assert "root path error (mm)" in out and "foot skating in contact (mm/frame)" in out
    table = out[out.index("P-MPJPE per clip"):]
    assert all(name in table for name in MIXED)


def test_evaluate_with_a_real_detectors_jitter_and_without_smoothing(tmp_path, capsys):
    """`--jitter 1` shakes the noisy column only (its P-MPJPE changes, the clean one does not)
    and says so in the JSON; `--no-smooth-keypoints` reads the 2D as it is."""
    from model.inference import DEFAULT_WEIGHTS

    if not DEFAULT_WEIGHTS.exists():
        pytest.skip("no shipped weights")
    folder = _folder(tmp_path, frames=60)
    args = ("evaluate", folder, "--json", "--threads", "1", "--no-refine", "--no-world")
    code, out, err = run(capsys, *args)
    assert code == 0, err
    plain = json.loads(out)
    assert plain["noisy_jitter"] == "" and plain["keypoint_window"] == 7
    code, out, err = run(capsys, *args, "--jitter", "1")
    assert code == 0, err
    shaken = json.loads(out)
    assert "detector_jitter.py" in shaken["noisy_jitter"]
    assert shaken["clean"]["pmpjpe_mm"] == plain["clean"]["pmpjpe_mm"]
    assert shaken["noisy"]["pmpjpe_mm"] != plain["noisy"]["pmpjpe_mm"]
    code, out, err = run(capsys, *args, "--no-smooth-keypoints")
    assert code == 0, err
    raw = json.loads(out)
    assert raw["keypoint_window"] == 0 and raw["clean"]["pmpjpe_mm"] != plain["clean"]["pmpjpe_mm"]
    code, out, err = run(capsys, *args, "--jitter", "-1")
    assert code == 2 and "--jitter" in err
