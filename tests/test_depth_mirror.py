"""model/depth_mirror.py: the depth mirror of a torso, the runs read as their mirror, and the
turned root that the second fit starts from. Checked on known geometry: a body built by forward
kinematics, seen by cameras whose pitch is set, and compared with its own mirror image."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from model import camera as C
from model import depth_mirror as DM
from model import kinematics as K
from model import quaternion as Q
from model import skeleton as S
from model.depth_mirror import MirrorSettings
from model.refine import camera_joints

BONES = np.array([0.10, 0.45, 0.42, 0.12, 0.25, 0.10, 0.15, 0.17, 0.29, 0.26]) / 0.2  # skeleton units


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_the_mirror_flips_the_part_along_the_ray_and_keeps_the_rest():
    """A torso tilted 30 degrees toward a camera looking along -Z mirrors to one tilted 30 degrees
    away, by hand: (0, cos 30, sin 30) -> (0, cos 30, -sin 30)."""
    ray = np.array([[0.0, 0.0, -1.0]])
    toward = np.array([[0.0, np.cos(np.radians(30)), np.sin(np.radians(30))]])
    np.testing.assert_allclose(DM.depth_mirror(toward, ray), [[0.0, np.cos(np.radians(30)), -np.sin(np.radians(30))]],
                               atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=6, max_size=6).filter(lambda v: min(np.linalg.norm(v[:3]),
                                                                                    np.linalg.norm(v[3:])) > 0.1))
def test_the_mirror_is_an_involution_that_looks_the_same_across_the_ray(values):
    d, r = unit(values[:3])[None], unit(values[3:])[None]
    m = DM.depth_mirror(d, r)
    np.testing.assert_allclose(DM.depth_mirror(m, r), d, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(m), 1.0, atol=1e-12)
    across = lambda v: v - np.sum(v * r, -1, keepdims=True) * r  # noqa: E731  seen orthographically
    np.testing.assert_allclose(across(m), across(d), atol=1e-12)
    np.testing.assert_allclose(np.sum(m * r), -np.sum(d * r), atol=1e-12)


def body(T: int, root_rotation: Rotation, distance: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    """Joints `(T, 17, 3)` of a T-posed body whose root is turned by `root_rotation` (camera
    frame), `distance` units in front of the camera; and its quats `(T, 12, 4)` (w first)."""
    quats = np.tile(Q.np_qidentity(()), (T, len(S.ROTATED_JOINTS), 1))
    xyzw = root_rotation.as_quat()
    quats[:, 0] = np.roll(np.broadcast_to(xyzw, (T, 4)), 1, axis=-1)
    root = torch.tensor([[0.0, 0.0, -distance]] * T)
    joints = K.forward_kinematics(torch.tensor(BONES, dtype=torch.float32), K.expand_rotations(torch.tensor(quats, dtype=torch.float32)),
                                  root).double().numpy()
    return joints, quats


def seen_from_above(pitch_deg: float, lean_deg: float = 0.0) -> Rotation:
    """The root turn that shows an upright body (leaning `lean_deg` away from the camera) to a
    camera `pitch_deg` above it: world up in that camera is up_from_pitch_roll(pitch, 0)."""
    return Rotation.from_euler("x", pitch_deg + lean_deg, degrees=True)


def test_a_standing_body_read_leaning_away_is_turned_to_its_upright_mirror():
    """A body seen from 50 degrees above: the fit read it as its mirror (leaning away), the
    network had it near the image plane. The whole clip is one run, and the turned root stands
    the torso back up, as the mirror of the fit's."""
    up = C.up_from_pitch_roll(50.0, 0.0)
    truth, _ = body(30, seen_from_above(50.0))
    assert np.degrees(np.arccos(S.torso_directions(truth) @ up)).max() < 1e-4  # upright by construction
    ray = unit(truth[:, 0])
    fitted_torso = DM.depth_mirror(S.torso_directions(truth), ray)
    # The fit's reading: the same root turned so that the torso is the mirror (100 degrees from it).
    fitted, fitted_quats = body(30, Rotation.from_euler("x", 50.0 - 100.0, degrees=True))
    np.testing.assert_allclose(S.torso_directions(fitted), fitted_torso, atol=1e-6)
    network, _ = body(30, Rotation.from_euler("x", -5.0, degrees=True))  # near the image plane
    runs = DM.mirror_runs(network, fitted, up)
    assert runs == [(0, 30)]
    turned = DM.mirrored(fitted_quats[:, 0], fitted, runs)
    joints, _ = body(30, Rotation.from_quat(np.roll(turned[0], -1)))
    np.testing.assert_allclose(S.torso_directions(joints), S.torso_directions(truth), atol=1e-6)


