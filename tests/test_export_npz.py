"""NPZ exporter: reload with numpy (no pickle) and compare every array; the JSON summary; the
positions array checked against known geometry (bone lengths, root); determinism even when the
clock moves between writes."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from model import quaternion as Q
from model import skeleton as S
from model.motion import Motion
from motionet_cli.export import write_npz

BONES = np.array([0.11, 0.44, 0.41, 0.24, 0.26, 0.11, 0.19, 0.17, 0.29, 0.25])  # m


def make_motion(T: int = 16, seed: int = 0, fps: float = 30.0, depth: bool = False) -> Motion:
    rng = np.random.default_rng(seed)
    rot = Q.from_scipy(Rotation.random(T * S.NUM_JOINTS, random_state=seed), (T, S.NUM_JOINTS))
    rot[:, list(S.END_EFFECTORS)] = [1.0, 0.0, 0.0, 0.0]
    root = np.cumsum(rng.normal(scale=0.05, size=(T, 3)), axis=0) + [0.2, 0.95, -0.4]
    return Motion(bones=BONES, rotations=rot, root_positions=root,
                  contacts=rng.uniform(size=(T, 2)), fps=fps,
                  root_depth=rng.uniform(5, 9, size=T) if depth else None)


def test_arrays_round_trip(tmp_path):
    motion = make_motion(depth=True)
    path = tmp_path / "clip.npz"
    write_npz(motion, path, extra={"confidence": np.linspace(0, 1, 16, dtype=np.float32)})
    with np.load(path, allow_pickle=False) as data:
        assert list(data.keys()) == ["bones", "bone_names", "rotations", "root_positions", "contacts",
                                     "fps", "joint_names", "parents", "positions", "root_depth",
                                     "confidence"]
        np.testing.assert_array_equal(data["bones"], BONES)
        assert list(data["bone_names"]) == list(S.BONE_NAMES)
        np.testing.assert_array_equal(data["rotations"], motion.rotations)  # (T, 17, 4) w, x, y, z
        np.testing.assert_array_equal(data["root_positions"], motion.root_positions)
        np.testing.assert_array_equal(data["contacts"], motion.contacts)
        assert data["fps"].shape == () and float(data["fps"]) == 30.0
        assert list(data["joint_names"]) == list(S.JOINT_NAMES)
        assert tuple(data["parents"]) == S.PARENTS
        np.testing.assert_array_equal(data["root_depth"], motion.root_depth)
        assert data["confidence"].dtype == np.float32 and data["confidence"][-1] == 1.0
        pos = data["positions"]
    # Known geometry: root at root_positions, every bone as long as the bone vector says.
    assert pos.shape == (16, S.NUM_JOINTS, 3)
    np.testing.assert_allclose(pos[:, 0], motion.root_positions, atol=1e-12)
    lengths = np.linalg.norm(pos[:, 1:] - pos[:, list(S.PARENTS[1:])], axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(S.per_joint_lengths(BONES)[1:], lengths.shape),
                               atol=1e-9)
    np.testing.assert_allclose(pos, motion.positions(), atol=1e-12)


def test_identity_pose_positions_are_the_tpose(tmp_path):
    T = 2
    motion = Motion(bones=BONES, rotations=Q.np_qidentity((T, S.NUM_JOINTS)),
                    root_positions=np.array([[0.0, 1.0, 0.0]] * T), contacts=np.zeros((T, 2)), fps=10.0)
    write_npz(motion, tmp_path / "rest.npz")
    with np.load(tmp_path / "rest.npz") as data:
        np.testing.assert_allclose(data["positions"][1], S.tpose_positions(BONES) + [0.0, 1.0, 0.0],
                                   atol=1e-12)
        assert "root_depth" not in data


def test_json_summary_beside_it(tmp_path):
    motion = make_motion(T=45, fps=15.0)
    write_npz(motion, tmp_path / "take.npz")
    summary_file = tmp_path / "take.json"
    assert summary_file.stat().st_size < 2048  # small
    summary = json.loads(summary_file.read_text())
    assert summary["frames"] == 45 and summary["fps"] == 15.0 and summary["duration"] == pytest.approx(3.0)
    assert summary["bone_lengths"] == pytest.approx(dict(zip(S.BONE_NAMES, BONES.tolist())), abs=1e-6)
    # Stature by hand: ankle->head joint of the T-pose, plus ankle height (3.9 % of stature) and
    # the head joint's distance below the top of the skull (5.1 %).
    ankle_to_head = BONES[1] + BONES[2] + BONES[3] + BONES[4] + BONES[5] + BONES[6]
    assert summary["stature"] == pytest.approx(ankle_to_head / (1 - 0.039 - 0.051), abs=1e-6)
    assert summary["joint_names"] == list(S.JOINT_NAMES)


def test_same_motion_identical_bytes_even_when_the_clock_moves(tmp_path, monkeypatch):
    write_npz(make_motion(seed=4), tmp_path / "a.npz")
    real_time = time.time
    monkeypatch.setattr(time, "time", lambda: real_time() + 3 * 86400.0)  # zip would stamp a new date
    write_npz(make_motion(seed=4), tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()


def test_nan_or_clashing_extra_writes_nothing(tmp_path):
    motion = make_motion(T=4)
    bad = motion.contacts.copy()
    bad[1, 1] = np.nan
    with pytest.raises(ValueError):
        write_npz(motion.with_(contacts=bad), tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="positions"):
        write_npz(motion, tmp_path / "bad.npz", extra={"positions": np.zeros(3)})
    with pytest.raises(ValueError):
        write_npz(motion, tmp_path / "bad.npz", extra={"objects": np.array([{}], dtype=object)})
    assert list(tmp_path.iterdir()) == []  # no npz, no json, no temp files


def test_overwrite_leaves_only_the_two_files(tmp_path):
    (tmp_path / "clip.npz").write_bytes(b"old")
    write_npz(make_motion(T=3), tmp_path / "clip.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.json", "clip.npz"]
    with np.load(tmp_path / "clip.npz") as data:
        assert data["rotations"].shape == (3, S.NUM_JOINTS, 4)


def test_world_alignment_is_kept_in_the_json_and_the_arrays(tmp_path):
    """How the world frame was found travels with the motion: which evidence set up, the
    estimated pitch and roll, and the gravity vector itself as an array."""
    from dataclasses import replace

    from model.gravity import GravityEstimate
    from model.postprocess.world import WorldAlignment

    up = np.array([0.0, np.cos(np.deg2rad(20.0)), np.sin(np.deg2rad(20.0))])
    align = replace(WorldAlignment.identity(), ground_method="gravity", gravity=GravityEstimate.from_up(up),
                    contact_frames_used=7)
    write_npz(make_motion(), tmp_path / "m.npz", world=align.to_dict())
    meta = json.loads((tmp_path / "m.json").read_text())
    assert meta["world"]["up_from"] == "gravity" and meta["world"]["contact_samples_used"] == 7
    assert meta["world"]["gravity"]["pitch_deg"] == pytest.approx(20.0, abs=1e-3)
    assert meta["world"]["gravity"]["roll_deg"] == pytest.approx(0.0, abs=1e-3)
    with np.load(tmp_path / "m.npz") as z:
        np.testing.assert_allclose(z["gravity_up_camera"], up, atol=1e-6)
