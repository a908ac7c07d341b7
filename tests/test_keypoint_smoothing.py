"""Temporal smoothing of the model inputs (model/keypoint_smoothing.py): exact on polynomial
motion, quieter on white noise, and nothing mixed across a missing joint's frames."""

from __future__ import annotations

import numpy as np
import pytest

from model import detector_jitter as DJ
from model.keypoint_smoothing import WINDOW_FRAMES, smooth_if_shaky, smooth_keypoints
from model.mask_runs import true_runs


def seen_runs(seen: np.ndarray) -> list[tuple[int, int]]:
    """`true_runs` as (start, end) pairs."""
    return [(int(a), int(b)) for a, b in zip(*true_runs(seen))]


def parabola_track(T: int = 60) -> np.ndarray:
    """Every joint on its own parabola in time `(T, 17, 2)`."""
    t = np.arange(T, dtype=np.float64)[:, None, None]
    a = np.linspace(-0.01, 0.01, 17)[None, :, None]
    return 0.1 + 0.02 * t + a * t ** 2 * np.array([1.0, -0.5])


def test_runs_of_seen_frames():
    assert seen_runs(np.array([0, 1, 1, 0, 0, 1, 0, 1, 1, 1], bool)) == [(1, 3), (5, 6), (7, 10)]
    assert seen_runs(np.zeros(4, bool)) == []
    assert seen_runs(np.ones(3, bool)) == [(0, 3)]


@pytest.mark.parametrize("window", [5, 7])
def test_motion_within_the_polynomial_passes_unchanged(window):
    uv = parabola_track()
    out = smooth_keypoints(uv, np.ones(uv.shape[:2]), window)
    np.testing.assert_allclose(out, uv, atol=1e-12)


def test_white_noise_is_quieter_by_the_filters_gain():
    rng = np.random.default_rng(0)
    figure = np.zeros((17, 2))
    figure[:, 1] = np.linspace(0.0, 1.0, 17)  # a still figure one unit tall
    noise = rng.standard_normal((4000, 17, 2)) * 0.01
    uv = figure[None] + noise
    out = smooth_keypoints(uv, np.ones(uv.shape[:2]), 5)
    # A 5-point quadratic Savitzky-Golay filter has coefficients (-3, 12, 17, 12, -3) / 35:
    # white noise keeps sqrt(sum c^2) = sqrt(17 / 35) of its deviation,
    c = np.array([-3.0, 12.0, 17.0, 12.0, -3.0]) / 35.0
    assert (out - figure).std() / noise.std() == pytest.approx(np.sqrt(np.sum(c ** 2)), rel=0.02)
    # and of its second difference (-1/2, 1, -1/2), the share the two filters in a row keep.
    both = np.convolve(c, [-0.5, 1.0, -0.5])
    conf = np.ones(uv.shape[:2])
    ratio = DJ.second_difference_median(out, conf) / DJ.second_difference_median(uv, conf)
    np.testing.assert_allclose(ratio, np.sqrt(np.sum(both ** 2) / 1.5), rtol=0.06)


def test_missing_frames_are_neither_used_nor_changed():
    uv = parabola_track(30)
    conf = np.ones(uv.shape[:2])
    conf[10, 4] = 0.0  # joint 4 missed on frame 10: two runs, 0-9 and 11-29
    uv[10, 4] = (50.0, -50.0)  # a placeholder far away that must not leak into the runs
    conf[:, 6] = 0.0
    conf[::2, 6] = 1.0  # joint 6 seen on every other frame: runs of one, left as they are
    noisy = uv + np.random.default_rng(1).standard_normal(uv.shape) * 1e-3 * (conf > 0)[..., None]
    out = smooth_keypoints(noisy, conf, 5)
    np.testing.assert_array_equal(out[10, 4], noisy[10, 4])
    np.testing.assert_array_equal(out[:, 6], noisy[:, 6])
    assert np.abs(out[:10, 4] - uv[:10, 4]).max() < 5e-3 and np.abs(out[11:, 4] - uv[11:, 4]).max() < 5e-3
    # A run shorter than the window is left alone too.
    conf2 = np.ones(uv.shape[:2])
    conf2[3:, 0] = 0.0
    np.testing.assert_array_equal(smooth_keypoints(noisy, conf2, 5)[:3, 0], noisy[:3, 0])


