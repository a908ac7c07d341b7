"""foot_ik against known geometry: pins held exactly, bone lengths kept, blends monotone,
untouched frames bit-identical, no knee flip, straight leg when out of reach, and one
hand-solved case (thigh = shin = 1, target sqrt(2) below the hip: a right-angle knee)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from model import quaternion as Q
from model import skeleton as S
from model.motion import Motion
from model.postprocess import clean_contacts, foot_ik, solve_two_bone
from model.postprocess.foot_ik import (contact_runs, pin_targets, root_shift, rotations_between,
                                      smoothstep)

BONES = np.array([0.11, 0.44, 0.41, 0.12, 0.26, 0.11, 0.17, 0.16, 0.29, 0.25])
R_HIP, R_KNEE, R_ANKLE = 1, 2, 3
L_HIP, L_KNEE, L_ANKLE = 4, 5, 6


def _rotx(angle) -> np.ndarray:
    angle = np.atleast_1d(np.asarray(angle, dtype=np.float64))
    return Q.from_scipy(Rotation.from_rotvec(np.outer(angle, [1.0, 0.0, 0.0])), (len(angle),))


def _perp(hip, knee, ankle):
    """Knee offset `(T, 3)` from the hip-ankle line."""
    axis = (ankle - hip) / np.linalg.norm(ankle - hip, axis=-1, keepdims=True)
    v = knee - hip
    return v - np.sum(v * axis, axis=-1, keepdims=True) * axis


def sliding_motion(T: int = 40) -> Motion:
    """Root drifts forward 1 cm/frame with a little sway while the right foot is labelled in
    contact on frames 10-29 (one-frame gap at 20, a one-frame blip at 3): the right ankle
    slides. Knees bent forward, so pins are reachable."""
    rng = np.random.default_rng(1)
    rot = Q.np_qidentity((T, S.NUM_JOINTS))
    rot[:, 0] = Q.from_scipy(Rotation.from_rotvec(rng.normal(0, 0.03, (T, 3))), (T,))
    frames = np.arange(T)
    hip_rv = np.column_stack([-0.3 + 0.05 * np.sin(frames / 3), rng.normal(0, 0.05, (T, 2))])
    rot[:, R_HIP] = Q.from_scipy(Rotation.from_rotvec(hip_rv), (T,))
    rot[:, R_KNEE] = _rotx(0.6 + 0.05 * np.cos(np.arange(T) / 4))
    rot[:, L_HIP] = _rotx(0.3 * np.sin(np.arange(T) / 5))
    rot[:, L_KNEE] = _rotx(0.4)
    rot[:, 7] = Q.from_scipy(Rotation.from_rotvec(rng.normal(0, 0.1, (T, 3))), (T,))
    root = np.column_stack([0.003 * frames, 0.9 + 0.005 * np.sin(frames), 0.01 * frames])
    contacts = np.zeros((T, 2))
    contacts[10:30, 0] = 0.9
    contacts[20, 0] = 0.2
    contacts[3, 0] = 0.8
    contacts[:, 1] = 0.3  # left never in contact
    return Motion(BONES, rot, root, contacts, 30.0)


def test_pins_lengths_slide_and_untouched_frames():
    motion = sliding_motion()
    out, report = foot_ik(motion, blend_frames=4)
    p0, p1 = motion.positions(), out.positions()
    pin = p0[10:30, R_ANKLE].mean(axis=0)  # the cleaned interval is 10..29
    assert np.max(np.linalg.norm(p1[10:30, R_ANKLE] - pin, axis=-1)) < 1e-6
    for parent, child in ((R_HIP, R_KNEE), (R_KNEE, R_ANKLE), (L_HIP, L_KNEE), (L_KNEE, L_ANKLE)):
        np.testing.assert_allclose(np.linalg.norm(p1[:, child] - p1[:, parent], axis=-1),
                                   np.linalg.norm(p0[:, child] - p0[:, parent], axis=-1), atol=1e-9)
    slide_before = 1000 * np.linalg.norm(np.diff(p0[10:30, R_ANKLE], axis=0), axis=-1)
    assert report.slide_mean_before_mm == pytest.approx(slide_before.mean())
    assert report.slide_max_before_mm == pytest.approx(slide_before.max())
    assert report.slide_mean_before_mm > 5.0
    assert report.slide_max_after_mm < 1e-3
    assert report.frames_pinned == (20, 0)
    assert report.frames_modified == (28, 0)
    assert report.unreachable_frames == (0, 0)
    assert report.max_correction_mm == pytest.approx(
        1000 * np.max(np.linalg.norm(p1[:, R_ANKLE] - p0[:, R_ANKLE], axis=-1)))
    # Outside contact + blend (and the removed blip at frame 3): bit-identical.
    outside = np.r_[0:6, 34:40]
    assert np.array_equal(out.rotations[outside], motion.rotations[outside])
    changed = [R_HIP, R_KNEE]
    keep = [j for j in range(S.NUM_JOINTS) if j not in changed]
    assert np.array_equal(out.rotations[:, keep], motion.rotations[:, keep])
    assert np.array_equal(out.root_positions, motion.root_positions)
    assert np.array_equal(out.contacts, motion.contacts)
    # The knee stays on its side of the hip-ankle line.
    before = _perp(p0[:, R_HIP], p0[:, R_KNEE], p0[:, R_ANKLE])
    after = _perp(p1[:, R_HIP], p1[:, R_KNEE], p1[:, R_ANKLE])
    assert np.all(np.sum(before * after, axis=-1) > 0)
    assert np.all(np.isfinite(out.rotations))
    out.check_finite()
    assert "foot IK" in report.summary()


def test_blend_is_smoothstep_and_monotone():
    motion = sliding_motion()
    out, _ = foot_ik(motion, blend_frames=4)
    p0, p1 = motion.positions(), out.positions()
    pin = p0[10:30, R_ANKLE].mean(axis=0)
    # One frame before the interval: weight smoothstep(1 - 1/5) = 0.896 (hand-computed).
    assert smoothstep(np.array(0.8)) == pytest.approx(0.896)
    want = p0[9, R_ANKLE] + 0.896 * (pin - p0[9, R_ANKLE])
    np.testing.assert_allclose(p1[9, R_ANKLE], want, atol=1e-9)
    mask = clean_contacts(motion.contacts[:, 0] > 0.5)
    starts, ends = contact_runs(mask)
    _, w = pin_targets(p0[:, R_ANKLE], starts, ends, np.array([pin]), 4)
    assert np.all(np.diff(w[:11]) >= 0) and np.all(np.diff(w[29:]) <= 0)
    assert np.all(w[10:30] == 1.0) and np.all(w[:6] == 0) and np.all(w[34:] == 0)
    assert np.all((w[6:10] > 0) & (w[6:10] < 1)) and len(np.unique(w[6:11])) == 5


def test_clean_contacts_gaps_and_blips():
    m = np.array([0, 0, 1, 1, 1, 0, 1, 1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 0, 0, 1, 1, 1, 1], bool)
    want = np.array([0, 0, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1], bool)
    # gap of 1 (frame 5) filled; gap 3 kept; blip of 1 (11) and run of 2 (15-16) dropped;
    # but 15-16 and 19-22 are 2 apart: closing fills 17-18 first, making one run 15-22.
    want[15:23] = True
    np.testing.assert_array_equal(clean_contacts(m), want)
    # Leading/trailing gaps are not gaps; a lone short run anywhere is a blip.
    np.testing.assert_array_equal(clean_contacts(np.array([0, 1, 1, 1, 0], bool)), [0, 1, 1, 1, 0])
    np.testing.assert_array_equal(clean_contacts(np.array([1, 1, 0, 0, 0], bool)), [0, 0, 0, 0, 0])
    np.testing.assert_array_equal(clean_contacts(np.zeros(0, bool)), np.zeros(0, bool))


def test_short_gap_blends_between_pins_without_jump():
    T = 30
    ankle = np.column_stack([np.linspace(0, 1, T), np.zeros(T), np.zeros(T)])
    starts, ends = np.array([5, 15]), np.array([12, 25])
    pins = np.array([[0.3, 0.0, 0.0], [0.6, 0.0, 0.0]])
    target, w = pin_targets(ankle, starts, ends, pins, 4)
    np.testing.assert_allclose(target[5:12], pins[0][None].repeat(7, 0))
    np.testing.assert_allclose(target[15:25], pins[1][None].repeat(10, 0))
    assert np.all(w <= 1.0) and np.all(w[12:15] == 1.0)  # both pins pull: fully pinned
    assert np.all(np.diff(target[11:16, 0]) >= 0)  # moves from pin 0 to pin 1 monotonically


def test_hand_solved_right_angle_knee():
    """thigh = shin = 1, target sqrt(2) straight below the hip: a = h = 1/sqrt(2)."""
    hip = np.zeros((1, 3))
    knee = np.array([[0.0, -0.6, 0.8]])  # knee forward (+Z)
    ankle = np.array([[0.0, -1.2, 0.0]])
    target = np.array([[0.0, -np.sqrt(2.0), 0.0]])
    sol = solve_two_bone(hip, knee, ankle, target, 1.0, 1.0)
    s = 1 / np.sqrt(2.0)
    np.testing.assert_allclose(sol.knee, [[0.0, -s, s]], atol=1e-12)
    np.testing.assert_allclose(sol.ankle, target, atol=1e-12)
    assert sol.reached.all()

    # The same through a Motion: unit legs, knee bent 60 degrees with the ankle under the hip.
    bones = BONES.copy()
    bones[1] = bones[2] = 1.0
    T = 5
    rot = Q.np_qidentity((T, S.NUM_JOINTS))
    rot[:, R_HIP] = _rotx(np.full(T, -np.pi / 6))
    rot[:, R_KNEE] = _rotx(np.full(T, np.pi / 3))
    root = np.tile([0.0, 3.0, 0.0], (T, 1))
    contacts = np.column_stack([np.ones(T), np.zeros(T)])
    motion = Motion(bones, rot, root, contacts, 30.0)
    p0 = motion.positions()
    np.testing.assert_allclose(p0[:, R_ANKLE, [0, 2]], p0[:, R_HIP, [0, 2]], atol=1e-12)
    out, _ = foot_ik(motion, ground_y=3.0 - np.sqrt(2.0))
    p1 = out.positions()
    thigh_v, shin_v = p1[:, R_KNEE] - p1[:, R_HIP], p1[:, R_ANKLE] - p1[:, R_KNEE]
    np.testing.assert_allclose(np.sum(thigh_v * shin_v, axis=-1), 0.0, atol=1e-12)  # 90 degrees
    np.testing.assert_allclose(thigh_v, np.tile([0.0, -s, s], (T, 1)), atol=1e-12)
    knee_angle = Q.to_scipy(out.rotations[:, R_KNEE]).magnitude()
    np.testing.assert_allclose(knee_angle, np.pi / 2, atol=1e-9)


def test_unreachable_target_gives_straight_leg():
    motion = sliding_motion()
    out, report = foot_ik(motion, ground_y=-2.0)  # floor far below the reach of the leg
    p1 = out.positions()
    assert np.all(np.isfinite(p1))
    assert 20 <= report.unreachable_frames[0] <= report.frames_modified[0] == 28
    leg = BONES[1] + BONES[2]
    hip, ankle = p1[10:30, R_HIP], p1[10:30, R_ANKLE]
    np.testing.assert_allclose(np.linalg.norm(ankle - hip, axis=-1), leg, atol=1e-9)
    thigh = np.linalg.norm(p1[10:30, R_KNEE] - hip, axis=-1)
    np.testing.assert_allclose(thigh, BONES[1], atol=1e-9)
    pin = motion.positions()[10:30, R_ANKLE].mean(axis=0)
    pin[1] = -2.0
    want = (pin - hip) / np.linalg.norm(pin - hip, axis=-1, keepdims=True)
    np.testing.assert_allclose((ankle - hip) / leg, want, atol=1e-9)


def test_straight_leg_bends_forward_not_backward():
    """Original leg straight (its bend plane is undefined); a pin closer to the hip must bend
    the knee forward, along the thigh's +Z."""
    T = 6
    rot = Q.np_qidentity((T, S.NUM_JOINTS))
    rot[:, 0] = Q.from_scipy(Rotation.from_rotvec(np.tile([0.0, 2.5, 0.0], (T, 1))), (T,))
    root = np.tile([0.0, 1.0, -3.0], (T, 1))
    contacts = np.column_stack([np.ones(T), np.ones(T)])
    motion = Motion(BONES, rot, root, contacts, 30.0)
    out, report = foot_ik(motion, ground_y=0.35)
    p1 = out.positions()
    forward = Rotation.from_rotvec([0.0, 2.5, 0.0]).apply([0.0, 0.0, 1.0])
    for hip, knee, ankle in ((R_HIP, R_KNEE, R_ANKLE), (L_HIP, L_KNEE, L_ANKLE)):
        bend = _perp(p1[:, hip], p1[:, knee], p1[:, ankle])
        assert np.all(bend @ forward > 0.1)
        np.testing.assert_allclose(p1[:, ankle, 1], 0.35, atol=1e-9)
    assert report.frames_pinned == (T, T)


