"""Contacts from the motion: a still foot at floor level is down, a moving or raised one is not,
whatever the network's contact head said."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from model import quaternion as Q
from model import skeleton as S
from model.motion import Motion
from model.postprocess import standing_ankle_height
from model.postprocess.contacts import (ABOVE_TOLERANCE_M, BELOW_TOLERANCE_M, SPEED_TOLERANCE_MPS,
                                        add_motion_contacts, speed_window_frames, still_and_down)
from model.postprocess.foot_ik import foot_ik

BONES = np.array([0.11, 0.44, 0.41, 0.12, 0.26, 0.11, 0.17, 0.16, 0.29, 0.25])
R, L = 0, 1


def one_leg_stance(T: int = 90, lift: float = 0.0) -> Motion:
    """Standing on the left leg, the right knee raised and swinging; the left ankle rests at
    its standing height (+ `lift` metres: a jump when > 0), nothing claimed by the network."""
    rot = Q.np_qidentity((T, S.NUM_JOINTS))
    swing = 0.9 + 0.3 * np.sin(np.linspace(0, 4 * np.pi, T))
    rot[:, S.JOINT_INDEX["right_hip"]] = Q.from_scipy(Rotation.from_rotvec(np.outer(-swing, [1, 0, 0])), (T,))
    rot[:, S.JOINT_INDEX["right_knee"]] = Q.from_scipy(Rotation.from_rotvec(np.outer(swing, [1, 0, 0])), (T,))
    root = np.zeros((T, 3))
    pos = Motion(BONES, rot, root, np.zeros((T, 2)), 30.0).positions()
    root[:, 1] = standing_ankle_height(BONES) + lift - pos[:, S.FEET[L], 1]
    return Motion(BONES, rot, root, np.zeros((T, 2)), 30.0)


def test_the_planted_foot_of_a_one_leg_stance_is_found():
    motion = one_leg_stance()
    out, report = add_motion_contacts(motion, standing_ankle_height(BONES))
    assert np.all(out.contacts[:, L] == 1.0)
    assert np.all(out.contacts[:, R] == 0.0)  # raised and moving
    assert report.from_network == 0 and report.added_from_motion == motion.num_frames


def test_a_jump_adds_no_contact_and_network_contacts_are_kept():
    jump = one_leg_stance(lift=2.5 * ABOVE_TOLERANCE_M)
    said = np.zeros((jump.num_frames, 2))
    said[:10, R] = 0.9
    out, report = add_motion_contacts(jump.with_(contacts=said), standing_ankle_height(BONES))
    np.testing.assert_array_equal(out.contacts, said)
    assert report.from_network == 10 and report.added_from_motion == 0


def test_a_sliding_foot_is_not_down():
    motion = one_leg_stance()
    slide = motion.root_positions.copy()
    slide[:, 0] += np.arange(motion.num_frames) * 2.0 * SPEED_TOLERANCE_MPS / 30.0  # twice the limit
    moving = motion.with_(root_positions=slide)
    assert not still_and_down(moving.positions(), 30.0, standing_ankle_height(BONES))[:, L].any()
    creep = motion.root_positions.copy()
    creep[:, 0] += np.arange(motion.num_frames) * 0.5 * SPEED_TOLERANCE_MPS / 30.0  # half the limit
    assert still_and_down(motion.with_(root_positions=creep).positions(), 30.0, standing_ankle_height(BONES))[:, L].all()


def test_the_height_band_is_below_and_above_the_standing_level():
    """Sunk up to `BELOW_TOLERANCE_M` is down (the floor level is an estimate); raised by more
    than `ABOVE_TOLERANCE_M` is not."""
    ground = standing_ankle_height(BONES)
    for lift, down in ((-0.9 * BELOW_TOLERANCE_M, True), (-1.1 * BELOW_TOLERANCE_M, False),
                       (0.9 * ABOVE_TOLERANCE_M, True), (1.1 * ABOVE_TOLERANCE_M, False)):
        planted = still_and_down(one_leg_stance(lift=lift).positions(), 30.0, ground)[:, L]
        assert (planted.all() if down else not planted.any()), lift


def test_the_speed_window_is_a_third_of_a_second():
    assert speed_window_frames(30.0) == 9
    assert speed_window_frames(120.0) == 37
    assert speed_window_frames(5.0) == 3  # never shorter than three frames


def test_foot_ik_pins_the_found_foot():
    """Jitter the body by +-4 mm: with the added contacts foot IK holds the stance foot still
    on the floor (a straight standing leg cannot reach down further when the hips rise, so the
    height keeps a few millimetres)."""
    motion = one_leg_stance()
    rng = np.random.default_rng(0)
    noisy = motion.with_(root_positions=motion.root_positions + rng.uniform(-0.004, 0.004, (motion.num_frames, 3)))
    with_contacts, _ = add_motion_contacts(noisy, standing_ankle_height(BONES))
    assert with_contacts.contacts[:, L].mean() > 0.9
    pinned, _ = foot_ik(with_contacts, ground_y=standing_ankle_height(BONES))
    ankle = pinned.positions()[:, S.FEET[L]]
    down = with_contacts.contacts[:, L] > 0.5
    assert np.ptp(ankle[down][:, [0, 2]], axis=0).max() < 0.001
    assert np.abs(ankle[down, 1] - standing_ankle_height(BONES)).max() < 0.005
    assert np.ptp(noisy.positions()[down, S.FEET[L]], axis=0).max() > 0.005


def test_foot_speed_discounts_only_the_viewing_ray():
    """Hand-computed: motion along the ray counts at DEPTH_SPEED_WEIGHT, across it in full;
    the axis's length and sign do not matter; no axis counts every direction."""
    from model.postprocess.contacts import DEPTH_SPEED_WEIGHT, foot_speed

    v = np.array([[2.0, 0.0, 0.0], [0.0, 3.0, 0.0], [2.0, 3.0, 0.0]])
    for axis in ([1.0, 0.0, 0.0], [-5.0, 0.0, 0.0]):
        np.testing.assert_allclose(foot_speed(v, np.array(axis)),
                                   [2.0 * DEPTH_SPEED_WEIGHT, 3.0, np.hypot(2.0 * DEPTH_SPEED_WEIGHT, 3.0)])
    np.testing.assert_allclose(foot_speed(v, None), [2.0, 3.0, np.hypot(2.0, 3.0)])
    # one ray per velocity: each row with its own axis, as if given alone
    rays = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]])
    np.testing.assert_allclose(foot_speed(v, rays, depth_weight=0.0), [0.0, 0.0, np.hypot(2.0, 3.0)])
    # a ray tilted 45 degrees down: a vertical velocity is half along it, half across
    np.testing.assert_allclose(foot_speed(np.array([0.0, 1.0, 0.0]), np.array([0.0, -1.0, 1.0])),
                               np.sqrt(0.5 + 0.5 * DEPTH_SPEED_WEIGHT**2))


