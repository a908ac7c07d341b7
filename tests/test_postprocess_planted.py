"""Planted feet and the camera's rays (`model.postprocess.planted`): a depth error moves the
body along the rays, which a high camera cannot see in the image but the floor can correct.
Known geometry throughout: a standing figure, a camera 3 m up and 4 m back."""

from __future__ import annotations

import numpy as np
import pytest

from model import quaternion as Q
from model import skeleton as S
from model.motion import Motion
from model.postprocess import standing_ankle_height
from model.postprocess.planted import (HEIGHT_DEADBAND_M, MAX_DEPTH_CHANGE, MIN_RAY_SLOPE, PERSIST_RADIUS_M,
                                       keep_planted, persist_contacts, slide_onto_floor)

BONES = np.array([0.11, 0.44, 0.41, 0.12, 0.26, 0.11, 0.17, 0.16, 0.29, 0.25])
HIGH_CAMERA = np.array([0.0, 3.0, 4.0])  # looks down at the figure at the origin, ~30 degrees
T = 60


def standing(contacts: float = 1.0) -> Motion:
    """A figure standing still with both ankles at their standing height (floor at Y = 0)."""
    rot = Q.np_qidentity((T, S.NUM_JOINTS))
    root = np.zeros((T, 3))
    pos = Motion(BONES, rot, root, np.zeros((T, 2)), 30.0).positions()
    root[:, 1] = standing_ankle_height(BONES) - pos[:, list(S.FEET), 1].mean(axis=1)
    return Motion(BONES, rot, root, np.full((T, 2), contacts), 30.0)


