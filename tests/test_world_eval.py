"""The world-frame evaluation scores the truth as perfect and known errors as themselves."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from model import camera as C
from model import kinematics as K
from model.motion import Motion
from model.sampler import Sampler, SamplerConfig
from model.synthetic import walking_library
from model.world_eval import (clip_world_metrics, combine, contact_slides, f1, yaw_scale_align,
                              yaw_translation_align)


def test_f1_by_hand():
    pred = np.array([1, 1, 0, 0, 1], bool)
    truth = np.array([1, 0, 0, 1, 1], bool)
    assert f1(pred, truth) == pytest.approx(2 * 2 / (3 + 3))
    assert np.isnan(f1(np.zeros(3, bool), np.zeros(3, bool)))


def _leaning_torso(lean_deg: float, azimuth_deg: float) -> np.ndarray:
    """One frame `(1, 17, 3)`: hips at +-0.1 m on X, shoulders 0.5 m away along a direction
    `lean_deg` from +Y, tipped toward azimuth `azimuth_deg` (0 = +Z, 90 = +X)."""
    from model import skeleton as S

    joints = np.zeros((1, 17, 3))
    joints[0, S.JOINT_INDEX["right_hip"]] = [-0.1, 0.0, 0.0]
    joints[0, S.JOINT_INDEX["left_hip"]] = [0.1, 0.0, 0.0]
    lean, az = np.radians(lean_deg), np.radians(azimuth_deg)
    up = 0.5 * np.array([np.sin(lean) * np.sin(az), np.cos(lean), np.sin(lean) * np.cos(az)])
    joints[0, S.JOINT_INDEX["right_shoulder"]] = up + [-0.15, 0.0, 0.0]
    joints[0, S.JOINT_INDEX["left_shoulder"]] = up + [0.15, 0.0, 0.0]
    return joints


def test_torso_lean_errors_by_hand():
    """Both torsos 10 degrees from vertical, one tipped forward (+Z), one sideways (+X): the
    issue's angle-from-vertical error is 0, the angle between them arccos(cos^2 10) = 14.11.
    A 25-degree lean against a 10-degree one the same way: 15 degrees by both."""
    from model.world_eval import torso_lean_errors

    between, from_vertical = torso_lean_errors(_leaning_torso(10.0, 90.0), _leaning_torso(10.0, 0.0))
    assert between[0] == pytest.approx(np.degrees(np.arccos(np.cos(np.radians(10.0)) ** 2)), abs=1e-9)
    assert between[0] == pytest.approx(14.11, abs=0.01) and from_vertical[0] == pytest.approx(0.0, abs=1e-9)
    between, from_vertical = torso_lean_errors(_leaning_torso(25.0, 30.0), _leaning_torso(10.0, 30.0))
    assert between[0] == pytest.approx(15.0, abs=1e-9) and from_vertical[0] == pytest.approx(15.0, abs=1e-9)


def test_yaw_scale_align_undoes_a_known_yaw_and_scale():
    rng = np.random.default_rng(0)
    target = rng.normal(size=(6, 17, 3))
    turned = 0.8 * Rotation.from_rotvec([0, 0.7, 0]).apply(target.reshape(-1, 3)).reshape(target.shape)
    np.testing.assert_allclose(yaw_scale_align(turned, target), target, atol=1e-9)
    # A tilt is not undone: that is what the metric is for.
    tilted = Rotation.from_rotvec([0.2, 0, 0]).apply(target.reshape(-1, 3)).reshape(target.shape)
    assert np.abs(yaw_scale_align(tilted, target) - target).max() > 0.05


def test_yaw_translation_align_undoes_a_known_turn_and_shift():
    rng = np.random.default_rng(3)
    path = np.cumsum(rng.normal(size=(50, 3)) * [0.02, 0.005, 0.02], axis=0)
    moved = Rotation.from_rotvec([0, -1.1, 0]).apply(path) + [2.0, 0.3, -1.0]
    np.testing.assert_allclose(yaw_translation_align(moved, path), path, atol=1e-9)
    # No scale: a path twice as long keeps its error.
    centred = path - path.mean(axis=0)
    doubled = yaw_translation_align(2.0 * centred, centred)
    np.testing.assert_allclose(doubled, 2.0 * centred, atol=1e-9)


def test_contact_slides_by_hand():
    ankles = np.zeros((4, 2, 3))
    ankles[:, 0, 0] = [0.0, 0.003, 0.007, 0.007]  # right: 3, 4, 0 mm steps
    ankles[:, 1, 2] = [0.0, 0.0, 0.010, 0.030]  # left: 0, 10, 20 mm steps
    contact = np.array([[1, 1], [1, 0], [1, 1], [0, 1]], bool)
    # right: steps 0->1 and 1->2 are in contact at both ends; left: only step 2->3.
    np.testing.assert_allclose(np.sort(contact_slides(ankles, contact)), [0.003, 0.004, 0.020])
    assert contact_slides(ankles[:1], contact[:1]).size == 0


class TruthPredictor:
    """Returns the batch's own camera-frame motion: every world-frame error must vanish."""

    def __init__(self, batch, tilt_deg: float = 0.0):
        mm = float(batch.metres_per_unit[0])
        rot = K.expand_rotations(batch.quats[0].double()).numpy()
        self.motion = Motion(bones=batch.bones[0].double().numpy() * mm, rotations=rot,
                             root_positions=batch.true_root()[0].double().numpy() * mm,
                             contacts=batch.contacts[0].double().numpy(), fps=30.0)
        from model.gravity import GravityEstimate

        up = Rotation.from_rotvec([np.deg2rad(tilt_deg), 0, 0]).apply(batch.up[0].double().numpy())
        self.last_gravity = GravityEstimate.from_up(up)

    def predict(self, kp, focal_px=None, height_m=None, progress=None, camera_tilt=None, scene_lines=None,
                pitch_from_lines=False, focal_from_scene=False):
        return self.motion