def test_a_foot_drifting_along_the_camera_ray_stays_down_and_across_it_does_not():
    """The same drift (twice the speed limit) is the depth noise of a planted foot when it runs
    along the viewing ray (down: 2 x 0.25 of the limit), and a sliding foot when it runs across."""
    from model.postprocess.contacts import DEPTH_SPEED_WEIGHT

    assert 2.0 * DEPTH_SPEED_WEIGHT < 1.0
    motion = one_leg_stance()
    drift = motion.root_positions.copy()
    drift[:, 2] += np.arange(motion.num_frames) * 2.0 * SPEED_TOLERANCE_MPS / 30.0
    moving = motion.with_(root_positions=drift).positions()
    ground = standing_ankle_height(BONES)
    assert still_and_down(moving, 30.0, ground, view_axis=np.array([0.0, 0.0, -1.0]))[:, L].all()
    assert not still_and_down(moving, 30.0, ground, view_axis=np.array([1.0, 0.0, 0.0]))[:, L].any()
    assert not still_and_down(moving, 30.0, ground)[:, L].any()  # no camera: counted in full


def _ankles_in_front_of_camera(frames: int = 90, fps: float = 30.0) -> np.ndarray:
    """(T, 2, 3) camera-frame ankles 4 m in front of a level camera (camera up = +Y): the right
    ankle planted at y = -1.5 m, the left one swinging 0.1-0.3 m above it at 1 m/s."""
    t = np.arange(frames) / fps
    right = np.tile([0.1, -1.5, -4.0], (frames, 1))
    left = np.stack([-0.1 + 0.5 * np.sin(2.0 * t), -1.3 + 0.1 * np.cos(6.0 * t), -4.0 + 0 * t], axis=-1)
    return np.stack([right, left], axis=1)