def test_no_contact_and_empty_clip_are_untouched():
    motion = sliding_motion().with_(contacts=np.zeros((40, 2)))
    out, report = foot_ik(motion)
    assert np.array_equal(out.rotations, motion.rotations)
    assert report.frames_modified == (0, 0) and report.max_correction_mm == 0.0
    empty = Motion(BONES, np.zeros((0, 17, 4)), np.zeros((0, 3)), np.zeros((0, 2)), 30.0)
    assert foot_ik(empty)[0] is empty


def test_rotations_between_matches_scipy_align_vectors():
    rng = np.random.default_rng(5)
    a = rng.normal(size=(6, 3))
    b = rng.normal(size=(6, 3))
    a[4], b[4] = [0.0, 2.0, 0.0], [0.0, 3.0, 0.0]  # parallel: identity
    a[5], b[5] = [1.0, 1.0, 0.0], [-2.0, -2.0, 0.0]  # antiparallel: a half turn
    r = rotations_between(a, b)
    unit_b = b / np.linalg.norm(b, axis=1, keepdims=True)
    unit_a = a / np.linalg.norm(a, axis=1, keepdims=True)
    np.testing.assert_allclose(r.apply(unit_a), unit_b, atol=1e-12)
    for i in range(4):  # the smallest rotation: same angle as scipy's single-pair solution
        ref, _ = Rotation.align_vectors(b[i:i + 1], a[i:i + 1])
        assert r[i].magnitude() == pytest.approx(ref.magnitude(), abs=1e-9)
        np.testing.assert_allclose(r[i].as_matrix(), ref.as_matrix(), atol=1e-9)
    assert r[4].magnitude() == pytest.approx(0.0, abs=1e-12)
    assert r[5].magnitude() == pytest.approx(np.pi)