@pytest.fixture(scope="module")
def wide_batch():
    lib = walking_library(clips=1, frames=90, seed=2)
    cfg = SamplerConfig(own_skeleton_probability=1.0, bone_scale=(1.0, 1.0), mirror_probability=0.0,
                        camera=C.WIDE_CAMERAS)
    return Sampler(lib, cfg, seed=11).sample_clip(lib.clips[0], clean=True)


def test_the_truth_scores_zero(wide_batch):
    parts = [clip_world_metrics(wide_batch, TruthPredictor(wide_batch), foot_ik=False, motion_contacts=False)]
    m = combine(parts)
    # Walking straight, the contacts lie along a line that sets part of world up; the mocap
    # labels admit ankles up to 20 mm off the ground, so that line is level only to ~0.05 deg.
    assert m.torso_lean_error_deg < 0.1 and m.lean_from_vertical_error_deg < 0.1
    assert m.gravity_mpjpe_mm < 1.0 and m.pmpjpe_mm < 0.05
    assert m.up_error_deg < 0.1 and m.pitch_error_median_deg < 0.01 and m.roll_error_median_deg < 0.01
    assert m.contact_f1_right == 1.0 and m.contact_f1_left == 1.0
    assert m.contact_precision == 1.0 and m.contact_recall == 1.0
    assert m.floor_error_mm < 5.0
    # the output's feet sink where the truth's do (the synthetic walker's crude gait puts its
    # ankles below their standing height in a quarter of its stance frames and more of its
    # swing), no more: its floor is placed within 5 mm
    assert m.sunk_share_truth > 0.1 and abs(m.sunk_share - m.sunk_share_truth) < 0.05
    assert abs(m.sunk_mm - m.sunk_truth_mm) < 5.0
    assert sum(m.up_from.values()) == 1
    # Left where to_world put it, the path through the room and its jitter are the truth's, and
    # a planted foot skates exactly as much as the mocap's does (the synthetic walker's do).
    placed = combine([clip_world_metrics(wide_batch, TruthPredictor(wide_batch), foot_ik=False,
                                         motion_contacts=False, keep_planted=False)])
    assert placed.root_error_mm < 1e-6 and placed.root_accel_error_mm < 0.01  # float32 mocap
    assert placed.foot_slide_mm == pytest.approx(placed.foot_slide_truth_mm, rel=1e-6)
    assert placed.foot_slide_truth_mm > 1.0
    # The slide onto the floor (`planted`) moves the body along its camera ray: the metric sees it.
    assert 1.0 < m.root_error_mm < 50.0


def test_motion_contacts_cost_little_on_a_perfect_motion(wide_batch):
    """The motion rule's tolerances are set for the network's noisy ankles, so on the true
    motion they add contacts around heel strike and toe off, but keep every true one."""
    part = clip_world_metrics(wide_batch, TruthPredictor(wide_batch), foot_ik=False)
    m = combine([part])
    assert 0.85 < m.contact_f1_right < 1.0 and 0.85 < m.contact_f1_left < 1.0
    assert part["said"][part["truth"]].all()
    assert m.contact_recall == 1.0 and 0.7 < m.contact_precision < 1.0


