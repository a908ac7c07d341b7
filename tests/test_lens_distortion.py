"""Radial lens distortion and its estimate from the scene's own bent edges
(`model.lens_distortion`; bench/RESULTS.md 24 and 25, in the shipped path since 25), against
scenes of known geometry drawn through a known lens
(`model.synthetic_scene.draw_scene(distortion_k1=...)`) and read by the shipped detector."""

from __future__ import annotations

import numpy as np
import pytest

from model import camera as C
from model import lens_distortion as LD
from model import scene_lines as SL
from model.gravity import angle_deg
from model.synthetic_scene import SceneCamera, draw_scene, scene_segments, write_scene_video


def _read(tmp_path, segs, k1: float) -> SL.LineSegments:
    """The edges the shipped detector finds in 24 frames of `segs` drawn through a lens `k1`."""
    from detectors.scene_lines import find_line_segments
    from model.keypoints import Keypoints2D

    path = tmp_path / f"lens{k1:g}.avi"
    write_scene_video(draw_scene(segs, distortion_k1=k1), path)
    return find_line_segments(path, Keypoints2D(np.zeros((24, 17, 3)), 30.0, segs.image_size))


def test_undistort_inverts_distort_across_the_grid():
    rng = np.random.default_rng(0)
    px = rng.uniform([0, 0], [1920, 1080], (200, 2))
    for k1 in (LD.K1_GRID.min(), -0.05, 0.0, 0.05, LD.K1_GRID.max()):
        np.testing.assert_allclose(LD.undistort(LD.distort(px, (1920, 1080), k1), (1920, 1080), k1), px, atol=0.05)


@pytest.mark.parametrize("k1", [-0.1, -0.05, 0.05])
def test_the_distortion_is_read_from_the_bent_edges_and_up_comes_back(tmp_path, k1):
    """A scene drawn through a lens k1 (a corner moved |k1| x 100 % of the half-diagonal): the
    edges show k1 within 0.01, and with it taken out up comes back within 0.7 degrees."""
    rng = np.random.default_rng(7)
    cam = SceneCamera(28.0, -6.0, 40.0, height_m=1.6)
    segs = scene_segments(cam, rng, verticals=14, horizontals=12, clutter=20, noise_px=0.0)
    edges = _read(tmp_path, segs, k1)
    straight, lens = LD.straightened(edges)
    assert lens.found and lens.k1 == pytest.approx(k1, abs=0.01) and lens.chains >= LD.MIN_CHAINS
    assert lens.cost_share <= LD.MAX_COST_SHARE
    prior = C.up_from_pitch_roll(cam.pitch_deg + 4.0, cam.roll_deg - 2.0)
    vertical = SL.scene_vertical(straight, cam.focal_px, prior)
    assert vertical.found and angle_deg(vertical.up, cam.up()) < 0.7


def test_a_straight_scene_shows_no_distortion(tmp_path):
    """Drawn straight, the same kind of scene gives k1 = 0 and its edges back unchanged."""
    rng = np.random.default_rng(8)
    cam = SceneCamera(15.0, 4.0, 200.0, height_m=1.4)
    edges = _read(tmp_path, scene_segments(cam, rng, noise_px=0.0), 0.0)
    straight, lens = LD.straightened(edges)
    assert not lens.found and lens.k1 == 0.0 and straight is edges


def test_too_few_bent_edges_decide_nothing():
    """Two long edges near the sides, each broken into six pieces bent as a lens would bend
    them, are two chains, fewer than `MIN_CHAINS`: nothing is estimated. No edges: nothing."""
    size = (1280, 720)
    y = np.linspace(100.0, 620.0, 7)
    straight = [np.array([[x, a], [x, b]]) for x in (100.0, 1180.0) for a, b in zip(y[:-1], y[1:])]
    ends = LD.distort(np.array(straight), size, -0.08)
    two = SL.LineSegments(ends, np.zeros(len(ends), int), size, 1)
    assert len(LD.bent_chains(two)) == 2 and not LD.estimate_distortion(two).found
    empty = SL.LineSegments(np.zeros((0, 2, 2)), np.zeros(0, int), size, 8)
    assert LD.estimate_distortion(empty) == LD.LensDistortion()


