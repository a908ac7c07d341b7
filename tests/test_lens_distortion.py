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


def test_the_predictor_takes_the_lens_out_of_the_scene_before_reading_up(tmp_path, monkeypatch):
    """`Predictor.predict` with the edges of a scene drawn through 10 % barrel distortion: it
    reads k1 from them (`last_lens`), and up from the straightened edges comes back within
    0.2 degrees (0.05 measured), where the bent edges read as found put it more than 0.3 off
    (0.49). A straight scene shows
    no lens and gives the up its edges give without the step."""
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
    px = np.zeros((30, 17, 3))
    px[..., 0], px[..., 1], px[..., 2] = 640.0 + np.linspace(-40, 60, 17), 360.0 + np.linspace(-150, 150, 17), 0.9
    kp = Keypoints2D(px, 30.0, cam.image_size)

    bent = _read(tmp_path, segs, -0.1)
    pred.predict(kp, focal_px=cam.focal_px, scene_lines=bent, pitch_from_lines=True)
    assert pred.last_lens.found and pred.last_lens.k1 == pytest.approx(-0.1, abs=0.01)
    assert angle_deg(pred.last_gravity.up, cam.up()) < 0.2
    as_found = SL.scene_vertical(bent, cam.focal_px, prior.up)
    assert as_found.found and angle_deg(as_found.up, cam.up()) > 0.3

    straight = _read(tmp_path, segs, 0.0)
    pred.predict(kp, focal_px=cam.focal_px, scene_lines=straight, pitch_from_lines=True)
    assert not pred.last_lens.found
    np.testing.assert_allclose(pred.last_gravity.up, SL.scene_vertical(straight, cam.focal_px, prior.up).up)
    pred.predict(kp, focal_px=cam.focal_px)
    assert pred.last_lens is None