def test_a_wrong_gravity_shows_as_lean_and_up_error(wide_batch):
    """The same motion, world up estimated 8 degrees off and no contacts to correct it: the
    torso-lean and up errors read about 8 degrees, and the pitch error about 8 too."""
    pred = TruthPredictor(wide_batch, tilt_deg=8.0)
    pred.motion = pred.motion.with_(contacts=np.zeros_like(pred.motion.contacts))
    m = combine([clip_world_metrics(wide_batch, pred, foot_ik=False)])
    up = wide_batch.up[0].double().numpy()
    tilted = Rotation.from_rotvec([np.deg2rad(8.0), 0, 0]).apply(up)
    assert m.up_error_deg == pytest.approx(np.degrees(np.arccos(up @ tilted)), abs=1e-3)
    assert 7.0 < m.up_error_deg <= 8.0
    assert 5.0 < m.torso_lean_error_deg < 8.5
    assert 0.0 < m.lean_from_vertical_error_deg <= m.torso_lean_error_deg
    assert m.gravity_mpjpe_mm > 20.0
    assert m.pmpjpe_mm < 0.05  # the pose itself is perfect: PA-MPJPE cannot see a tilt
    assert m.up_from == {"gravity": 1}


def test_per_clip_summaries_agree_with_the_pooled_metrics(wide_batch):
    """One clip's summary carries the same numbers as the pooled metrics of that clip alone,
    and `evaluate_world` hands one summary per clip, named, in library order."""
    from model.world_eval import clip_summary, evaluate_world

    pred = TruthPredictor(wide_batch, tilt_deg=8.0)
    pred.motion = pred.motion.with_(contacts=np.zeros_like(pred.motion.contacts))
    part = clip_world_metrics(wide_batch, pred, foot_ik=False)
    m, one = combine([part]), clip_summary("walk0", part)
    assert one["lean_deg"] == pytest.approx(m.torso_lean_error_deg)
    assert one["gravity_mpjpe_mm"] == pytest.approx(m.gravity_mpjpe_mm)
    assert one["up_error_deg"] == pytest.approx(m.up_error_deg) and 7.0 < one["up_error_deg"] <= 8.0
    assert one["floor_error_mm"] == pytest.approx(m.floor_error_mm)
    assert one["contact_f1_right"] == 0.0 and one["frames"] == 90 and one["up_from"] == "gravity"
    assert one["network"] == ""  # a predictor that does not name its network
    pred.last_network = "high-view"
    assert clip_summary("walk0", clip_world_metrics(wide_batch, pred, foot_ik=False))["network"] == "high-view"


def test_evaluate_world_hands_one_summary_per_clip_in_order(monkeypatch):
    import model.world_eval as WE

    lib = walking_library(clips=2, frames=40, seed=5)
    leans = iter([np.full(40, 2.0), np.full(40, 6.0)])
    pitches = iter([10.0, 45.0])

    def canned(batch, predictor, *args, **kwargs):
        n = batch.uv.shape[1]
        lean = next(leans)
        return {"gravity_mpjpe": np.full(n, 50.0), "lean": lean, "lean_from_vertical": lean / 2,
                "pmpjpe": np.full(n, 40.0),
                "up": 3.0, "pitch": 1.0, "roll": 2.0, "said": np.ones((n, 2), bool),
                "truth": np.ones((n, 2), bool), "floor": np.full(2 * n, 10.0), "slide": np.full(2 * n, 1.0),
                "sunk": np.zeros(2 * n), "sunk_truth": np.zeros(2 * n),
                "slide_truth": np.full(2 * n, 0.5), "root": np.full(n, 30.0), "root_accel": np.full(n, 2.0),
                "method": "gravity", "camera_pitch": next(pitches)}

    monkeypatch.setattr(WE, "clip_world_metrics", canned)
    clips: list[dict] = []
    pooled = WE.evaluate_world(lib, predictor=None, per_clip=clips)
    assert [c["clip"] for c in clips] == [c.name for c in lib.clips]
    assert [c["lean_deg"] for c in clips] == [2.0, 6.0] and pooled.torso_lean_error_deg == pytest.approx(4.0)
    assert [c["lean_from_vertical_deg"] for c in clips] == [1.0, 3.0]
    assert pooled.lean_from_vertical_error_deg == pytest.approx(2.0)
    assert [c["camera_pitch_deg"] for c in clips] == [10.0, 45.0]
    bands = pooled.torso_lean_by_pitch_deg
    assert np.isnan(bands["-90..0"]) and bands["0..30"] == 2.0 and bands["30..90"] == 6.0
    assert all(c["contact_f1_left"] == 1.0 and c["floor_error_mm"] == 10.0 for c in clips)
    assert all(c["foot_slide_mm"] == 1.0 and c["root_error_mm"] == 30.0 for c in clips)
    assert pooled.foot_slide_mm == 1.0 and pooled.foot_slide_truth_mm == 0.5
    assert pooled.root_error_mm == 30.0 and pooled.root_accel_error_mm == 2.0


