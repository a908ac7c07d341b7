"""`model.evaluate` beyond MotioNet: position-only predictors scored by the same code (the
position-lifter baseline of issue 20), and the short-clip / non-upright subsets of the report."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from model import skeleton as S
from model.evaluate import EVALUATION_SAMPLES, SHORT_CLIP_FRAMES, evaluate, non_upright_frames, subsets
from model.inference import Predictor
from model.network import MotioNet, NetworkConfig
from model.sampler import Batch, Sampler
from model.synthetic import walking_library


class OracleLifter:
    """A `PositionPredictor` that looks the true positions up by the 2D it is given, and returns
    them scaled and, optionally, turned about the camera's vertical axis by `yaw_deg`."""

    refine = None
    source = "oracle"

    def __init__(self, library, seed: int, scale: float = 1.0, yaw_deg: float = 0.0):
        self.truth = {}
        for clean in (True, False):  # the samples `evaluate` will draw, drawn the same way
            sampler = Sampler(library, EVALUATION_SAMPLES, seed=seed)
            for clip in library.clips:
                b = sampler.sample_clip(clip, clean=clean)
                self.truth[b.uv[0].numpy().astype(np.float64).tobytes()] = b.positions[0].numpy().astype(np.float64)
        self.turn = Rotation.from_euler("y", yaw_deg, degrees=True).as_matrix() * scale

    def predict_positions(self, uv, confidence):
        return self.truth[np.asarray(uv, dtype=np.float64).tobytes()] @ self.turn.T


def test_position_predictor_with_the_truth_scores_zero():
    library = walking_library(2, 90, seed=4)
    report = evaluate(library, OracleLifter(library, seed=1, scale=2.5), seed=1)
    for metrics in (report.clean, report.noisy):
        assert metrics.mpjpe_mm < 1e-3 and metrics.pmpjpe_mm < 1e-3  # the stature rescale undoes x2.5
        assert metrics.bone_error_mm < 1e-3
        # What a position-only predictor cannot say is NaN, never a made-up number.
        assert np.isnan(metrics.contact_accuracy) and np.isnan(metrics.foot_skating_mm)
        assert np.isnan(metrics.rotation_velocity_w1_deg)
        assert metrics.true_foot_skating_mm > 0
        assert metrics.acceleration_error_mm < 1e-3
    assert report.refined is False and report.weights == "oracle"


class JitteryLifter(OracleLifter):
    """The truth with every other frame moved `step` skeleton units along x."""

    step = 0.01

    def predict_positions(self, uv, confidence):
        out = super().predict_positions(uv, confidence).copy()
        out[1::2, 1:, 0] += self.step  # every joint but the root, whose position is subtracted
        return out


def test_acceleration_error_counts_jitter_that_barely_moves_mpjpe():
    library = walking_library(2, 90, seed=4)
    report = evaluate(library, JitteryLifter(library, seed=1), seed=1)
    # Alternating offsets d give second differences of +-2d on 16 of 17 joints: the mean
    # acceleration error is 2 d * 16/17, and MPJPE half of d * 16/17 (every other frame moves).
    for metrics, clean in ((report.clean, True), (report.noisy, False)):
        sampler = Sampler(library, EVALUATION_SAMPLES, seed=1)
        mm = float(sampler.sample_clip(library.clips[0], clean=clean).metres_per_unit[0]) * 1000.0
        d = JitteryLifter.step * mm
        assert metrics.acceleration_error_mm == pytest.approx(2 * d * 16 / 17, rel=0.02)
        assert metrics.mpjpe_mm == pytest.approx(0.5 * d * 16 / 17, rel=0.05)


def test_a_turned_body_costs_mpjpe_but_not_pmpjpe():
    library = walking_library(2, 90, seed=4)
    report = evaluate(library, OracleLifter(library, seed=1, yaw_deg=30.0), seed=1)
    assert report.clean.pmpjpe_mm < 1e-3
    # Each joint moves by 2 r sin(15 deg) for its distance r from the vertical axis through the
    # root: tens of millimetres for a body about 0.2 m wide.
    assert report.clean.mpjpe_mm > 20.0


