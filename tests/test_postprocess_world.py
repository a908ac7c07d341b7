"""to_world against known geometry: a clip built in a Y-up world, seen by a tilted, rolled,
yawed camera, must come back (up to the documented floor offset)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from model import quaternion as Q
from model import skeleton as S
from model.motion import Motion
from model.postprocess import camera_space, fit_ground, standing_ankle_height, to_world

BONES = np.array([0.11, 0.44, 0.41, 0.12, 0.26, 0.11, 0.17, 0.16, 0.29, 0.25])
ANKLE_H = S.ANKLE_HEIGHT_FRACTION * S.stature(BONES)


def _rotx(angle: np.ndarray) -> np.ndarray:
    return Q.from_scipy(Rotation.from_rotvec(np.outer(angle, [1.0, 0.0, 0.0])), (len(angle),))


def world_walk(T: int = 90, radius: float = 2.0, turn: float = np.pi / 2) -> Motion:
    """A walk along a circular arc in the world: starts at X = Z = 0 facing +Z, the lower ankle
    is exactly `ANKLE_H` above Y = 0 on every frame, and contact marks the lower foot(s)."""
    t = np.arange(T) / 30.0
    phase = 2 * np.pi * 1.0 * t
    yaw = turn * np.arange(T) / (T - 1)
    rot = Q.np_qidentity((T, S.NUM_JOINTS))
    lean = Rotation.from_rotvec(np.outer(0.08 + 0.03 * np.sin(phase), [1.0, 0.0, 0.0]))
    rot[:, 0] = Q.from_scipy(Rotation.from_rotvec(np.outer(yaw, [0.0, 1.0, 0.0])) * lean, (T,))
    rot[:, 1] = _rotx(0.4 * np.sin(phase))
    rot[:, 4] = _rotx(-0.4 * np.sin(phase))
    rot[:, 2] = _rotx(0.2 + 0.5 * np.maximum(0.0, np.sin(phase + 0.5)))
    rot[:, 5] = _rotx(0.2 + 0.5 * np.maximum(0.0, -np.sin(phase + 0.5)))
    root = np.column_stack([radius * (1 - np.cos(yaw)), np.zeros(T), radius * np.sin(yaw)])
    pos = Motion(BONES, rot, root, np.zeros((T, 2)), 30.0).positions()
    ankle_y = pos[:, list(S.FEET), 1]
    root[:, 1] = ANKLE_H - ankle_y.min(axis=1)
    contacts = (ankle_y - ankle_y.min(axis=1, keepdims=True) < 1e-9).astype(float)
    return Motion(BONES, rot, root, contacts, 30.0)


CAM_ROT = Rotation.from_rotvec([0, 0, np.deg2rad(6.0)]) * Rotation.from_rotvec(
    [np.deg2rad(17.0), 0, 0]) * Rotation.from_rotvec([0, np.deg2rad(-35.0), 0])
CAM_T = np.array([0.3, -1.2, -5.5])


def to_camera(motion: Motion, rot: Rotation = CAM_ROT, trans: np.ndarray = CAM_T) -> Motion:
    """World -> camera frame, built independently of model.postprocess."""
    q_cam = Q.from_scipy(Rotation.concatenate([rot]), ())
    rotations = motion.rotations.copy()
    rotations[:, 0] = Q.np_qmul(q_cam, rotations[:, 0])
    roots = motion.root_positions @ rot.as_matrix().T + trans
    return motion.with_(rotations=rotations, root_positions=roots)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = a @ b / np.linalg.norm(a) / np.linalg.norm(b)
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def test_recovers_world_from_tilted_yawed_camera():
    world = world_walk()
    cam = to_camera(world)
    assert np.all(cam.positions()[..., 2] < 0)  # the performer is in front of the camera
    out, align = to_world(cam)
    assert align.ground_method == "plane"
    assert align.contact_frames_used == int((world.contacts > 0.5).sum())
    assert _angle_deg(align.ground_normal, CAM_ROT.apply([0.0, 1.0, 0.0])) < 0.5
    pos = out.positions()
    np.testing.assert_allclose(pos, world.positions(), atol=1e-6)
    contact = world.contacts > 0.5
    np.testing.assert_allclose(pos[:, list(S.FEET), 1][contact], ANKLE_H, atol=1e-6)
    assert standing_ankle_height(BONES) == pytest.approx(ANKLE_H)
    # Facing +Z at frame 0, root at X = Z = 0.
    fwd = Q.to_scipy(out.rotations[0, 0]).apply([0.0, 0.0, 1.0])[0]
    assert abs(fwd[0]) < 1e-9 and fwd[2] > 0.9
    np.testing.assert_allclose(out.root_positions[0, [0, 2]], 0.0, atol=1e-9)
    # A rigid transform of the whole body; only the root rotation changed.
    np.testing.assert_allclose(pos, align.apply(cam.positions()), atol=1e-9)
    assert np.array_equal(out.rotations[:, 1:], cam.rotations[:, 1:])
    np.testing.assert_allclose(align.matrix() @ align.ground_normal, [0, 1, 0], atol=1e-12)
    # The camera's viewing direction (camera -Z) in the recovered world is the one the test's
    # camera was given: world -> camera is CAM_ROT, so camera -Z is CAM_ROT^-1 (0, 0, -1).
    np.testing.assert_allclose(align.view_axis(), CAM_ROT.inv().apply([0.0, 0.0, -1.0]), atol=1e-6)


def test_yaw_uses_facing_not_path():
    """Started facing another way: the result still faces +Z at frame 0."""
    world = world_walk(T=60)
    spin = Rotation.from_rotvec([0, 1.1, 0])
    turned = to_camera(world, spin, np.zeros(3))
    out, _ = to_world(to_camera(turned))
    np.testing.assert_allclose(out.positions(), world.positions(), atol=1e-6)


def test_no_contacts_falls_back_to_camera_up_and_lowest_ankle():
    world = world_walk(T=60)
    level_cam = Rotation.from_rotvec([0, 0.7, 0])  # camera up == world up
    cam = to_camera(world.with_(contacts=np.zeros((60, 2))), level_cam)
    out, align = to_world(cam)
    assert align.ground_method == "camera_up" and align.contact_frames_used == 0
    np.testing.assert_allclose(out.positions(), world.positions(), atol=1e-6)
    # With a tilted camera whose up axis is known, that axis is used.
    cam = to_camera(world.with_(contacts=np.zeros((60, 2))))
    out, align = to_world(cam, camera_up=CAM_ROT.apply([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(out.positions(), world.positions(), atol=1e-6)


def test_camera_space_is_identity():
    cam = to_camera(world_walk(T=10))
    out, align = camera_space(cam)
    assert out is cam and align.ground_method == "identity"
    np.testing.assert_allclose(align.apply(cam.root_positions), cam.root_positions)


def test_bad_camera_up():
    with pytest.raises(ValueError, match="camera_up"):
        to_world(world_walk(T=10), camera_up=np.zeros(3))


# ---------------------------------------------------------------- fit_ground on raw points


def _plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e1 = np.cross(normal, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(normal, e1)


def test_fit_ground_noise_and_outliers():
    rng = np.random.default_rng(3)
    n = Rotation.from_rotvec([0.3, 0.1, -0.2]).apply([0.0, 1.0, 0.0])
    e1, e2 = _plane_basis(n)
    N = 400
    uv = rng.uniform(-1.5, 1.5, (N, 2))
    pts = uv[:, :1] * e1 + uv[:, 1:] * e2 + (0.8 + rng.normal(0, 0.01, (N, 1))) * n
    outliers = rng.choice(N, 40, replace=False)
    pts[outliers] += rng.uniform(0.15, 0.4, (40, 1)) * n  # mislabeled swing-phase ankles
    fit = fit_ground(pts, camera_up=np.array([0.0, 1.0, 0.0]), up_hint=n)
    assert fit.method == "plane"
    assert _angle_deg(fit.normal, n) < 0.5
    assert fit.ankle_height == pytest.approx(0.8, abs=0.005)
    assert not fit.inliers[outliers].any()
    # The normal is oriented by the hint (toward the head).
    assert fit_ground(pts, np.array([0.0, 1.0, 0.0]), up_hint=-n).normal @ n < 0


def test_fit_ground_line_and_cluster():
    n = Rotation.from_rotvec([0.25, 0.0, 0.0]).apply([0.0, 1.0, 0.0])
    e1, _ = _plane_basis(n)
    s = np.linspace(-1.5, 1.5, 50)[:, None]
    line = s * e1 + 0.5 * n
    cam_up = np.array([0.0, 1.0, 0.0])
    fit = fit_ground(line, cam_up)
    assert fit.method == "line"
    assert abs(fit.normal @ e1) < 1e-9  # the floor contains the walking line
    expected = cam_up - (cam_up @ e1) * e1
    assert _angle_deg(fit.normal, expected) < 1e-6
    cluster = np.array([[0.1, -0.9, -4.0], [0.12, -0.9, -4.02], [-0.1, -0.91, -4.0]])
    fit = fit_ground(cluster, cam_up)
    assert fit.method == "camera_up"
    np.testing.assert_array_equal(fit.normal, cam_up)
    assert fit.ankle_height == pytest.approx(np.mean(cluster[:, 1]))


# ---------------------------------------------------------------- with a gravity estimate


def _gravity_from(rot: Rotation, tilt_deg: float = 0.0):
    """The gravity estimate of a camera `rot` (world -> camera), optionally wrong by `tilt_deg`
    about the camera's X axis."""
    from model.gravity import GravityEstimate

    up = rot.apply([0.0, 1.0, 0.0])
    return GravityEstimate.from_up(Rotation.from_rotvec([np.deg2rad(tilt_deg), 0, 0]).apply(up))


