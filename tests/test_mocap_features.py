"""Tests of model/mocap/features.py: rotation fitting (FK round trips, hand-computed hinge cases,
continuity), foot contacts on synthetic gaits, resampling, mirroring, and one real clip."""

from __future__ import annotations

import csv
import importlib

import numpy as np
import pytest
from scipy.ndimage import binary_erosion
from scipy.spatial.transform import Rotation, Slerp

from model import skeleton as S
from model.kinematics import np_forward_kinematics
from model.mocap import features as F

J = S.JOINT_INDEX
BONES = np.array([0.10, 0.42, 0.41, 0.12, 0.13, 0.10, 0.12, 0.17, 0.29, 0.26])  # plausible adult, m
OTHER_BONES = np.array([0.08, 0.38, 0.40, 0.10, 0.15, 0.09, 0.13, 0.15, 0.30, 0.24])


def quat(rotvecs: np.ndarray) -> np.ndarray:
    """(w, x, y, z) from rotation vectors `(..., 3)`."""
    rotvecs = np.asarray(rotvecs, float)
    q = Rotation.from_rotvec(rotvecs.reshape(-1, 3)).as_quat()[:, [3, 0, 1, 2]]
    return q.reshape(rotvecs.shape[:-1] + (4,))


def axis_angle_quat(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def assert_same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> None:
    """Quaternions `(..., 4)` equal up to sign."""
    dot = np.abs(np.sum(a * b, axis=-1))
    np.testing.assert_allclose(dot, 1.0, atol=atol)


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle (rad) between quaternion arrays `(..., 4)`."""
    return 2 * np.arccos(np.clip(np.abs(np.sum(a * b, axis=-1)), 0, 1))


def hinge_pose(rng: np.random.Generator, T: int, min_bend: float = np.radians(30)) -> np.ndarray:
    """Random local rotations `(T, 17, 4)` with knees and elbows pure hinge rotations (flexion
    >= `min_bend`) and everything else a random rotation up to ~70 degrees (root: any)."""
    rv = rng.normal(size=(T, S.NUM_JOINTS, 3))
    rv *= (rng.uniform(0, 1.2, size=(T, S.NUM_JOINTS)) / np.linalg.norm(rv, axis=-1))[..., None]
    q = quat(rv)
    q[:, 0] = Rotation.random(T, random_state=int(rng.integers(1 << 30))).as_quat()[:, [3, 0, 1, 2]]
    for j, axis in F.HINGE_AXES.items():
        q[:, j] = quat(np.outer(rng.uniform(min_bend, np.radians(140), T), axis))
    for j in S.END_EFFECTORS:
        q[:, j] = (1, 0, 0, 0)
    return q


def smooth_motion(T: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A smooth random motion: local rotations `(T, 17, 4)` and root positions `(T, 3)`. The root
    spins two full turns (its w changes sign), knees and elbows flex between 0 and 110 degrees."""
    t = np.linspace(0, 1, T)[:, None, None]
    freq = rng.uniform(0.5, 2.0, size=(1, S.NUM_JOINTS, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(1, S.NUM_JOINTS, 3))
    rv = 0.35 * np.sin(2 * np.pi * freq * t + phase)
    q = quat(rv)
    spin = quat(np.outer(4 * np.pi * t[:, 0, 0], [0, 1, 0]))
    spun = Rotation.from_quat(spin[:, [1, 2, 3, 0]]) * Rotation.from_quat(q[:, 0][:, [1, 2, 3, 0]])
    q[:, 0] = spun.as_quat()[:, [3, 0, 1, 2]]
    for k, (j, axis) in enumerate(F.HINGE_AXES.items()):
        bend = np.radians(55) * (1 - np.cos(2 * np.pi * (1.5 + 0.3 * k) * t[:, 0, 0]))
        q[:, j] = quat(np.outer(bend, axis))
    for j in S.END_EFFECTORS:
        q[:, j] = (1, 0, 0, 0)
    root = np.stack([np.sin(2 * np.pi * t[:, 0, 0]), 0.9 + 0.05 * np.cos(6 * np.pi * t[:, 0, 0]),
                     t[:, 0, 0]], axis=1)
    return q, root


# ---------------------------------------------------------------------------------------------
# bones


def test_bone_lengths_recovers_symmetric_bones():
    rng = np.random.default_rng(1)
    pos = np_forward_kinematics(BONES, hinge_pose(rng, 20), rng.normal(size=(20, 3)))
    np.testing.assert_allclose(F.bone_lengths(pos), BONES, atol=1e-12)


def test_bone_lengths_averages_left_and_right():
    pos = S.tpose_positions(BONES)
    pos[J["left_ankle"], 1] -= 0.02  # left shin 2 cm longer than the right
    bones = F.bone_lengths(pos[None])
    assert bones[S.BONE_NAMES.index("lower_leg")] == pytest.approx(0.42)


# ---------------------------------------------------------------------------------------------
# rotation fitting


@pytest.mark.parametrize("bones", [BONES, OTHER_BONES])
def test_tpose_gives_identity_everywhere(bones):
    pos = S.tpose_positions(bones)[None] + np.array([0.3, 1.0, -2.0])
    rots = F.fit_rotations(np.repeat(pos, 3, axis=0), bones)
    np.testing.assert_allclose(rots, np.broadcast_to([1.0, 0, 0, 0], rots.shape), atol=1e-12)


def test_fk_round_trip_random_rotations():
    """Any rotations (no hinge structure) on the same T-pose: FK of the fit reproduces the
    positions, root and thorax included (their child directions come from the same T-pose)."""
    rng = np.random.default_rng(2)
    T = 300
    rots_in = quat(rng.normal(size=(T, S.NUM_JOINTS, 3)) * 0.7)
    root = rng.normal(size=(T, 3))
    pos = np_forward_kinematics(BONES, rots_in, root)
    rots = F.fit_rotations(pos, BONES)
    assert rots.shape == (T, S.NUM_JOINTS, 4)
    np.testing.assert_allclose(np.linalg.norm(rots, axis=-1), 1.0, atol=1e-12)
    for j in S.END_EFFECTORS:
        np.testing.assert_array_equal(rots[:, j], np.broadcast_to([1.0, 0, 0, 0], (T, 4)))
    np.testing.assert_allclose(np_forward_kinematics(BONES, rots, root), pos, atol=1e-6)
    assert F.fk_residual(pos, BONES, rots).max() < 1e-9
    # the multi-child joints are recovered exactly (no free twist there)
    assert_same_rotation(rots[:, 0], rots_in[:, 0])


def test_fk_round_trip_recovers_hinge_limbs():
    """Poses whose knees/elbows are true hinges (bent >= 30 deg): the fit recovers root, hips,
    knees, shoulders and elbows exactly (the twist choice is then the true one)."""
    rng = np.random.default_rng(3)
    rots_in = hinge_pose(rng, 200)
    pos = np_forward_kinematics(BONES, rots_in, None)
    rots = F.fit_rotations(pos, BONES)
    np.testing.assert_allclose(np_forward_kinematics(BONES, rots, None), pos, atol=1e-6)
    # (spine/thorax share the torso twist and the neck takes the minimal one: those differ)
    for name in ("root", "right_hip", "right_knee", "left_hip", "left_knee",
                 "left_shoulder", "left_elbow", "right_shoulder", "right_elbow"):
        assert_same_rotation(rots[:, J[name]], rots_in[:, J[name]], atol=1e-9)


def _tpose_with(**moves) -> np.ndarray:
    """T-pose positions `(1, 17, 3)` with some bones re-aimed: name -> unit direction of that joint
    from its parent; descendants are carried along."""
    pos = S.tpose_positions(BONES)
    lengths = S.per_joint_lengths(BONES)
    for name, direction in moves.items():
        j = J[name]
        new = pos[S.PARENTS[j]] + lengths[j] * np.asarray(direction, float) / np.linalg.norm(direction)
        shift = new - pos[j]
        for k in range(j, S.NUM_JOINTS):
            a = k
            while a != -1 and a != j:
                a = S.PARENTS[a]
            if a == j:
                pos[k] += shift
    return pos[None]


@pytest.mark.parametrize("deg", [3.0, 12.0, 45.0, 90.0, 130.0])
def test_knee_bent_in_sagittal_plane_is_rotation_about_x(deg):
    th = np.radians(deg)
    pos = _tpose_with(right_ankle=(0, -np.cos(th), -np.sin(th)))  # shin swings backwards
    rots = F.fit_rotations(pos, BONES)[0]
    np.testing.assert_allclose(rots[J["right_knee"]], axis_angle_quat([1, 0, 0], th), atol=1e-12)
    for j in S.ROTATED_JOINTS:
        if j != J["right_knee"]:
            np.testing.assert_allclose(rots[j], [1, 0, 0, 0], atol=1e-12)


def test_hinge_twist_choice_knee_bent_sideways():
    """Thigh straight down, shin bent 60 deg towards +X: the knee's bending plane is the XY plane,
    so the hip must twist -90 deg about Y (taking the knee hinge +X onto +Z) and the knee then
    flexes 60 deg about its own +X."""
    th = np.radians(60)
    pos = _tpose_with(right_ankle=(np.sin(th), -np.cos(th), 0))
    rots = F.fit_rotations(pos, BONES)[0]
    np.testing.assert_allclose(rots[J["right_hip"]], axis_angle_quat([0, 1, 0], -np.pi / 2), atol=1e-12)
    np.testing.assert_allclose(rots[J["right_knee"]], axis_angle_quat([1, 0, 0], th), atol=1e-12)
    np.testing.assert_allclose(np_forward_kinematics(BONES, rots[None], pos[:, 0]), pos, atol=1e-12)


def test_hinge_twist_choice_elbow_bent_down():
    """Left upper arm along +X, forearm bent 50 deg downwards: the shoulder twists +90 deg about X
    (hinge -Y onto -Z) and the elbow flexes 50 deg about its hinge -Y."""
    th = np.radians(50)
    pos = _tpose_with(left_wrist=(np.cos(th), -np.sin(th), 0))
    rots = F.fit_rotations(pos, BONES)[0]
    np.testing.assert_allclose(rots[J["left_shoulder"]], axis_angle_quat([1, 0, 0], np.pi / 2), atol=1e-12)
    np.testing.assert_allclose(rots[J["left_elbow"]], axis_angle_quat([0, -1, 0], th), atol=1e-12)


def test_elbow_flexion_forwards_needs_no_twist():
    th = np.radians(70)
    pos = _tpose_with(right_wrist=(-np.cos(th), 0, np.sin(th)))  # right forearm bends forwards
    rots = F.fit_rotations(pos, BONES)[0]
    np.testing.assert_allclose(rots[J["right_shoulder"]], [1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(rots[J["right_elbow"]], axis_angle_quat([0, 1, 0], th), atol=1e-12)


def test_hinge_twist_blends_smoothly_as_limb_straightens():
    """Sideways knee bend swept from 0 to 40 deg: the hip twist is 0 (minimal) below the blend
    band, exactly -90 deg above it and moves monotonically, without jumps, in between."""
    bends = np.radians(np.linspace(0.0, 40.0, 401))
    pos = np.concatenate([_tpose_with(right_ankle=(np.sin(b), -np.cos(b), 0)) for b in bends])
    rots = F.fit_rotations(pos, BONES)
    hip = rots[:, J["right_hip"]]
    np.testing.assert_allclose(hip[:, [1, 3]], 0.0, atol=1e-12)  # a pure twist about Y
    twist = 2 * np.arctan2(hip[:, 2], hip[:, 0])
    lo, hi = np.radians(F.HINGE_BLEND_DEG)
    np.testing.assert_allclose(twist[bends <= lo], 0.0, atol=1e-12)
    np.testing.assert_allclose(twist[bends >= hi], -np.pi / 2, atol=1e-12)
    assert np.all(np.diff(twist) <= 1e-12)
    assert np.max(np.abs(np.diff(twist))) < np.radians(1.0)  # 0.1 deg bend steps
    np.testing.assert_allclose(np_forward_kinematics(BONES, rots, pos[:, 0]), pos, atol=1e-12)


def test_hinge_twist_continuous_when_slightly_bent_limb_circles():
    """A knee held 12 deg bent (inside the blend band) while its bending plane turns a full circle
    about the thigh: the scaled twist passes the point opposite the minimal twist (phi = pi), where
    a per-frame formula must jump; the fitted hip must turn smoothly instead."""
    bend = np.radians(12)
    azimuth = np.linspace(0, 2 * np.pi, 721)
    shin = np.stack([np.sin(bend) * np.sin(azimuth), -np.cos(bend) * np.ones_like(azimuth),
                     -np.sin(bend) * np.cos(azimuth)], axis=1)
    pos = np.concatenate([_tpose_with(right_ankle=d) for d in shin])
    rots = F.fit_rotations(pos, BONES)
    np.testing.assert_allclose(np_forward_kinematics(BONES, rots, pos[:, 0]), pos, atol=1e-12)
    hip_steps = np.degrees(angle_between(rots[1:, J["right_hip"]], rots[:-1, J["right_hip"]]))
    assert hip_steps.max() < 1.0  # 0.5 deg of azimuth per frame
    # the twist really follows the plane: half way round it has turned w * 180 deg
    w = F._smoothstep(12.0, *F.HINGE_BLEND_DEG)
    twist = 2 * np.arctan2(rots[360, J["right_hip"], 2], rots[360, J["right_hip"], 0])
    assert abs(abs(twist) - w * np.pi) < 1e-9


def test_torso_twist_is_shared_by_spine_and_thorax():
    """Shoulders and head turned 40 deg about the vertical relative to the pelvis, spine straight:
    the spine and the thorax each take half, 20 deg about Y."""
    pos = S.tpose_positions(BONES)[None].copy()
    thorax = pos[0, J["thorax"]]
    upper = [J[n] for n in ("neck", "head", "left_shoulder", "left_elbow", "left_wrist",
                            "right_shoulder", "right_elbow", "right_wrist")]
    pos[0, upper] = thorax + Rotation.from_rotvec([0, np.radians(40), 0]).apply(pos[0, upper] - thorax)
    rots = F.fit_rotations(pos, BONES)[0]
    half = axis_angle_quat([0, 1, 0], np.radians(20))
    np.testing.assert_allclose(rots[J["spine"]], half, atol=1e-12)
    np.testing.assert_allclose(rots[J["thorax"]], half, atol=1e-12)
    for name in ("root", "neck", "left_shoulder", "right_shoulder"):
        np.testing.assert_allclose(rots[J[name]], [1, 0, 0, 0], atol=1e-12)


def test_multi_child_fit_is_weighted_least_squares():
    """Root children not rigidly placed (upper body leaning 10 deg sideways about Z relative to the
    hip line): the root roll alpha minimising the weighted error, with hip weight w_h and spine
    weight w_s (length^2 x subtree size), solves 2 w_h sin(a) = w_s sin(10deg - a), i.e.
    tan(a) = w_s sin(10deg) / (2 w_h + w_s cos(10deg))."""
    lean = np.radians(10)
    pos = S.tpose_positions(BONES)[None].copy()
    upper = [J[n] for n in ("spine", "thorax", "neck", "head", "left_shoulder", "left_elbow",
                            "left_wrist", "right_shoulder", "right_elbow", "right_wrist")]
    pos[0, upper] = Rotation.from_rotvec([0, 0, lean]).apply(pos[0, upper])
    rots = F.fit_rotations(pos, BONES)
    w_h = BONES[S.BONE_NAMES.index("hip")] ** 2 * 3
    w_s = BONES[S.BONE_NAMES.index("spine")] ** 2 * 10
    alpha = np.arctan2(w_s * np.sin(lean), 2 * w_h + w_s * np.cos(lean))
    np.testing.assert_allclose(rots[0, 0], axis_angle_quat([0, 0, 1], alpha), atol=1e-12)
    # the spine joint carries the error; above it the upper body is exact again
    fk = np_forward_kinematics(BONES, rots, pos[:, 0])[0]
    np.testing.assert_allclose(fk[upper] - fk[J["spine"]], pos[0, upper] - pos[0, J["spine"]], atol=1e-12)


def test_continuity_over_smooth_motion():
    rng = np.random.default_rng(5)
    T = 480
    rots_in, root = smooth_motion(T, rng)
    pos = np_forward_kinematics(BONES, rots_in, root)
    rots = F.fit_rotations(pos, BONES)
    np.testing.assert_allclose(np_forward_kinematics(BONES, rots, root), pos, atol=1e-6)
    dots = np.sum(rots[1:] * rots[:-1], axis=-1)
    assert dots.min() > 0, "sign flip between consecutive frames"
    # smooth: no joint turns much more per frame than the input motion does
    step_in = angle_between(rots_in[1:], rots_in[:-1]).max()
    assert angle_between(rots[1:], rots[:-1]).max() < 3 * step_in
    # the root spins past a half turn, so its w must go negative somewhere while staying continuous
    assert rots[:, 0, 0].min() < -0.5
    assert np.all(rots[..., 0].sum(axis=0) >= 0)  # canonical overall sign


def test_canonical_continuous_vectorised_matches_sequential():
    rng = np.random.default_rng(6)
    q = quat(np.cumsum(rng.normal(size=(100, 3, 3)) * 0.2, axis=0))
    q *= rng.choice([-1.0, 1.0], size=(100, 3, 1))
    out = F.canonical_continuous(q)
    ref = q.copy()
    for t in range(1, len(ref)):
        ref[t] *= np.where(np.sum(ref[t] * ref[t - 1], axis=-1) < 0, -1.0, 1.0)[:, None]
    ref *= np.where(ref[..., 0].sum(axis=0) < 0, -1.0, 1.0)[None, :, None]
    np.testing.assert_allclose(out, ref, atol=0)


def test_fit_rejects_bad_shapes():
    with pytest.raises(ValueError):
        F.fit_rotations(np.zeros((4, 16, 3)), BONES)
    with pytest.raises(ValueError):
        F.fit_rotations(np.zeros((4, 17, 3)), BONES[:9])
    with pytest.raises(ValueError):
        F.fit_rotations(np.full((4, 17, 3), np.nan), BONES)


# ---------------------------------------------------------------------------------------------
# foot contacts


def walking_feet(fps: float, seconds: float = 4.0, ground: float = 0.0):
    """Positions `(T, 17, 3)` of a T-pose walking forward: each ankle alternates 0.6 s stance
    (still, at height `ground`) and 0.4 s swing (lifted up to 12 cm while moving 1 m forward,
    starting and ending at rest). Returns positions and the true stance mask `(T, 2)`."""
    t = np.arange(int(round(seconds * fps))) / fps
    period, stance = 1.0, 0.6
    pos = np.repeat(S.tpose_positions(BONES)[None], len(t), axis=0)
    truth = np.zeros((len(t), 2), bool)
    for k, (foot, offset) in enumerate(zip(S.FEET, (0.0, 0.5))):
        cycle = np.mod(t + offset, period)
        n = np.floor((t + offset) / period)
        in_swing = cycle >= stance
        u = np.clip((cycle - stance) / (period - stance), 0, 1)  # 0..1 through the swing
        z = n + np.where(in_swing, 0.5 * (1 - np.cos(np.pi * u)), 0.0)
        y = ground + np.where(in_swing, 0.12 * np.sin(np.pi * u) ** 2, 0.0)
        pos[:, foot, 2] = z
        pos[:, foot, 1] = y
        truth[:, k] = ~in_swing
    return pos, truth


@pytest.mark.parametrize("fps", [120.0, 60.0, 30.0])
def test_contacts_on_synthetic_walk(fps):
    pos, truth = walking_feet(fps, ground=0.9)  # ankle ground level is not 0: estimated from data
    contacts = F.foot_contacts(pos, fps, held=False)  # the paper's rule alone
    assert contacts.shape == truth.shape and contacts.dtype == bool
    transitions = np.abs(np.diff(truth.astype(int), axis=0)).sum()
    assert transitions == 15  # 4 s, 2 feet, lift-offs and strikes inside the clip
    # stance frames farther from a swing than the speed window reaches are all found ...
    reach = F.contact_window_frames(fps) // 2 + 1
    interior = binary_erosion(truth, structure=np.ones((2 * reach + 1, 1), bool), border_value=1)
    assert np.all(contacts[interior])
    assert (truth & ~contacts).sum() <= reach * transitions
    # ... no frame of the swing's middle (foot high) is, and only the first/last ~25 ms of a
    # swing, with the foot still nearly at rest on the ground, may count as contact
    swing_middle = ~truth & (pos[:, list(S.FEET), 1] - 0.9 > 0.02)
    assert swing_middle.sum() > 0.25 * len(pos) and not np.any(contacts[swing_middle])
    assert (contacts & ~truth).sum() <= np.ceil(0.025 * fps) * transitions
    # Held (the default) adds only frames at the ends of a swing where the ankle is still within
    # 30 mm, in the floor's plane, of where it stood, and keeps every contact of the bare rule.
    held = F.foot_contacts(pos, fps)
    assert np.all(held[contacts]) and not np.any(held[swing_middle])
    added = held & ~contacts
    assert added.sum() > 0
    for k, foot in enumerate(S.FEET):
        z = pos[:, foot, 2]
        nearest_stance = np.array([z[np.flatnonzero(contacts[:, k])[np.argmin(np.abs(np.flatnonzero(contacts[:, k]) - t))]]
                                   for t in np.flatnonzero(added[:, k])])
        assert np.all(np.abs(z[added[:, k]] - nearest_stance) < F.HELD_RADIUS_M)


def test_contact_thresholds_scale_with_fps():
    """A foot sliding along the ground: 0.10 m/s is contact, 0.15 m/s is not, at any frame rate
    (the 1 mm/frame rule at 120 fps is 0.12 m/s). Height: 15 mm above ground is contact, 25 mm not."""
    for fps in (120.0, 30.0, 25.0):
        T = int(2 * fps)
        t = np.arange(T) / fps
        pos = np.repeat(S.tpose_positions(BONES)[None], T, axis=0)
        right, left = S.FEET
        pos[:, right, 2] = 0.10 * t
        pos[:, left, 2] = 0.15 * t
        c = F.foot_contacts(pos, fps)
        assert c[:, 0].all() and not c[:, 1].any(), fps
        pos = np.repeat(S.tpose_positions(BONES)[None], T, axis=0)
        pos[:, left, 1] += 0.025
        assert F.foot_contacts(pos, fps)[:, 0].all() and not F.foot_contacts(pos, fps)[:, 1].any()
        pos[:, left, 1] -= 0.010  # now 15 mm above the right ankle's (ground) level
        assert F.foot_contacts(pos, fps).all()


def _standing_with_toes(fps: float, seconds: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """A still T-pose `(T, 17, 3)` and its toes `(T, 2, 3)`, 5 cm below and 15 cm in front of
    each ankle (the ball of the foot on the floor when the sole is flat)."""
    T = int(seconds * fps)
    pos = np.repeat(S.tpose_positions(BONES)[None], T, axis=0)
    toes = pos[:, list(S.FEET)] + np.array([0.0, -0.05, 0.15])
    return pos, toes


@pytest.mark.parametrize("fps", [120.0, 30.0])
def test_a_foot_on_its_ball_is_in_contact_only_with_the_toes(fps):
    """The support foot of a kick stands on its ball: heel (and ankle) 40 mm up, toe on the
    floor and still. The ankle rule alone misses it; with the toes it is a contact. A raised
    foot, a toe 25 mm up or a toe sliding at 0.15 m/s is not."""
    pos, toes = _standing_with_toes(fps)
    T = len(pos)
    right, left = S.FEET
    half = T // 2
    pos[half:, right, 1] += 0.040  # right heel raised for the second half, toe stays down
    assert not F.foot_contacts(pos, fps, held=False)[half:, 0].any()
    with_toes = F.foot_contacts(pos, fps, toes, held=False)
    assert with_toes.all()
    # the left foot lifted whole: ankle and toe 25 mm up is no contact either way
    pos[half:, left, 1] += 0.025
    toes[half:, 1, 1] += 0.025
    c = F.foot_contacts(pos, fps, toes, held=False)
    reach = F.contact_window_frames(fps) // 2 + 1  # the step itself is fast for a few frames
    assert c[:, 0].all() and c[: half - reach, 1].all() and not c[half:, 1].any()
    # the right toe sliding at 0.15 m/s while the heel is up: not planted
    t = np.arange(T) / fps
    toes[:, 0, 2] += 0.15 * np.clip(t - t[half], 0.0, None)
    pos[:, right, 2] += 0.15 * np.clip(t - t[half], 0.0, None)
    c = F.foot_contacts(pos, fps, toes, held=False)
    assert c[: half - reach, 0].all() and not c[half + reach:, 0].any()


def _rise(fps: float, seconds: float, start_s: float, speed: float, top: float) -> np.ndarray:
    """Heights `(T,)` metres: 0 until `start_s`, then rising at `speed` m/s up to `top`."""
    t = np.arange(int(seconds * fps)) / fps
    return np.clip((t - start_s) * speed, 0.0, top)


@pytest.mark.parametrize("fps", [120.0, 30.0])
def test_held_contacts_keep_a_crouch_and_let_a_lifted_foot_go(fps):
    """A crouch raises both heels 60 mm at 0.2 m/s with the mocap toes tilting up (neither
    20 mm rule holds): both feet stay in contact. A foot lifted 60 mm at the same speed while
    the other stands, a hop (both feet up at 1 m/s) and a foot sliding 10 cm along the floor
    are let go."""
    pos, toes = _standing_with_toes(fps, seconds=3.0)
    right, left = S.FEET
    rise = _rise(fps, 3.0, 1.0, 0.2, 0.06)
    up = rise > 0.02
    crouch, crouch_toes = pos.copy(), toes.copy()
    crouch[:, [right, left], 1] += rise[:, None]
    crouch_toes[..., 1] += 2.0 * rise[:, None]  # the tilted mocap foot: its toe rises faster
    bare = F.foot_contacts(crouch, fps, crouch_toes, held=False)
    assert not bare[up].any()
    assert F.foot_contacts(crouch, fps, crouch_toes).all()

    lifted, lifted_toes = pos.copy(), toes.copy()
    lifted[:, right, 1] += rise
    lifted_toes[:, 0, 1] += rise
    c = F.foot_contacts(lifted, fps, lifted_toes)
    assert c[:, 1].all() and not c[up, 0].any()  # the raised foot is free once 20 mm above the other

    hop, hop_toes = pos.copy(), toes.copy()
    jump = _rise(fps, 3.0, 1.0, 1.0, 0.3)
    hop[:, [right, left], 1] += jump[:, None]
    hop_toes[..., 1] += jump[:, None]
    c = F.foot_contacts(hop, fps, hop_toes)
    assert not c[jump > 0.02].any()

    slide, slide_toes = pos.copy(), toes.copy()
    t = np.arange(len(pos)) / fps
    move = np.clip((t - 1.0) * 0.2, 0.0, 0.10)  # 0.2 m/s along the floor, 10 cm in all
    slide[:, right, 2] += move
    slide_toes[:, 0, 2] += move
    slide[:, right, 1] += rise  # and the heel up, so only the carry could keep it
    c = F.foot_contacts(slide, fps, slide_toes, held=True)
    moving = (move >= F.HELD_RADIUS_M + 0.005) & (move < 0.10 - 0.01)  # once it stops, the toe rule holds again
    assert moving.sum() >= 2 and not c[moving, 0].any()
    # Faster than HELD_SLIDE_SPEED_MPS, the carry ends before the foot is 30 mm away.
    fast = np.clip((t - 1.0) * 0.5, 0.0, 0.10)
    slide[:, right, 2] = pos[:, right, 2] + fast
    slide_toes[:, 0, 2] = toes[:, 0, 2] + fast
    c = F.foot_contacts(slide, fps, slide_toes)
    early = (fast > 0.012) & (fast < F.HELD_RADIUS_M)
    assert early.any() and not c[early, 0].any()


def test_toes_must_match_the_positions():
    pos, toes = _standing_with_toes(30.0)
    with pytest.raises(ValueError, match="toes shape"):
        F.foot_contacts(pos, 30.0, toes[:-1])


def test_extract_features_reads_contacts_from_the_toes():
    pos, toes = _standing_with_toes(120.0)
    pos[:, S.FEET[0], 1] += 0.040
    without = F.extract_features(pos, 120.0, target_fps=30.0)
    with_toes = F.extract_features(pos, 120.0, target_fps=30.0, toes=toes)
    assert not without.contacts[:, 0].any() and with_toes.contacts.all()
    np.testing.assert_array_equal(without.rotations, with_toes.rotations)


def test_ground_is_mean_of_lowest_fifth_of_ankle_heights():
    pos = np.repeat(S.tpose_positions(BONES)[None], 10, axis=0)
    heights = np.arange(20, dtype=float)  # 10 frames x 2 ankles
    pos[:, list(S.FEET), 1] = heights.reshape(10, 2)
    assert F.ground_height(pos) == pytest.approx(np.mean([0, 1, 2, 3]))


def test_contact_window_scales_with_fps():
    assert F.contact_window_frames(120) == 5
    assert F.contact_window_frames(60) == 3
    assert F.contact_window_frames(30) == 1
    assert F.contact_window_frames(240) == 11


# ---------------------------------------------------------------------------------------------
# resampling


@pytest.mark.parametrize(
    "T, src, dst, expected",
    [(121, 120, 30, 31), (10, 120, 30, 3), (100, 60, 30, 50), (4, 30, 60, 7), (6, 25, 30, 7),
     (11, 100, 30, 4), (1, 120, 30, 1), (0, 120, 30, 0), (11, 1, 0.3, 4)],
)
def test_resample_frame_counts(T, src, dst, expected):
    assert F.resampled_length(T, src, dst) == expected
    assert F.resample_positions(np.zeros((T, 17, 3)), src, dst).shape == (expected, 17, 3)
    identity = np.broadcast_to([1.0, 0, 0, 0], (T, 17, 4))
    assert F.resample_rotations(identity, src, dst).shape == (expected, 17, 4)
    assert F.resample_contacts(np.zeros((T, 2), bool), src, dst).shape == (expected, 2)


def test_resample_positions_values():
    rng = np.random.default_rng(7)
    pos = rng.normal(size=(41, 17, 3))
    np.testing.assert_array_equal(F.resample_positions(pos, 120, 30), pos[::4])
    up = F.resample_positions(pos, 30, 60)
    np.testing.assert_array_equal(up[::2], pos)
    np.testing.assert_allclose(up[1::2], 0.5 * (pos[:-1] + pos[1:]), atol=1e-15)
    # 25 -> 30 fps: output frame 1 is at t = 1/30 s = source frame 5/6
    out = F.resample_positions(pos, 25, 30)
    np.testing.assert_allclose(out[1], pos[0] / 6 + 5 * pos[1] / 6, atol=1e-14)


def test_resample_rotations_against_scipy_slerp():
    rng = np.random.default_rng(8)
    T = 25
    rots = F.canonical_continuous(quat(np.cumsum(rng.normal(size=(T, 17, 3)) * 0.3, axis=0)))
    out = F.resample_rotations(rots, 25, 30)
    times_out = np.arange(len(out)) / 30
    for j in (0, 5, 16):
        ref = Slerp(np.arange(T) / 25, Rotation.from_quat(rots[:, j][:, [1, 2, 3, 0]]))(times_out)
        assert_same_rotation(out[:, j], ref.as_quat()[:, [3, 0, 1, 2]], atol=1e-12)
    # coincident times (every 6th output frame = every 5th input frame) are copied exactly
    np.testing.assert_array_equal(out[::6], rots[::5])
    assert np.all(np.sum(out[1:] * out[:-1], axis=-1) > 0)


def test_slerp_endpoints_midpoint_and_shortest_path():
    q0 = axis_angle_quat([0, 0, 1], 0.0)
    q1 = -axis_angle_quat([0, 0, 1], np.radians(90))  # same rotation as +, opposite sign
    mid = F.slerp(q0, q1, np.array(0.5))
    np.testing.assert_allclose(mid, axis_angle_quat([0, 0, 1], np.radians(45)), atol=1e-15)
    np.testing.assert_allclose(F.slerp(q0, q0, np.array(0.3)), q0, atol=1e-15)


def test_resample_contacts_nearest():
    c = np.array([[1, 0], [0, 0], [0, 1], [1, 1], [0, 0]], bool)
    # 40 -> 30 fps: output times are source frames 0, 4/3, 8/3, 4 -> nearest 0, 1, 3, 4
    np.testing.assert_array_equal(F.resample_contacts(c, 40, 30), c[[0, 1, 3, 4]])
    np.testing.assert_array_equal(F.resample_contacts(c, 10, 20), c[[0, 1, 1, 2, 2, 3, 3, 4, 4]])


# ---------------------------------------------------------------------------------------------
# mirroring


def test_mirror_fk_matches_mirrored_positions():
    rng = np.random.default_rng(9)
    rots = quat(rng.normal(size=(50, 17, 3)) * 0.8)
    for j in S.END_EFFECTORS:
        rots[:, j] = (1, 0, 0, 0)
    root = rng.normal(size=(50, 3))
    pos = np_forward_kinematics(BONES, rots, root)
    mirrored = np_forward_kinematics(BONES, F.mirror_rotations(rots), root * [-1, 1, 1])
    np.testing.assert_allclose(mirrored, F.mirror_positions(pos), atol=1e-12)
    # independent check of the position mirror on one joint pair
    np.testing.assert_allclose(F.mirror_positions(pos)[:, J["left_wrist"]],
                               pos[:, J["right_wrist"]] * [-1, 1, 1])
    # round trips
    np.testing.assert_array_equal(F.mirror_positions(F.mirror_positions(pos)), pos)
    np.testing.assert_array_equal(F.mirror_rotations(F.mirror_rotations(rots)), rots)


def test_fit_is_mirror_equivariant():
    rng = np.random.default_rng(10)
    rots_in, root = smooth_motion(120, rng)
    pos = np_forward_kinematics(BONES, rots_in, root)
    a = F.fit_rotations(F.mirror_positions(pos), BONES)
    b = F.mirror_rotations(F.fit_rotations(pos, BONES))
    assert_same_rotation(a, b, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# whole clip


def test_extract_features_synthetic_clip():
    rng = np.random.default_rng(11)
    rots_in, root = smooth_motion(241, rng)
    pos = np_forward_kinematics(BONES, rots_in, root)
    feats = F.extract_features(pos, 120.0, target_fps=30.0)
    assert feats.fps == 30.0 and feats.num_frames == 61
    np.testing.assert_array_equal(feats.positions, pos[::4])
    np.testing.assert_array_equal(feats.root_positions, pos[::4, 0])
    np.testing.assert_allclose(feats.bones, BONES, atol=1e-12)
    np.testing.assert_array_equal(feats.contacts, F.foot_contacts(pos, 120.0)[::4])
    assert feats.residual().max() < 1e-9
    motion = feats.to_motion()
    motion.check_finite()
    np.testing.assert_allclose(motion.positions(), feats.positions, atol=1e-9)
    flipped = feats.mirrored()
    assert flipped.residual().max() < 1e-9
    np.testing.assert_array_equal(flipped.contacts, feats.contacts[:, ::-1])


def test_clip_features_validates_shapes():
    with pytest.raises(ValueError):
        F.ClipFeatures(bones=BONES, rotations=np.zeros((3, 17, 4)), root_positions=np.zeros((3, 3)),
                       contacts=np.zeros((2, 2), bool), fps=30.0, positions=np.zeros((3, 17, 3)))


# ---------------------------------------------------------------------------------------------
# real data


def _reader_and_mapper():
    """The other engineer's reader and joint map, or skip with the reason."""
    mocap = importlib.import_module("model.mocap")
    read = getattr(mocap, "read_mocap", None)
    try:
        to17 = getattr(importlib.import_module("model.mocap.joint_map"), "to_skeleton17", None)
    except ImportError:
        to17 = None
    if not callable(read) or not callable(to17):
        pytest.skip("model.mocap.read_mocap / model.mocap.joint_map.to_skeleton17 not written yet")
    return read, to17


def test_real_clip_residual_and_contacts(shared_dir):
    """A CMU walk (16_15, 120 fps, the performer's own skeleton) at 30 fps: FK residual of the fit,
    contact fraction, and no rotation pops except where the data itself jumps."""
    read, to17 = _reader_and_mapper()
    root = shared_dir / "data" / "mocap"
    with open(root / "manifest.csv", newline="") as fh:
        rows = {r["path"]: r for r in csv.DictReader(fh)}
    path = "train/cmu_asfamc/16/16_15.amc"
    fps = float(rows[path]["fps"])
    positions = to17(read(root / path, fps=fps))
    feats = F.extract_features(positions, fps, target_fps=30.0)
    residual_mm = 1000 * feats.residual()
    contact_fraction = feats.contacts.mean(axis=0)
    print(f"\n{path}: {feats.num_frames} frames at 30 fps; FK residual mean {residual_mm.mean():.2f} mm, "
          f"max {residual_mm.max():.2f} mm; contact fraction right {contact_fraction[0]:.2f} "
          f"left {contact_fraction[1]:.2f}")
    assert residual_mm.mean() < 8.0
    # a walk: each ankle still on the ground for part (its flat-foot phase) of every step
    assert np.all((0.15 < contact_fraction) & (contact_fraction < 0.6))
    # rotations move smoothly wherever the joints do (this clip's first frames are a data jump)
    steps = angle_between(feats.rotations[1:], feats.rotations[:-1])
    data_jump = np.linalg.norm(np.diff(feats.positions, axis=0), axis=-1).max(axis=1) > 0.3
    assert 0 < data_jump.sum() <= 2
    assert np.degrees(steps[~data_jump].max()) < 30.0