@pytest.mark.parametrize("window", [3, 5, 7, 9])
def test_equals_scipy_savgol_run_by_run(window):
    """The vectorised filter against scipy's `savgol_filter(mode="interp")` applied to each run
    of seen frames on its own, with gaps at random and runs of every length."""
    from scipy.signal import savgol_filter

    rng = np.random.default_rng(window)
    T = 300
    uv = rng.standard_normal((T, 17, 2))
    conf = (rng.random((T, 17)) > 0.06).astype(np.float64)
    conf[:40, 3] = 1.0  # one long run at the clip's start, and one ending at its end
    conf[-window:, 3] = 1.0
    expected = uv.copy()
    for j in range(17):
        for start, end in seen_runs(conf[:, j] > 0):
            if end - start >= window:
                expected[start:end, j] = savgol_filter(uv[start:end, j], window, 2, axis=0, mode="interp")
    np.testing.assert_allclose(smooth_keypoints(uv, conf, window), expected, atol=1e-12)


def test_window_one_is_a_copy_and_bad_windows_are_refused():
    uv = parabola_track(10)
    conf = np.ones(uv.shape[:2])
    out = smooth_keypoints(uv, conf, 1)
    assert out is not uv
    np.testing.assert_array_equal(out, uv)
    with pytest.raises(ValueError):
        smooth_keypoints(uv, conf, 4)
    with pytest.raises(ValueError):
        smooth_keypoints(uv, conf, 3, polyorder=3)
    with pytest.raises(ValueError):
        smooth_keypoints(uv[:, :16], conf[:, :16], 5)


def test_the_predictor_and_evaluation_read_the_smoothed_inputs(network_inputs):
    """`Predictor.predict` hands every network the keypoints smoothed over `keypoint_window`
    frames (the shipped default, `keypoint_smoothing.WINDOW_FRAMES`), and `--no-smooth-keypoints` (window 0) the
    keypoints as normalised; `evaluate.predict_clip` reads them the same way."""
    import torch

    from model import camera as C
    from model import inference as I
    from model.evaluate import predict_clip
    from model.keypoints import Keypoints2D
    from model.network import MotioNet, NetworkConfig
    from model.synthetic import walking_library
    from model.sampler import Sampler, SamplerConfig

    torch.manual_seed(0)
    pred = I.Predictor(MotioNet(NetworkConfig(channels=16, stages=2)).eval(), refine=None)
    assert pred.keypoint_window == WINDOW_FRAMES == 7
    rng = np.random.default_rng(3)
    px = np.zeros((40, 17, 3))
    px[..., 0] = 320.0 + np.linspace(-40, 40, 17) + rng.normal(0, 2.0, (40, 17))
    px[..., 1] = 240.0 + np.linspace(-120, 120, 17) + rng.normal(0, 2.0, (40, 17))
    px[..., 2] = 0.9
    kp = Keypoints2D(px, 30.0, (640, 480))
    focal = C.default_focal_px(kp.image_size)
    plain = C.pixels_to_normalised(px[..., :2], kp.image_size, focal)
    pred.predict(kp, estimate_up=False)
    np.testing.assert_allclose(network_inputs[-1], smooth_keypoints(plain, px[..., 2], 7), atol=1e-9)
    assert pred.last_smoothed and pred.last_keypoint_jitter > 0.005  # 2 px on a 240 px body
    pred.keypoint_window = 0
    pred.predict(kp, estimate_up=False)
    np.testing.assert_allclose(network_inputs[-1], plain, atol=1e-9)

    assert pred.last_smoothed is False and pred.last_keypoint_jitter > 0.005

    # Evaluation reads its 2D through the same function: smoothed by default (every clip,
    # `SMOOTH_ABOVE` 0), and with the switch at 5 per mille the sampler's noisy 2D, steadier
    # than that, is read as it is.
    assert I.SMOOTH_ABOVE == 0.0
    lib = walking_library(clips=1, frames=60)
    batch = Sampler(lib, SamplerConfig(own_skeleton_probability=1.0), seed=0).sample_clip(lib.clips[0], clean=False)
    uv, conf = batch.uv[0].numpy().astype(np.float64), batch.confidence[0].numpy().astype(np.float64)
    pred.keypoint_window = 7
    predict_clip(batch, pred)
    np.testing.assert_allclose(network_inputs[-1], smooth_keypoints(uv, conf, 7), atol=1e-6)
    pred.smooth_above = 0.005
    predict_clip(batch, pred)
    np.testing.assert_allclose(network_inputs[-1], uv, atol=1e-6)