def test_world_metrics_refuse_a_position_predictor():
    library = walking_library(1, 60, seed=4)
    with pytest.raises(ValueError, match="Predictor"):
        evaluate(library, OracleLifter(library, seed=1), seed=1, world=True)


def _batch(positions: np.ndarray, up=(0.0, 1.0, 0.0), bones=None) -> Batch:
    T = positions.shape[0]
    bones = np.full(S.NUM_BONES, 0.25) if bones is None else bones
    zeros = torch.zeros
    return Batch(uv=zeros(1, T, 17, 2), confidence=torch.ones(1, T, 17), bones=torch.tensor(bones[None]),
                 quats=zeros(1, T, 12, 4), positions=torch.tensor(positions[None]), root=zeros(1, T, 3),
                 depth=torch.ones(1, T), contacts=zeros(1, T, 2), metres_per_unit=torch.ones(1),
                 up=torch.tensor(np.asarray(up, dtype=np.float64)[None]))


def test_non_upright_by_hand():
    bones = np.full(S.NUM_BONES, 0.25)
    stand = S.tpose_positions(bones)
    leg = 0.5  # upper + lower leg
    squat = stand.copy()
    for knee, ankle in ((S.JOINT_INDEX["right_knee"], S.JOINT_INDEX["right_ankle"]),
                        (S.JOINT_INDEX["left_knee"], S.JOINT_INDEX["left_ankle"])):
        squat[knee, 1], squat[ankle, 1] = -0.1, -0.5 * leg  # root 0.25 above the ankles: < 0.6 x 0.5
    lying = stand @ Rotation.from_euler("x", 90, degrees=True).as_matrix().T
    leaning = stand @ Rotation.from_euler("x", 40, degrees=True).as_matrix().T  # 40 deg < 45: upright
    positions = np.stack([stand, squat, lying, leaning])
    assert non_upright_frames(_batch(positions, bones=bones)).tolist() == [False, True, True, False]
    # The same standing body seen by a camera rolled 90 degrees is still standing.
    rolled = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    seen = positions @ rolled.T
    assert non_upright_frames(_batch(seen, up=rolled @ [0.0, 1.0, 0.0], bones=bones)).tolist() == [False, True, True, False]


def test_subsets_split_frames_by_clip_length_and_pose():
    short, long_ = SHORT_CLIP_FRAMES, SHORT_CLIP_FRAMES + 1
    parts = [
        {"mpjpe": np.full(short, 10.0), "pmpjpe": np.full(short, 5.0), "non_upright": np.arange(short) < 30},
        {"mpjpe": np.full(long_, 20.0), "pmpjpe": np.full(long_, 8.0), "non_upright": np.zeros(long_, dtype=bool)},
    ]
    parts[0]["mpjpe"][:30] = 40.0
    got = subsets(parts, [short, long_])
    assert (got["short_clips"].clips, got["short_clips"].frames) == (1, short)
    assert got["short_clips"].mpjpe_mm == pytest.approx((30 * 40 + (short - 30) * 10) / short)
    assert (got["long_clips"].frames, got["long_clips"].pmpjpe_mm) == (long_, 8.0)
    assert (got["non_upright"].clips, got["non_upright"].frames, got["non_upright"].mpjpe_mm) == (1, 30, 40.0)
    assert got["upright"].frames == short + long_ - 30
    assert got["upright"].mpjpe_mm == pytest.approx(((short - 30) * 10 + long_ * 20) / (short + long_ - 30))


def test_report_has_subsets_for_motionet():
    torch.manual_seed(0)
    predictor = Predictor(MotioNet(NetworkConfig(channels=16, stages=2)).eval(), source="random-init", refine=None)
    report = evaluate(walking_library(2, 90, seed=4), predictor, seed=1)
    for groups, metrics in ((report.subsets_clean, report.clean), (report.subsets_noisy, report.noisy)):
        assert groups["short_clips"].frames == 180 and groups["long_clips"].frames == 0
        assert groups["long_clips"].mpjpe_mm is None
        assert groups["short_clips"].mpjpe_mm == pytest.approx(metrics.mpjpe_mm)
        assert groups["upright"].frames + groups["non_upright"].frames == 180
    assert "subsets_noisy" in report.to_dict()