def test_still_ankle_level_ignores_depth_noise_dips():
    from model.postprocess.contacts import still_ankle_level

    ankles = _ankles_in_front_of_camera()
    # A third of a second where the network's depth noise puts the planted ankle 0.25 m lower:
    # the level stays where the foot stands most of the time.
    dips = ankles.copy()
    dips[80:, 0, 1] -= 0.25
    level = still_ankle_level(dips, np.array([0.0, 1.0, 0.0]), 30.0)
    assert abs(level - (-1.5)) < 1e-9
    # The fallback it replaces, the 10th percentile of the lower ankle, sits in the dips.
    assert np.percentile(dips[:, :, 1].min(axis=1), 10.0) < -1.7
    # Along a tilted up axis the level is the same point's height along it.
    up = np.array([0.0, np.cos(0.3), np.sin(0.3)])
    assert abs(still_ankle_level(ankles, up, 30.0) - ankles[0, 0] @ up) < 1e-9


def test_still_ankle_level_needs_a_still_foot():
    from model.postprocess.contacts import still_ankle_level

    t = np.arange(60) / 30.0
    running = np.stack([np.stack([2.0 * t, -1.5 + 0 * t, -4.0 + 0 * t], -1)] * 2, axis=1)
    running[:, 1, 1] += 0.2
    assert still_ankle_level(running, np.array([0.0, 1.0, 0.0]), 30.0) is None
    assert still_ankle_level(running[:1], np.array([0.0, 1.0, 0.0]), 30.0) is None


def test_the_lower_foot_carries_a_frame_with_no_contact():
    """`lower_foot_supports`, frame by frame on hand-placed ankles (standing ankle height 0.07 m):
    the lower foot is planted where neither foot is down, the network gives it more than 0.25,
    and it lies from 80 mm below to 80 mm above its standing height; never the higher foot."""
    from model.postprocess.contacts import lower_foot_supports

    ground = 0.07
    #            (right y, left y), (p right, p left), already down
    frames = [((0.12, 0.30), (0.40, 0.00), (False, False)),  # stance right 5 cm up, p 0.4: planted
              ((0.30, 0.13), (0.00, 0.30), (False, False)),  # stance left: planted
              ((0.20, 0.22), (0.30, 0.30), (False, False)),  # both 13+ cm up (a jump's flight): none
              ((0.10, 0.30), (0.10, 0.00), (False, False)),  # the network reads it airborne: none
              ((-1.90, 0.30), (0.40, 0.00), (False, False)),  # 2 m under the floor: not this floor
              ((0.10, 0.30), (0.40, 0.00), (False, True)),  # a foot already down: nothing added
              ((0.00, 0.30), (0.40, 0.00), (False, False))]  # 7 cm below the standing height: planted
    positions = np.zeros((len(frames), S.NUM_JOINTS, 3))
    feet = list(S.FEET)
    for t, ((right_y, left_y), _, _) in enumerate(frames):
        positions[t, feet, 1] = (right_y, left_y)
    probability = np.array([p for _, p, _ in frames])
    down = np.array([d for _, _, d in frames])
    expected = np.array([[True, False], [False, True], [False, False], [False, False], [False, False],
                         [False, False], [True, False]])
    np.testing.assert_array_equal(lower_foot_supports(positions, probability, down, ground), expected)
    # a floor height per frame (floor_levels): the frame 2 m down stands on a floor there
    levels = np.full(len(frames), ground)
    levels[4] = ground - 1.95
    assert lower_foot_supports(positions, probability, down, levels)[4].tolist() == [True, False]