def test_no_run_where_the_network_decided_the_mirror_leans_more_or_a_run_is_short():
    up = C.up_from_pitch_roll(50.0, 0.0)
    fitted, _ = body(30, Rotation.from_euler("x", -50.0, degrees=True))  # leaning away 100 degrees from up
    decided, _ = body(30, Rotation.from_euler("x", -40.0, degrees=True))  # the network already out of plane
    assert DM.mirror_runs(decided, fitted, up) == []
    # A body really lying away from the camera: its mirror would stand it up by less than the gain.
    near_plane, _ = body(30, Rotation.from_euler("x", -5.0, degrees=True))
    lying, _ = body(30, Rotation.from_euler("x", 50.0 + 80.0, degrees=True))  # 80 degrees past upright, toward
    assert DM.mirror_runs(near_plane, lying, up) == []
    # Only 6 frames of a clip near the plane: shorter than min_frames.
    mixed = decided.copy()
    mixed[10:16] = near_plane[10:16]
    assert DM.mirror_runs(mixed, fitted, up) == []
    assert DM.mirror_runs(mixed, fitted, up, MirrorSettings(min_frames=5)) == [(10, 16)]


def test_the_turn_is_tapered_inside_the_clip_and_whole_at_its_ends():
    """Inside the clip the turn grows over taper_frames, so the motion stays continuous; a run
    that reaches the clip's first or last frame is turned whole there; outside runs, nothing."""
    fitted, quats = body(40, Rotation.from_euler("x", -50.0, degrees=True))
    full = DM.mirrored(quats[:, 0], fitted, [(0, 40)])
    turned = DM.mirrored(quats[:, 0], fitted, [(0, 12), (20, 40)], taper_frames=4)
    angle = lambda a, b: np.degrees((Rotation.from_quat(np.roll(a, -1, -1)).inv()  # noqa: E731
                                     * Rotation.from_quat(np.roll(b, -1, -1))).magnitude())
    whole = angle(quats[:, 0], full)
    assert whole == pytest.approx(np.full(40, whole[0]), abs=1e-6) and whole[0] == pytest.approx(100.0, abs=1e-3)
    got = angle(quats[:, 0], turned)
    np.testing.assert_allclose(got[:9], whole[0], atol=1e-4)  # whole from the clip's start
    np.testing.assert_allclose(got[9:12], whole[0] * np.array([3, 2, 1]) / 4, atol=1e-4)  # then down to 1/4
    np.testing.assert_allclose(got[12:20], 0.0, atol=1e-6)  # no run
    np.testing.assert_allclose(got[20:24], whole[0] * np.array([1, 2, 3, 4]) / 4, atol=1e-4)
    np.testing.assert_allclose(got[24:], whole[0], atol=1e-4)  # whole to the clip's end


def _read(network_rotation: Rotation, first_rotation: Rotation, seen_rotation: Rotation, up: np.ndarray):
    """`Predictor._read_depth_mirror` on bodies built here: the network's reading, the first
    fit's, and the 2D of the body the camera saw (root 40 units away on the optical axis, about
    as far, in body heights, as the clip of bench/RESULTS.md 32)."""
    from types import SimpleNamespace

    from model.inference import Predictor
    from model.refine import RefineConfig, RefinedMotion

    T = 20
    _, net_q = body(T, network_rotation)
    _, first_q = body(T, first_rotation)
    seen, _ = body(T, seen_rotation)
    uv = seen[..., :2] / -seen[..., 2:]
    conf = np.full((T, S.NUM_JOINTS), 0.9)
    depth = np.full(T, 40.0)
    first = RefinedMotion(BONES, first_q, depth, reprojection_before=0.3, reprojection_after=0.02)
    predictor = SimpleNamespace(depth_mirror=MirrorSettings(), refine=RefineConfig(iterations=60), last_depth_mirror=None)
    out = Predictor._read_depth_mirror(predictor, (BONES, net_q, depth), first, uv, conf, up)
    return out, first, predictor.last_depth_mirror, seen


def test_the_second_fit_is_kept_where_it_reprojects_as_well_and_stands_up():
    """Seen from 50 degrees above, an upright body that the first fit read leaning away (its
    mirror) is fitted again from the turned root: the second fit stands up, reprojects at least
    as well (the first is only nearly right, by perspective), and is kept, with the first fit's
    starting residual."""
    up = C.up_from_pitch_roll(50.0, 0.0)
    out, first, runs, seen = _read(Rotation.from_euler("x", -5.0, degrees=True),
                                   Rotation.from_euler("x", -50.0, degrees=True), seen_from_above(50.0), up)
    assert runs == [(0, 20)] and out is not first
    joints = camera_joints(out.bones, out.quats, out.depth, seen[..., :2] / -seen[..., 2:], np.full((20, 17), 0.9))
    lean = np.degrees(np.arccos(S.torso_directions(joints) @ up))
    assert lean.max() < 5.0
    assert out.reprojection_before == first.reprojection_before


def test_the_first_fit_stays_where_the_view_shows_it_leans_away():
    """The same readings, but the camera saw the body leaning away, so the first fit is exact:
    its mirror, upright, reprojects worse by perspective, and the first fit is kept."""
    up = C.up_from_pitch_roll(50.0, 0.0)
    out, first, runs, _ = _read(Rotation.from_euler("x", -5.0, degrees=True), Rotation.from_euler("x", -50.0, degrees=True),
                                Rotation.from_euler("x", -50.0, degrees=True), up)
    assert out is first and runs == []