def test_only_clips_that_shake_more_than_a_threshold_are_smoothed():
    """`smooth_if_shaky` at 5 per mille (rule 31's threshold, not the default): steady 2D
    passes unchanged, a real detector's level is smoothed, too short a clip is not measured."""
    from model import detector_jitter as DJ

    rng = np.random.default_rng(5)
    figure = np.zeros((80, 17, 2))
    figure[..., 1] = np.linspace(0.0, 1.0, 17)
    conf = np.ones((80, 17))
    steady = figure + rng.standard_normal(figure.shape) * 0.002  # second differences ~2.9 per mille
    shaky = figure + rng.standard_normal(figure.shape) * 0.006  # ~8.7, a real detector's
    out, jitter, smoothed = smooth_if_shaky(steady, conf, 7, 0.005)
    assert not smoothed and jitter < 0.005
    np.testing.assert_array_equal(out, steady)
    out, jitter, smoothed = smooth_if_shaky(shaky, conf, 7, 0.005)
    assert smoothed and jitter == pytest.approx(DJ.clip_jitter(np.concatenate([shaky, conf[..., None]], -1)))
    np.testing.assert_array_equal(out, smooth_keypoints(shaky, conf, 7))
    assert smooth_if_shaky(shaky, conf, 1, 0.005)[2] is False  # the smoothing off
    assert smooth_if_shaky(shaky[:2], conf[:2], 7, 0.005)[1:] == (None, False)


@pytest.mark.parametrize("clean", [True, False])
def test_the_sampler_smooths_its_2d_as_inference_does(clean):
    """`SamplerConfig.smooth_window`: the same draw as without it, then `smooth_keypoints`, so a
    network trained on it reads what `Predictor.predict` hands it; `motionet train
    --smooth-keypoints N` sets it (and `--jitter X` the jitter) for training and validation."""
    from dataclasses import replace

    from model.sampler import Sampler, SamplerConfig
    from model.synthetic import walking_library
    from model.train import TrainConfig, Trainer

    lib = walking_library(clips=2, frames=80)
    cfg = SamplerConfig(own_skeleton_probability=1.0)
    plain = Sampler(lib, cfg, seed=4).sample_clip(lib.clips[1], clean=clean)
    smoothed = Sampler(lib, replace(cfg, smooth_window=7), seed=4).sample_clip(lib.clips[1], clean=clean)
    np.testing.assert_array_equal(smoothed.confidence.numpy(), plain.confidence.numpy())
    expected = smooth_keypoints(plain.uv[0].numpy(), plain.confidence[0].numpy(), 7)
    np.testing.assert_allclose(smoothed.uv[0].numpy(), expected, atol=1e-6)
    made = Trainer.sampler_config(TrainConfig(data=("x",), out="y", jitter=1.0, smooth_window=7))
    assert made.smooth_window == 7 and made.jitter is not None and made.jitter.sigma.max() > 0
    assert Trainer.sampler_config(TrainConfig(data=("x",), out="y")).jitter is None


def test_view_training_and_its_scores_read_the_2d_as_inference_does(capsys):
    """`python -m model.view_train --jitter X --smooth-keypoints N`: the training sampler and
    the validation score's sampler both shake and smooth (the score's jitter only when asked)."""
    from model import view_train as VT
    from model.synthetic import walking_library

    lib = walking_library(1, 60, seed=0)
    cameras = VT.ViewTrainConfig().cameras
    train = VT._sampler(lib, cameras, seed=0, jitter=1.0, smooth_window=7).config
    assert train.smooth_window == 7 and train.jitter is not None
    score = VT._sampler(lib, cameras, seed=0, evaluation=True, smooth_window=7).config
    assert score.smooth_window == 7 and score.jitter is None
    assert VT._sampler(lib, cameras, seed=0).config.smooth_window == 0
    for bad in (["--smooth-keypoints", "4"], ["--jitter", "-1"]):
        with pytest.raises(SystemExit) as e:
            VT.main(["--data", "nowhere", "--out", "nowhere", *bad])
        assert e.value.code == 2 and bad[0] in capsys.readouterr().err
