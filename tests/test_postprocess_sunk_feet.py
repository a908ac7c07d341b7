"""lift_sunk_feet against known geometry: a foot dipped below the floor comes back exactly onto
it and nothing else moves; two sunk feet raise the body instead of bending the legs; a run
deeper than the limit (another floor level) is left alone; bone lengths and contacts are kept;
and through `plant_feet` no ankle of a world-frame clip ends below its standing height."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from model import quaternion as Q
from model import skeleton as S
from model.motion import Motion
from model.postprocess.feet import plant_feet
from model.postprocess.sunk_feet import DEEPEST_M, lift_sunk_feet, sunk_depths
from model.postprocess.world import standing_ankle_height

BONES = np.array([0.11, 0.44, 0.41, 0.12, 0.26, 0.11, 0.17, 0.16, 0.29, 0.25])
R_ANKLE, L_ANKLE = S.FEET


def standing(T: int = 30, knee_bend: float = 0.3) -> tuple[Motion, float]:
    """A body standing with slightly bent knees, both ankles exactly at the standing ankle
    height above Y = 0; returns the motion and that height (its `ground_y`)."""
    rot = Q.np_qidentity((T, S.NUM_JOINTS))
    for hip, knee in ((1, 2), (4, 5)):
        rot[:, hip] = Q.from_scipy(Rotation.from_rotvec([[-knee_bend / 2, 0.0, 0.0]] * T), (T,))
        rot[:, knee] = Q.from_scipy(Rotation.from_rotvec([[knee_bend, 0.0, 0.0]] * T), (T,))
    probe = Motion(BONES, rot, np.zeros((T, 3)), np.zeros((T, 2)), 30.0)
    ground = standing_ankle_height(BONES)
    lift = ground - probe.positions()[0, R_ANKLE, 1]
    return probe.with_(root_positions=np.tile([0.0, lift, 0.0], (T, 1))), ground


def test_sunk_depths_by_hand():
    feet_y = np.array([[0.10, 0.10], [0.07, 0.10], [0.05, 0.20], [0.09, 0.10], [0.10, -0.05], [0.10, 0.10]])
    depth = sunk_depths(feet_y, 0.08)
    want = np.array([[0, 0], [0.01, 0], [0.03, 0], [0, 0], [0, 0.13], [0, 0]])
    want[4, 1] = 0.0  # 0.13 m down: deeper than the limit, another level
    assert DEEPEST_M < 0.13
    assert np.allclose(depth, want)
    # one value per frame works as well as one for the clip
    assert np.allclose(sunk_depths(feet_y, np.full(6, 0.08)), want)


def test_one_sunk_foot_is_lifted_exactly_and_nothing_else_moves():
    motion, ground = standing()
    pos = motion.positions()
    # Straighten the right leg over frames 10-19: a straight leg reaches lower than the bent
    # one, so that ankle sinks below the floor while the left stays on it.
    rot = np.array(motion.rotations, copy=True)
    rot[10:20, 1] = Q.np_qidentity((10,))
    rot[10:20, 2] = Q.np_qidentity((10,))
    dipped = motion.with_(rotations=rot)
    before = dipped.positions()
    sink = ground - before[10:20, R_ANKLE, 1]
    assert np.all(sink > 0.005) and np.all(sink < DEEPEST_M)  # the straight leg reaches below the floor
    assert np.allclose(before[10:20, L_ANKLE], pos[10:20, L_ANKLE])
    out, report = lift_sunk_feet(dipped, ground)
    after = out.positions()
    assert np.allclose(after[10:20, R_ANKLE, 1], ground, atol=1e-9)  # on the floor, not below
    # the ankle only rises: its horizontal place is kept
    assert np.allclose(after[10:20, R_ANKLE, [0, 2]], before[10:20, R_ANKLE, [0, 2]], atol=1e-9)
    # one foot down, the other on the floor: the body is not raised, the other leg not touched
    assert np.allclose(out.root_positions, dipped.root_positions)
    assert np.allclose(after[:, L_ANKLE], before[:, L_ANKLE])
    untouched = np.r_[0:10, 20:30]
    assert np.array_equal(out.rotations[untouched], dipped.rotations[untouched])
    assert np.array_equal(out.rotations[:, [0, 3, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16]],
                          dipped.rotations[:, [0, 3, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16]])
    # bone lengths are the rig's: FK only rotates offsets
    thigh = np.linalg.norm(after[:, 2] - after[:, 1], axis=-1)
    shin = np.linalg.norm(after[:, 3] - after[:, 2], axis=-1)
    assert np.allclose(thigh, thigh[0]) and np.allclose(shin, shin[0])
    assert np.array_equal(out.contacts, dipped.contacts)
    assert report.frames_lifted == (10, 0)
    assert report.deepest_mm == pytest.approx(1000.0 * sink.max())
    assert report.body_raised_mm == 0.0
    assert "10/0 frames (R/L) lifted onto the floor" in report.summary()


def test_both_feet_sunk_raise_the_body_and_keep_the_legs():
    motion, ground = standing(T=40)
    root = np.array(motion.root_positions, copy=True)
    dip = np.zeros(40)
    dip[15:25] = 0.04 * np.sin(np.linspace(0.0, np.pi, 12)[1:-1])  # a landing 4 cm deep at most
    root[:, 1] -= dip
    landed = motion.with_(root_positions=root)
    out, report = lift_sunk_feet(landed, ground, smooth_s=0.0)
    after = out.positions()
    assert np.all(after[:, list(S.FEET), 1] >= ground - 1e-9)
    # the body took the whole lift, so the legs keep their pose exactly
    assert np.allclose(out.root_positions, motion.root_positions, atol=1e-12)
    assert np.allclose(out.rotations, landed.rotations)
    assert report.frames_lifted == (10, 10)
    assert report.body_raised_mm == pytest.approx(1000.0 * dip.max())


def test_smoothed_raise_leaves_the_legs_the_rest():
    motion, ground = standing(T=40)
    root = np.array(motion.root_positions, copy=True)
    root[18:22, 1] -= 0.05  # an abrupt 5 cm sink over four frames
    sunk = motion.with_(root_positions=root)
    out, _ = lift_sunk_feet(sunk, ground)  # the raise smoothed: short of 5 cm at the sink
    after = out.positions()
    assert np.allclose(after[18:22][:, list(S.FEET), 1], ground, atol=1e-9)
    assert np.all(after[:, list(S.FEET), 1] >= ground - 1e-9)
    assert not np.allclose(out.rotations[18:22, 2], sunk.rotations[18:22, 2])  # the knees did the rest


def test_a_run_deeper_than_the_limit_is_another_level_and_left_alone():
    motion, ground = standing()
    root = np.array(motion.root_positions, copy=True)
    root[5:25, 1] -= np.linspace(0.0, 0.3, 20)  # stepping down 30 cm
    down = motion.with_(root_positions=root)
    out, report = lift_sunk_feet(down, ground)
    assert not report.lifted
    assert out is down


def test_plant_feet_leaves_no_ankle_below_the_floor():
    """Through the whole foot step (contacts, foot IK, then the lift), a clip whose feet dip up
    to 6 cm below the floor in frames no contact holds ends with every ankle on or above it."""
    motion, ground = standing(T=60)
    root = np.array(motion.root_positions, copy=True)
    root[:, 0] = 0.02 * np.arange(60)  # walking forward at 0.6 m/s: too fast for the still-foot rule
    root[20:30, 1] -= 0.06 * np.sin(np.linspace(0.0, np.pi, 12)[1:-1])
    moving = motion.with_(root_positions=root, contacts=np.zeros((60, 2)))
    feet = plant_feet(moving)
    assert feet.sunk_report is not None and feet.sunk_report.lifted
    feet_y = feet.motion.positions()[:, list(S.FEET), 1]
    assert feet_y.min() >= standing_ankle_height(moving.bones) - 1e-9
    # and with foot IK off, nothing is lifted
    assert plant_feet(moving, pin=False).sunk_report is None