def test_root_shift_by_hand():
    T = 6
    ankles = np.zeros((T, 2, 3))
    pins = np.zeros((T, 2, 3))
    pins[:, 0] = [0.01, 0.02, 0.0]
    pins[:, 1] = [0.03, 0.0, -0.04]
    inside = np.ones((T, 2), bool)
    weights = np.zeros((T, 2))
    weights[0] = [1.0, 0.0]  # one foot: its whole offset
    weights[1] = [0.5, 0.0]  # half weight: half of it
    weights[2] = [1.0, 1.0]  # both: their mean
    weights[3] = [1.0, 0.5]  # 1.5 in all: the weighted mean
    weights[4] = [0.25, 0.25]  # 0.5 in all: each pulls by its weight
    want = np.array([[0.01, 0.02, 0.0], [0.005, 0.01, 0.0], [0.02, 0.01, -0.02],
                     [(0.01 + 0.015) / 1.5, 0.02 / 1.5, -0.02 / 1.5],
                     [0.01, 0.005, -0.01], [0.0, 0.0, 0.0]])
    shift = root_shift(ankles, inside, pins, weights, 30.0, smooth_s=0.0)
    np.testing.assert_allclose(shift, want, atol=1e-15)
    vertical = root_shift(ankles, inside, pins, weights, 30.0, smooth_s=0.0, vertical_only=True)
    np.testing.assert_allclose(vertical[:, 1], want[:, 1], atol=1e-15)
    assert not vertical[:, [0, 2]].any()
    # Smoothing keeps a constant offset.
    np.testing.assert_allclose(root_shift(ankles, inside, pins, weights, 30.0), want, atol=1e-12)


