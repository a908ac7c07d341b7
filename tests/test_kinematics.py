"""Skeleton, quaternion and forward-kinematics core against hand-computed geometry and scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from model import kinematics as K
from model import quaternion as Q
from model import skeleton as S

BONES = np.array([0.1, 0.45, 0.42, 0.12, 0.13, 0.11, 0.2, 0.17, 0.3, 0.26])


def test_skeleton_tables_are_consistent():
    assert S.PARENTS == (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15)
    assert len(S.JOINT_NAMES) == len(S.EXPORT_NAMES) == 17
    assert S.END_EFFECTORS == (3, 6, 10, 13, 16)
    assert len(S.ROTATED_JOINTS) == 12
    # mirror is an involution that maps left names to right names
    for j, m in enumerate(S.MIRROR):
        assert S.MIRROR[m] == j
        assert S.JOINT_NAMES[m] == S.JOINT_NAMES[j].replace("left", "X").replace("right", "left").replace("X", "right")
        # symmetric joints share a bone entry
        assert S.JOINT_BONE[m] == S.JOINT_BONE[j]


def test_tpose_by_hand():
    p = S.tpose_positions(BONES)
    assert np.allclose(p[0], 0)
    assert np.allclose(p[S.JOINT_INDEX["left_hip"]], [0.1, 0, 0])
    assert np.allclose(p[S.JOINT_INDEX["right_ankle"]], [-0.1, -0.87, 0])
    assert np.allclose(p[S.JOINT_INDEX["head"]], [0, 0.12 + 0.13 + 0.11 + 0.2, 0])
    assert np.allclose(p[S.JOINT_INDEX["left_wrist"]], [0.17 + 0.3 + 0.26, 0.25, 0])
    assert np.allclose(p[S.JOINT_INDEX["right_wrist"]], [-(0.17 + 0.3 + 0.26), 0.25, 0])
    assert S.skeleton_height(BONES) == pytest.approx(0.56 + 0.87)
    assert S.stature(BONES) == pytest.approx(1.43 / (1 - 0.039 - 0.051))


def test_bone_vector_roundtrip_from_positions():
    pos = np.repeat(S.tpose_positions(BONES)[None], 3, axis=0)
    assert np.allclose(S.bone_lengths_from_positions(pos), BONES)


def test_fk_identity_is_tpose_torch_and_numpy():
    q = Q.np_qidentity((4, 17))
    root = np.tile([0.3, 1.0, -2.0], (4, 1))
    expect = S.tpose_positions(BONES) + root[:, None]
    assert np.allclose(K.np_forward_kinematics(BONES, q, root), expect)
    got = K.forward_kinematics(torch.tensor(BONES), torch.tensor(q), torch.tensor(root))
    assert np.allclose(got.numpy(), expect)


def test_fk_known_rotations_by_hand():
    q = Q.np_qidentity((1, 17))
    # Root turned +90 deg about Y: +X (left) goes to -Z.
    q[0, 0] = [math.cos(math.pi / 4), 0, math.sin(math.pi / 4), 0]
    # Left elbow bent +90 deg about Z: forearm (+X) goes to +Y.
    q[0, S.JOINT_INDEX["left_elbow"]] = [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)]
    p = K.np_forward_kinematics(BONES, q)
    assert np.allclose(p[0, S.JOINT_INDEX["left_hip"]], [0, 0, -0.1])
    assert np.allclose(p[0, S.JOINT_INDEX["right_hip"]], [0, 0, 0.1])
    # left arm: shoulder and elbow along -Z (after the root turn), forearm up
    elbow = np.array([0, 0.25, -(0.17 + 0.3)])
    assert np.allclose(p[0, S.JOINT_INDEX["left_elbow"]], elbow)
    assert np.allclose(p[0, S.JOINT_INDEX["left_wrist"]], elbow + [0, 0.26, 0])
    pt = K.forward_kinematics(torch.tensor(BONES), torch.tensor(q))
    assert np.allclose(pt.numpy(), p)


def test_torch_and_numpy_fk_agree_on_random_rotations():
    rng = np.random.default_rng(0)
    q = Rotation.random(50 * 17, random_state=1).as_quat()[:, [3, 0, 1, 2]].reshape(50, 17, 4)
    root = rng.normal(size=(50, 3))
    a = K.np_forward_kinematics(BONES, q, root)
    b = K.forward_kinematics(torch.tensor(BONES), torch.tensor(q), torch.tensor(root)).numpy()
    assert np.abs(a - b).max() < 1e-12
    # bone lengths are preserved by any rotations
    lengths = np.linalg.norm(a[:, 1:] - a[:, list(S.PARENTS[1:])], axis=-1)
    assert np.allclose(lengths, S.per_joint_lengths(BONES)[1:])


def test_fk_is_batched_over_leading_axes():
    q = Q.qnormalize(torch.randn(3, 5, 17, 4, dtype=torch.float64))
    bones = torch.rand(3, 10, dtype=torch.float64) + 0.1
    batched = K.forward_kinematics(bones, q)
    for i in range(3):
        assert torch.allclose(batched[i], K.forward_kinematics(bones[i], q[i]))


def test_fk_gradcheck():
    torch.manual_seed(0)
    bones = (torch.rand(10, dtype=torch.float64) + 0.1).requires_grad_()
    q = torch.randn(2, 17, 4, dtype=torch.float64, requires_grad=True)
    f = lambda b, r: K.forward_kinematics(b, Q.qnormalize(r))
    assert torch.autograd.gradcheck(f, (bones, q))


def test_quaternion_ops_match_scipy():
    a = Rotation.random(20, random_state=2)
    b = Rotation.random(20, random_state=3)
    qa = torch.tensor(a.as_quat()[:, [3, 0, 1, 2]])
    qb = torch.tensor(b.as_quat()[:, [3, 0, 1, 2]])
    prod = Q.qmul(qa, qb).numpy()
    ref = (a * b).as_quat()[:, [3, 0, 1, 2]]
    assert np.allclose(np.abs((prod * ref).sum(-1)), 1.0)
    v = np.random.default_rng(4).normal(size=(20, 3))
    assert np.allclose(Q.qrotate(qa, torch.tensor(v)).numpy(), a.apply(v))
    assert np.allclose(Q.qto_matrix(qa).numpy(), a.as_matrix())
    assert np.allclose(Q.qrotate(Q.qconj(qa), Q.qrotate(qa, torch.tensor(v))).numpy(), v)
    assert np.allclose(Q.qangle(qa).numpy(), a.magnitude())
    # broadcasting: 20 rotations (20, 1, 4) against 3 vectors (1, 3, 3) -> (20, 3, 3)
    w = np.random.default_rng(5).normal(size=(3, 3))
    got = Q.qrotate(qa[:, None], torch.tensor(w)[None]).numpy()
    assert got.shape == (20, 3, 3)
    assert np.allclose(got, np.stack([a.apply(w[k]) for k in range(3)], axis=1))


def test_qnormalize_zero_is_identity_not_nan():
    q = Q.qnormalize(torch.zeros(3, 4))
    assert torch.equal(q, Q.qidentity((3,), like=q))
    assert np.allclose(Q.np_qnormalize(np.zeros((2, 4))), [[1, 0, 0, 0]] * 2)


def test_expand_rotations_puts_identity_at_end_effectors():
    r = Q.qnormalize(torch.randn(4, 12, 4))
    full = K.expand_rotations(r)
    assert torch.equal(full[:, list(S.ROTATED_JOINTS)], r)
    assert torch.equal(full[:, list(S.END_EFFECTORS)], Q.qidentity((4, 5)))


def test_qcontinuous_removes_sign_flips():
    q = Rotation.from_rotvec(np.linspace(0, 3, 30)[:, None] * [0, 1, 0]).as_quat()[:, [3, 0, 1, 2]]
    flipped = q * np.where(np.arange(30) % 3 == 0, -1, 1)[:, None]
    fixed = Q.np_qcontinuous(flipped)
    assert np.all(np.sum(fixed[1:] * fixed[:-1], axis=-1) > 0)
    assert np.allclose(np.abs(np.sum(fixed * q, -1)), 1)