def test_no_contacts_uses_the_gravity_estimate_not_the_camera_axis():
    """A one-legged stance the contact head misses: world up comes from gravity, exactly."""
    world = world_walk(T=60)
    cam = to_camera(world.with_(contacts=np.zeros((60, 2))))
    out, align = to_world(cam, gravity=_gravity_from(CAM_ROT))
    assert align.ground_method == "gravity" and align.gravity is not None
    np.testing.assert_allclose(out.positions(), world.positions(), atol=1e-6)
    d = align.to_dict()
    assert d["up_from"] == "gravity" and d["floor_gravity_angle_deg"] is None
    # The camera of CAM_ROT looks down 17 degrees (pitch) with a 6 degree roll.
    assert d["gravity"]["pitch_deg"] == pytest.approx(17.0 * np.cos(np.deg2rad(6.0)), abs=0.6)


def test_with_gravity_the_floor_sets_only_the_level():
    """A floor fitted 4 or 15 degrees away from the gravity estimate: gravity sets up (the
    floor's angle to it is reported), the contacts still set the floor's height, so the contact
    ankles stand at the standing ankle height on average."""
    world = world_walk()
    cam = to_camera(world)
    for tilt in (4.0, 15.0):
        wrong = _gravity_from(CAM_ROT, tilt_deg=tilt)
        out, align = to_world(cam, gravity=wrong)
        assert align.ground_method == "gravity"
        assert align.floor_gravity_angle_deg == pytest.approx(tilt, abs=0.1)
        np.testing.assert_allclose(align.ground_normal, wrong.up, atol=1e-12)
        ankles = out.positions()[:, list(S.FEET), 1][world.contacts > 0.5]
        assert np.median(ankles) == pytest.approx(ANKLE_H, abs=1e-6)
    out, align = to_world(cam, gravity=_gravity_from(CAM_ROT))
    np.testing.assert_allclose(out.positions(), world.positions(), atol=1e-6)
