"""model.keypoint_definition: the torso keypoints moved along the body's own axis, against
hand-placed joints, and world_eval's 2D built from them against a projection done here."""

from __future__ import annotations

import numpy as np
import pytest

from model import skeleton as S
from model.keypoint_definition import TorsoOffsets, move_torso_points

J = S.JOINT_INDEX


def _standing(torso_axis: np.ndarray, length: float = 0.5) -> np.ndarray:
    """17 joints with the root at the origin and the thorax `length` along `torso_axis`; every
    other joint at a distinct point so that a stray move shows."""
    rng = np.random.default_rng(0)
    joints = rng.normal(size=(S.NUM_JOINTS, 3))
    axis = torso_axis / np.linalg.norm(torso_axis)
    joints[J["root"]] = 0.0
    joints[J["thorax"]] = length * axis
    joints[J["spine"]] = 0.5 * length * axis
    return joints


def test_zero_offsets_change_nothing():
    joints = _standing(np.array([0.0, 1.0, 0.0]))
    assert np.array_equal(move_torso_points(joints, TorsoOffsets()), joints)


def test_shoulders_move_along_the_torso_axis_by_a_share_of_its_length():
    axis = np.array([0.0, 0.6, 0.8])  # a torso leaning toward +Z, length 0.5 m
    joints = _standing(axis, 0.5)
    moved = move_torso_points(joints, TorsoOffsets(shoulders=0.1))
    step = 0.1 * 0.5 * axis  # 5 cm along the axis
    for name in ("thorax", "left_shoulder", "right_shoulder"):
        np.testing.assert_allclose(moved[J[name]] - joints[J[name]], step, atol=1e-12)
    np.testing.assert_allclose(moved[J["neck"]] - joints[J["neck"]], 0.38 * step, atol=1e-12)
    np.testing.assert_allclose(moved[J["spine"]] - joints[J["spine"]], 0.5 * step, atol=1e-12)
    untouched = [J[n] for n in ("root", "left_hip", "right_hip", "head", "left_knee", "right_ankle",
                                "left_elbow", "right_wrist")]
    np.testing.assert_array_equal(moved[untouched], joints[untouched])
    # The torso is 10 % longer and points the same way.
    torso = moved[J["thorax"]] - moved[J["root"]]
    assert np.linalg.norm(torso) == pytest.approx(0.55)
    np.testing.assert_allclose(torso / np.linalg.norm(torso), axis, atol=1e-12)


def test_hips_move_down_and_the_spine_stays_midway():
    joints = _standing(np.array([0.0, 1.0, 0.0]), 0.5)
    moved = move_torso_points(joints, TorsoOffsets(hips=-0.042))
    for name in ("root", "left_hip", "right_hip"):
        assert moved[J[name], 1] - joints[J[name], 1] == pytest.approx(-0.021)
    np.testing.assert_allclose(moved[J["thorax"]], joints[J["thorax"]])
    np.testing.assert_allclose(moved[J["spine"]], 0.5 * (moved[J["root"]] + moved[J["thorax"]]), atol=1e-12)


def test_each_frame_uses_its_own_axis():
    frames = np.stack([_standing(np.array([0.0, 1.0, 0.0])), _standing(np.array([1.0, 0.0, 0.0]))])
    moved = move_torso_points(frames, TorsoOffsets(shoulders=0.2))
    np.testing.assert_allclose(moved[0, J["thorax"]], [0.0, 0.6, 0.0])
    np.testing.assert_allclose(moved[1, J["thorax"]], [0.6, 0.0, 0.0])


def test_parse():
    assert TorsoOffsets.parse("0.1,-0.04") == TorsoOffsets(0.1, -0.04)
    with pytest.raises(ValueError, match="SHOULDERS,HIPS"):
        TorsoOffsets.parse("0.1")


def test_world_eval_projects_the_moved_joints_with_the_clip_camera():
    """`world_eval.with_torso_offsets` on a synthetic clip: its 2D is the moved 3D joints seen
    by the same camera (pinhole and focal error worked out here), and only torso points move."""
    import torch

    from model import camera as C
    from model.sampler import Sampler, SamplerConfig
    from model.synthetic import walking_library
    from model.world_eval import with_torso_offsets

    lib = walking_library(clips=1, frames=40, seed=3)
    sampler = Sampler(lib, SamplerConfig(own_skeleton_probability=1.0, camera=C.WIDE_CAMERAS), seed=5)
    batch = sampler.sample_clip(lib.clips[0], clean=True)
    moved_batch = with_torso_offsets(batch, TorsoOffsets(0.1, -0.05))
    cam = (batch.positions + batch.true_root()[:, :, None]).numpy().astype(np.float64)
    moved = move_torso_points(cam, TorsoOffsets(0.1, -0.05))
    expected = moved[..., :2] / -moved[..., 2:3] * batch.focal_scale.numpy()[:, None, None, None]
    np.testing.assert_allclose(moved_batch.uv.numpy(), expected, atol=1e-6)
    changed = np.abs((moved_batch.uv - batch.uv).numpy()).max(axis=(0, 1, 3)) > 1e-7
    assert set(np.nonzero(changed)[0]) == {J[n] for n in ("root", "right_hip", "left_hip", "spine", "thorax", "neck",
                                                         "left_shoulder", "right_shoulder")}
    assert torch.equal(moved_batch.positions, batch.positions)  # the targets stay the mocap's