def test_contact_precision_and_recall_by_hand():
    """Right foot: said 1,1,0,0 against truth 1,0,1,0; left: said 1,0,0,0 against 1,0,0,0.
    Pooled: 2 of 3 said are true (precision 2/3), 2 of 3 true are said (recall 2/3); F1 right
    1/2, left 1."""
    said = np.array([[1, 1], [1, 0], [0, 0], [0, 0]], dtype=bool)
    truth = np.array([[1, 1], [0, 0], [1, 0], [0, 0]], dtype=bool)
    part = {"gravity_mpjpe": np.zeros(4), "lean": np.zeros(4), "lean_from_vertical": np.zeros(4),
            "pmpjpe": np.zeros(4), "up": 0.0,
            "pitch": 0.0, "roll": 0.0, "said": said, "truth": truth, "floor": np.zeros(3), "method": "gravity",
            "camera_pitch": 0.0, "slide": np.zeros(0), "slide_truth": np.zeros(0), "root": np.zeros(4),
            "root_accel": np.zeros(2), "sunk": np.array([0.0, 0.03, 0.01, 0.05, 0.0, 0.021, 0.0, 0.0]),
            "sunk_truth": np.array([0.0, 0.0, 0.025, 0.0, 0.0, 0.0, 0.0, 0.0])}
    m = combine([part])
    # three of eight ankle-frames more than 2 cm down; mean depth (0.03 + 0.01 + 0.05 + 0.021) / 8 m
    assert m.sunk_share == pytest.approx(3 / 8) and m.sunk_mm == pytest.approx(1000 * 0.111 / 8)
    assert m.sunk_share_truth == pytest.approx(1 / 8) and m.sunk_truth_mm == pytest.approx(1000 * 0.025 / 8)
    assert m.contact_precision == pytest.approx(2 / 3) and m.contact_recall == pytest.approx(2 / 3)
    assert m.contact_f1_right == pytest.approx(0.5) and m.contact_f1_left == pytest.approx(1.0)
    assert np.isnan(m.foot_slide_mm)  # no two consecutive contact frames to slide between
    none_said = combine([{**part, "said": np.zeros_like(said)}])
    assert np.isnan(none_said.contact_precision) and none_said.contact_recall == 0.0


def test_a_lens_bends_the_keypoints_and_the_scene_handed_over(wide_batch):
    """scene "edges~K1": the predictor gets the keypoints a lens with radial distortion K1 shows
    (`lens_distortion.distort` of the straight ones) and the scene's edges as chains of pieces
    bent by the same lens (`synthetic_scene.bent_pieces`); the person and the scene are the ones
    "edges" hands over."""
    from model.lens_distortion import distort, undistort
    from model.world_eval import IMAGE_SIZE

    class Recording(TruthPredictor):
        def predict(self, kp, **kw):
            self.calls = getattr(self, "calls", []) + [(kp, kw["scene_lines"])]
            return self.motion

    pred = Recording(wide_batch)
    clip_world_metrics(wide_batch, pred, foot_ik=False, scene="edges", scene_seed=4)
    clip_world_metrics(wide_batch, pred, foot_ik=False, scene="edges~-0.1", scene_seed=4)
    (kp, edges), (bent_kp, bent_edges) = pred.calls
    seen = kp.points[..., 2] > 0
    np.testing.assert_allclose(bent_kp.points[..., 2], kp.points[..., 2])
    np.testing.assert_allclose(bent_kp.points[seen][:, :2], distort(kp.points[seen][:, :2], IMAGE_SIZE, -0.1))
    assert bent_edges.count > edges.count
    ends = undistort(bent_edges.endpoints, IMAGE_SIZE, -0.1)
    assert ends[:, 0].min() >= edges.endpoints[..., 0].min() - 1.0 and ends[:, 0].max() <= edges.endpoints[..., 0].max() + 1.0