def along_rays(motion: Motion, k: np.ndarray, centre: np.ndarray = HIGH_CAMERA) -> np.ndarray:
    """Joint positions `(T, 17, 3)` with every joint moved along its own ray from `centre`,
    to k `(T,)` times its distance: what the camera sees does not change at all."""
    p = motion.positions()
    return centre + k[:, None, None] * (p - centre)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c = np.sum(a * b, axis=-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def test_a_contact_lasts_while_the_ankle_moves_only_along_its_ray():
    """Contacts given in the first 5 frames only; the ankles then drift toward the camera along
    their rays (a depth error of up to 15 %): every later frame is carried. When the left foot
    then steps 10 cm sideways (across the ray), its contact ends there and nowhere before."""
    base = standing(contacts=0.0)
    contacts = np.zeros((T, 2))
    contacts[:5] = 1.0
    k = 1.0 - 0.15 * np.sin(np.linspace(0.0, np.pi, T))
    moved = along_rays(base, k)
    step = 40
    moved[step:, S.FEET[1], 0] += 0.10
    # A motion whose FK gives exactly those ankles is not needed: persist_contacts reads the
    # ankles only, so hand it a stand-in whose positions() are these.
    class Placed(Motion):
        def positions(self) -> np.ndarray:  # noqa: D102
            return moved

    out, added = persist_contacts(Placed(BONES, base.rotations, base.root_positions, contacts, 30.0), HIGH_CAMERA)
    right, left = out.contacts[:, 0] > 0.5, out.contacts[:, 1] > 0.5
    assert right.all()
    assert left[:step].all() and not left[step:].any()
    assert added == (T - 5) + (step - 5)
    # and the ankles really did move: along the ray by up to 15 % of ~5 m, across it by nothing
    assert np.abs(moved[:, S.FEET[0]] - base.positions()[:, S.FEET[0]]).max() > 0.5


def test_persistence_stops_at_the_radius():
    base = standing(contacts=0.0)
    contacts = np.zeros((T, 2))
    contacts[0] = 1.0
    slide = np.zeros((T, 17, 3))
    slide[:, :, 0] = np.arange(T)[:, None] * 0.002  # 2 mm per frame across the ray (sideways)
    moved = base.positions() + slide

    class Placed(Motion):
        def positions(self) -> np.ndarray:  # noqa: D102
            return moved

    out, _ = persist_contacts(Placed(BONES, base.rotations, base.root_positions, contacts, 30.0), HIGH_CAMERA)
    carried = np.flatnonzero(out.contacts[:, 0] > 0.5)
    # frames within PERSIST_RADIUS_M of frame 0, nearly all of it across the ray
    expected = int(np.ceil(PERSIST_RADIUS_M / 0.002))
    assert abs(len(carried) - expected) <= 2
    assert carried.max() < expected + 2


def test_a_body_lifted_along_the_root_ray_is_put_back_on_the_floor():
    """The whole figure moved toward a high camera along the ray through its root (a uniform
    depth error: the image is unchanged at the root) floats about 20 cm; with its feet planted the
    slide puts the ankles back to within HEIGHT_DEADBAND_M of their standing height (the labels'
    own tolerance: closer is left alone) and keeps the root on its ray."""
    truth = standing()
    ray = truth.root_positions - HIGH_CAMERA
    lifted = truth.with_(root_positions=HIGH_CAMERA + 0.9 * ray)
    rise = lifted.positions()[:, list(S.FEET), 1] - standing_ankle_height(BONES)
    assert rise.min() > 0.15
    out, frames, largest = slide_onto_floor(lifted, HIGH_CAMERA, standing_ankle_height(BONES))
    np.testing.assert_allclose(out.positions()[:, list(S.FEET), 1], standing_ankle_height(BONES) + HEIGHT_DEADBAND_M,
                               atol=1e-9)
    # the move is along the ray: 0.1 of the distance less the deadband's share of the height
    expected = (rise[0, 0] - HEIGHT_DEADBAND_M) / -ray[0, 1] * np.linalg.norm(ray[0])
    assert frames == T and largest == pytest.approx(expected, rel=1e-9)
    assert _angle_deg(out.root_positions - HIGH_CAMERA, ray).max() < 1e-6
    # ankles already within the deadband do not move the body
    near = truth.with_(root_positions=truth.root_positions + [0.0, 0.5 * HEIGHT_DEADBAND_M, 0.0])
    assert slide_onto_floor(near, HIGH_CAMERA, standing_ankle_height(BONES))[1] == 0


def test_frames_without_contact_get_the_interpolated_slide_and_the_limit_holds():
    truth = standing(contacts=0.0)
    ray = truth.root_positions - HIGH_CAMERA
    lifted = truth.with_(root_positions=HIGH_CAMERA + 0.9 * ray)
    contacts = np.zeros((T, 2))
    contacts[[0, -1]] = 1.0  # planted at both ends only
    out, frames, _ = slide_onto_floor(lifted.with_(contacts=contacts), HIGH_CAMERA, standing_ankle_height(BONES))
    # the same move throughout: every frame's ankles end where the planted ends' do
    np.testing.assert_allclose(out.positions()[:, list(S.FEET), 1], standing_ankle_height(BONES) + HEIGHT_DEADBAND_M,
                               atol=1e-9)
    assert frames == T
    far = standing().with_(root_positions=HIGH_CAMERA + 0.2 * ray)  # 80 % too near: beyond the limit
    out, _, largest = slide_onto_floor(far, HIGH_CAMERA, standing_ankle_height(BONES))
    assert largest == pytest.approx(MAX_DEPTH_CHANGE * np.linalg.norm(0.2 * ray[0]), rel=1e-6)


def test_a_level_camera_leaves_the_depth_alone():
    """A ray less steep than MIN_RAY_SLOPE: its height says nothing about the depth."""
    truth = standing()
    root = truth.root_positions[0]
    level = root + np.array([0.0, 0.5 * MIN_RAY_SLOPE * 4.0, 4.0])  # 4 m away, nearly level
    lifted = truth.with_(root_positions=truth.root_positions + [0.0, 0.2, 0.0])
    out, frames, largest = slide_onto_floor(lifted, level, standing_ankle_height(BONES))
    assert frames == 0 and largest == 0.0
    np.testing.assert_array_equal(out.root_positions, lifted.root_positions)


def test_keep_planted_keeps_the_motions_own_contacts():
    """Carried contacts steer the slide only; the output's contacts are the input's."""
    truth = standing(contacts=0.0)
    contacts = np.zeros((T, 2))
    contacts[:3] = 1.0
    ray = truth.root_positions - HIGH_CAMERA
    lifted = truth.with_(root_positions=HIGH_CAMERA + 0.9 * ray, contacts=contacts)
    out, report = keep_planted(lifted, HIGH_CAMERA, standing_ankle_height(BONES))
    np.testing.assert_array_equal(out.contacts, contacts)
    # the uniform lift moves the ankles across their own rays by a few cm only (their rays
    # and the root's differ by ~10 degrees), so the contacts are carried and the slide fixes all
    assert report.contacts_carried > 0 and report.frames_slid == T
    assert np.abs(out.positions()[:, list(S.FEET), 1] - standing_ankle_height(BONES)).max() < HEIGHT_DEADBAND_M + 0.02


def test_feet_the_slide_puts_back_on_the_floor_are_read_as_contacts():
    """A standing figure lifted ~20 cm along the high camera's ray, with the network's contacts
    in its first 3 frames only: before the slide its ankles are above the motion rule's 40 mm
    band, so only the slid motion shows the feet still on the floor, and every frame of both
    feet ends in contact (the report counts the ones the motion added)."""
    from model.postprocess.contacts import ABOVE_TOLERANCE_M, still_and_down
    from model.postprocess.feet import plant_feet

    truth = standing(contacts=0.0)
    contacts = np.zeros((T, 2))
    contacts[:3] = 1.0
    ray = truth.root_positions - HIGH_CAMERA
    lifted = truth.with_(root_positions=HIGH_CAMERA + 0.9 * ray, contacts=contacts)
    ground = standing_ankle_height(BONES)
    view = ray[0] / np.linalg.norm(ray[0])
    assert not still_and_down(lifted.positions(), 30.0, ground, view).any()  # the rule alone sees none
    assert (lifted.positions()[:, list(S.FEET), 1] - ground).min() > ABOVE_TOLERANCE_M
    feet = plant_feet(lifted, pin=False, view_axis=view, camera_centre=HIGH_CAMERA)
    assert (feet.motion.contacts > 0.5).all()
    assert feet.contact_report.from_network == 6 and feet.contact_report.added_from_motion == 2 * T - 6
    # without the camera centre there is no slide, and the lifted feet stay without contact
    unslid = plant_feet(lifted, pin=False, view_axis=view)
    assert (unslid.motion.contacts > 0.5).sum() == 6


def test_a_foot_still_in_the_image_is_planted_whatever_its_depth_does():
    """`contacts.still_in_view`: a standing figure whose depth swings by +-25 % along the high
    camera's rays (the image does not change; its ankles rise and sink ~0.5 m, far outside the
    motion rule's height band) has both feet planted in every frame. With the left foot held
    10 cm up (also still in the image) only the right one is; with the left foot swinging
    across the view at 1 m/s, the left one is not; a still spell shorter than
    `VIEW_STILL_MIN_S` is not."""
    from model.postprocess.contacts import VIEW_STILL_MIN_S, still_and_down, still_in_view

    base = standing(contacts=0.0)
    k = 1.0 + 0.25 * np.sin(np.linspace(0.0, 2.0 * np.pi, T))
    swung = along_rays(base, k)
    rise = swung[:, list(S.FEET), 1] - standing_ankle_height(BONES)
    assert np.abs(rise).max() > 0.4
    assert not still_and_down(swung, 30.0, standing_ankle_height(BONES)).all()
    assert still_in_view(swung, 30.0, HIGH_CAMERA).all()

    left = S.FEET[1]
    held = base.positions()
    held[:, left, 1] += 0.10
    held = HIGH_CAMERA + k[:, None, None] * (held - HIGH_CAMERA)
    planted = still_in_view(held, 30.0, HIGH_CAMERA)
    assert planted[:, 0].all() and not planted[:, 1].any()

    swinging = base.positions()
    swinging[:, left, 0] += 1.0 * np.arange(T) / 30.0  # 1 m/s across the view, on the floor
    planted = still_in_view(swinging, 30.0, HIGH_CAMERA)
    assert planted[:, 0].all() and not planted[:, 1].any()

    short = int(VIEW_STILL_MIN_S * 30.0) - 2  # frames still between two swings
    paused = base.positions()
    x = np.concatenate([np.arange(25), np.full(short, 25), 25 + np.arange(T - 25 - short)]) / 30.0
    paused[:, left, 0] += 1.5 * x
    assert not still_in_view(paused, 30.0, HIGH_CAMERA)[:, 1].any()


def test_on_the_floor_foot_ik_lowers_the_body_before_it_bends_the_legs():
    """A figure standing on bent knees, floating 2.5 cm above the floor with both feet planted:
    `plant_feet` (no motion contacts, no camera) puts both ankles at their standing height by
    moving the body down, and leaves the legs as they were; the legs-only IK (`root_first=False`) reaches the
    floor by straightening them instead, and moves nothing else."""
    from model.postprocess.feet import FLOOR_IK_OPTIONS, plant_feet

    assert FLOOR_IK_OPTIONS == {"root_first": True, "root_vertical_only": True}
    from scipy.spatial.transform import Rotation

    bent = standing()
    rot = np.array(bent.rotations)
    for hip, knee in ((1, 2), (4, 5)):  # knees bent, so a leg can also reach down by straightening
        rot[:, hip] = Q.from_scipy(Rotation.from_rotvec(np.tile([-0.3, 0.0, 0.0], (T, 1))), (T,))
        rot[:, knee] = Q.from_scipy(Rotation.from_rotvec(np.tile([0.6, 0.0, 0.0], (T, 1))), (T,))
    bent = bent.with_(rotations=rot)
    drop = bent.positions()[:, list(S.FEET), 1].mean(axis=1) - standing_ankle_height(BONES)
    truth = bent.with_(root_positions=bent.root_positions - drop[:, None] * [0.0, 1.0, 0.0])
    floating = truth.with_(root_positions=truth.root_positions + [0.0, 0.025, 0.0])
    ground = standing_ankle_height(BONES)
    body = plant_feet(floating, motion_contacts=False).motion
    np.testing.assert_allclose(body.positions()[:, list(S.FEET), 1], ground, atol=1e-9)
    np.testing.assert_allclose(body.root_positions, truth.root_positions, atol=1e-9)
    np.testing.assert_allclose(body.rotations, floating.rotations, atol=1e-12)
    legs = plant_feet(floating, motion_contacts=False, ik_options={"root_first": False}).motion
    np.testing.assert_allclose(legs.positions()[:, list(S.FEET), 1], ground, atol=1e-6)
    assert np.array_equal(legs.root_positions, floating.root_positions)
    assert np.abs(legs.rotations - floating.rotations).max() > 1e-3
    # In camera space (no floor) the default is the legs-only IK.
    camera = plant_feet(floating, on_floor=False, motion_contacts=False).motion
    assert np.array_equal(camera.root_positions, floating.root_positions)