def test_the_predictor_takes_the_lens_out_of_the_scene_and_the_person(tmp_path, monkeypatch, network_inputs):
    """`Predictor.predict` with the edges of a scene drawn through 10 % barrel distortion, and
    the person's keypoints through the same lens: it reads k1 from the edges (`last_lens`), up
    from the straightened edges comes back within 0.2 degrees (0.05 measured) where the bent
    edges read as found put it more than 0.3 off (0.49), and the networks read the keypoints a
    distortion-free camera would give. A straight scene shows no lens and changes nothing."""
    import torch

    from model import inference as I
    from model.gravity import GravityConfig, GravityEstimate, GravityNet
    from model.keypoints import Keypoints2D
    from model.network import MotioNet, NetworkConfig

    torch.manual_seed(0)
    pred = I.Predictor(MotioNet(NetworkConfig(channels=16, stages=2)).eval(), refine=None,
                       gravity=GravityNet(GravityConfig(channels=8, dilations=(1,))))
    rng = np.random.default_rng(7)
    cam = SceneCamera(28.0, -6.0, 40.0, height_m=1.6)
    segs = scene_segments(cam, rng, verticals=14, horizontals=12, clutter=20, noise_px=0.0)
    prior = GravityEstimate.from_up(C.up_from_pitch_roll(cam.pitch_deg + 4.0, cam.roll_deg - 2.0))
    monkeypatch.setattr(I, "estimate_gravity", lambda net, u, c: prior)
    seen = network_inputs
    px = np.zeros((30, 17, 3))  # a person off to the upper left, where the lens bends more
    px[..., 0], px[..., 1], px[..., 2] = 300.0 + np.linspace(-40, 60, 17), 250.0 + np.linspace(-150, 150, 17), 0.9
    straight_kp = Keypoints2D(px, 30.0, cam.image_size)
    bent_px = px.copy()
    bent_px[..., :2] = LD.distort(px[..., :2], cam.image_size, -0.1)
    bent_kp = Keypoints2D(bent_px, 30.0, cam.image_size)
    pred.predict(straight_kp, focal_px=cam.focal_px)
    assert pred.last_lens is None
    unbent_uv = seen[-1]

    bent = _read(tmp_path, segs, -0.1)
    pred.predict(bent_kp, focal_px=cam.focal_px, scene_lines=bent, pitch_from_lines=True)
    assert pred.last_lens.found and pred.last_lens.k1 == pytest.approx(-0.1, abs=0.01)
    assert angle_deg(pred.last_gravity.up, cam.up()) < 0.2
    as_found = SL.scene_vertical(bent, cam.focal_px, prior.up)
    assert as_found.found and angle_deg(as_found.up, cam.up()) > 0.3
    # The keypoints as read: within 1 px of the distortion-free ones (the lens moved them 12-19 px).
    moved = np.abs(bent_px[..., :2] - px[..., :2]).max()
    assert moved > 10.0
    k = pred.last_lens.k1
    expected = np.abs(LD.undistort(bent_px[..., :2], cam.image_size, k) - px[..., :2]).max()
    assert np.abs(seen[-1] - unbent_uv).max() * cam.focal_px <= expected + 0.01 and expected < 1.0

    straight = _read(tmp_path, segs, 0.0)
    pred.predict(straight_kp, focal_px=cam.focal_px, scene_lines=straight, pitch_from_lines=True)
    assert not pred.last_lens.found
    np.testing.assert_allclose(pred.last_gravity.up, SL.scene_vertical(straight, cam.focal_px, prior.up).up)
    np.testing.assert_array_equal(seen[-1], unbent_uv)


def test_undistort_far_outside_the_frame_stays_finite_and_continuous():
    """A keypoint a detector put far outside the frame: a barrel lens folds the image there and
    has no inverse (at k1 = -0.15 already at 0.99 half-diagonals), so beyond the cap (90 % of the
    fold, at most `MAX_RADIUS`) a point moves by the factor a point at the cap moves by: finite,
    continuous across the cap, in the same direction from the centre; inside it, the inverse."""
    size = (1280, 720)
    half = np.hypot(*size) / 2.0
    centre = np.array([640.0, 360.0])
    direction = np.array([0.8, 0.6])
    for k1 in (LD.K1_GRID.min(), -0.1, 0.05):
        cap = LD.MAX_RADIUS if k1 > 0 else min(LD.MAX_RADIUS, 0.9 * 2.0 / (3.0 * np.sqrt(-3.0 * k1)))
        radii = np.array([0.3, 0.6, cap - 1e-9, cap + 1e-9, 2.0, 5.0])
        px = centre + radii[:, None] * direction * half
        out = LD.undistort(px, size, k1)
        assert np.all(np.isfinite(out))
        along = (out - centre) @ direction / half
        np.testing.assert_allclose((out - centre) - np.outer(along, direction) * half, 0.0, atol=1e-9)
        factor = along / radii
        assert factor[2] == pytest.approx(factor[3], rel=1e-6) == pytest.approx(factor[4]) == pytest.approx(factor[5])
        np.testing.assert_allclose(LD.distort(out[:3], size, k1), px[:3], atol=1e-6)  # inside: the inverse


def test_bent_pieces_are_chains_on_the_lens_curve():
    """`synthetic_scene.bent_pieces`: each edge becomes a chain of pieces end to end whose ends
    lie on the distorted curve, so that undistorted they fall back on the straight edge; the
    estimate reads the lens back from them; k1 = 0 returns the edges unchanged."""
    from model.synthetic_scene import bent_pieces, fixed_camera_frames

    rng = np.random.default_rng(3)
    cam = SceneCamera(20.0, 5.0, 120.0, height_m=1.5)
    edges = fixed_camera_frames(cam, rng, frames=2, noise_px=0.0)
    assert bent_pieces(edges, 0.0) is edges
    bent = bent_pieces(edges, -0.08, piece_px=60.0)
    assert bent.count > edges.count and bent.frames_read == edges.frames_read
    back = LD.undistort(bent.endpoints, edges.image_size, -0.08)
    # Every piece's ends lie on one original edge's line (within 0.01 px).
    a, b = edges.endpoints[:, 0], edges.endpoints[:, 1]
    normal = np.stack([-(b - a)[:, 1], (b - a)[:, 0]], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    dist = np.abs(np.einsum("pkd,ed->pke", back, normal) - np.sum(a * normal, axis=-1))  # (pieces, 2, edges)
    assert np.all(dist.max(axis=1).min(axis=1) < 0.01)
    lens = LD.estimate_distortion(bent)
    assert lens.found and lens.k1 == pytest.approx(-0.08, abs=0.006)