def test_root_shift_holds_the_edge_offset_in_the_blends_and_smooths_inside():
    """The right foot is pinned on frames 4-7 (pin at z = 0) and swings in from z = 0.5 before:
    in the blend the body takes the offset of the first pinned frame, not the swing's distance."""
    T = 10
    ankles = np.zeros((T, 2, 3))
    ankles[:4, 0, 2] = [0.5, 0.4, 0.3, 0.2]  # swinging in
    ankles[4:8, 0, 2] = [-0.02, -0.01, 0.01, 0.02]  # drifting while pinned
    ankles[8:, 0, 2] = [0.2, 0.4]
    inside = np.zeros((T, 2), bool)
    inside[4:8, 0] = True
    pins = np.zeros((T, 2, 3))
    weights = np.zeros((T, 2))
    weights[:, 0] = [0.0, 0.0, 0.5, 0.9, 1, 1, 1, 1, 0.9, 0.5]
    raw = root_shift(ankles, inside, pins, weights, 30.0, smooth_s=0.0)
    np.testing.assert_allclose(raw[4:8, 2], [0.02, 0.01, -0.01, -0.02], atol=1e-15)
    np.testing.assert_allclose(raw[[2, 3, 8, 9], 2], [0.5 * 0.02, 0.9 * 0.02, 0.9 * -0.02, 0.5 * -0.02], atol=1e-15)
    assert not raw[:2].any() and not raw[:, :2].any()
    # Smoothed, a one-frame jolt inside spreads over its neighbours inside.
    jolted = ankles.copy()
    jolted[5, 0, 2] = -0.07
    smooth = root_shift(jolted, inside, pins, weights, 30.0)
    assert 0.01 < smooth[5, 2] < 0.07 and smooth[4, 2] > 0.02 and smooth[6, 2] > -0.01
    assert not smooth[:2].any()


def drifting_stance(T: int = 60) -> Motion:
    """The legs hold one pose while the whole figure drifts 8 mm a frame forward and sinks
    2 mm a frame, the right foot labelled planted on frames 20-39: the slide a misplaced root
    gives a planted foot."""
    rot = Q.np_qidentity((T, S.NUM_JOINTS))
    rot[:, R_HIP] = _rotx(np.full(T, -0.3))
    rot[:, R_KNEE] = _rotx(np.full(T, 0.6))
    rot[:, L_HIP] = _rotx(np.full(T, 0.2))
    rot[:, L_KNEE] = _rotx(np.full(T, 0.3))
    frames = np.arange(T)
    root = np.column_stack([np.zeros(T), 0.9 - 0.002 * frames, 0.008 * frames])
    contacts = np.zeros((T, 2))
    contacts[20:40, 0] = 0.9
    return Motion(BONES, rot, root, contacts, 30.0)


def test_root_first_moves_the_body_and_keeps_the_legs():
    motion = drifting_stance()
    legs_only, _ = foot_ik(motion)
    body, report = foot_ik(motion, root_first=True)
    p0, p_legs, p_body = motion.positions(), legs_only.positions(), body.positions()
    pin = p0[20:40, R_ANKLE].mean(axis=0)
    for out in (p_legs, p_body):  # both hold the pin
        assert np.max(np.linalg.norm(out[20:40, R_ANKLE] - pin, axis=-1)) < 1e-6
    # Bending the legs, the knee angle swings by tenths of a radian across the interval; moving
    # the body first leaves almost nothing to bend away from the smoothing's ends.
    def knee_change(out):
        return np.abs(Q.to_scipy(out.rotations[22:38, R_KNEE]).magnitude() - 0.6).max()
    assert knee_change(legs_only) > 0.05
    assert knee_change(body) < 5e-3
    # The root took the drift: within the interval it stands where it stood on average.
    mid_root = motion.root_positions[20:40].mean(axis=0)
    assert np.abs(body.root_positions[22:38] - mid_root).max() < 2e-3
    assert report.max_root_shift_mm == pytest.approx(
        1000 * np.linalg.norm(body.root_positions - motion.root_positions, axis=-1).max())
    assert f"body moved up to {report.max_root_shift_mm:.0f} mm" in report.summary()
    assert "body moved" not in foot_ik(motion)[1].summary()
    # The shift ramps in over ROOT_BLEND_S (12 frames) before the contact and out after it,
    # monotonically; farther away nothing moves. Bone lengths are kept.
    shift = body.root_positions - motion.root_positions
    assert np.array_equal(body.root_positions[:7], motion.root_positions[:7])
    assert np.array_equal(body.root_positions[53:], motion.root_positions[53:])
    assert np.all(np.diff(np.abs(shift[7:21, 2])) >= -1e-12) and np.all(np.diff(np.abs(shift[39:53, 2])) <= 1e-12)
    assert np.array_equal(body.rotations[:15], motion.rotations[:15])
    for parent, child in ((R_HIP, R_KNEE), (R_KNEE, R_ANKLE)):
        np.testing.assert_allclose(np.linalg.norm(p_body[:, child] - p_body[:, parent], axis=-1),
                                   np.linalg.norm(p0[:, child] - p0[:, parent], axis=-1), atol=1e-9)


def test_root_first_without_contacts_changes_nothing():
    motion = drifting_stance().with_(contacts=np.zeros((60, 2)))
    out, report = foot_ik(motion, root_first=True)
    assert np.array_equal(out.root_positions, motion.root_positions)
    assert np.array_equal(out.rotations, motion.rotations)
    assert report.max_root_shift_mm == 0.0


@pytest.mark.parametrize("below_mm, want_mm", [(50.0, 50.0), (120.0, 100.0), (-20.0, 0.0)])
def test_keep_raised_pins_keep_their_height_within_limits(below_mm, want_mm):
    """keep_raised_m=0.1: a planted ankle 50 mm above the floor stays there, one 120 mm up comes
    down to 100 mm, one 20 mm below comes up to the floor (legs-only IK, so only the pin moves)."""
    motion = drifting_stance().with_(root_positions=np.tile([0.0, 0.9, 0.0], (60, 1)))
    ankle_y = motion.positions()[25, R_ANKLE, 1]
    ground = ankle_y - below_mm / 1000.0
    out, _ = foot_ik(motion, ground_y=ground, keep_raised_m=0.1)
    np.testing.assert_allclose(out.positions()[20:40, R_ANKLE, 1], ground + want_mm / 1000.0, atol=1e-6)
