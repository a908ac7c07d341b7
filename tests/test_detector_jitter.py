"""The real detector's jitter model (model/detector_jitter.py): its statistic against hand
values, the fit's inverse, the shipped file, and the sampler's use of it."""

from __future__ import annotations

import numpy as np
import pytest

from model import detector_jitter as DJ
from model import skeleton as S


def still_person(T: int = 400, height: float = 200.0) -> tuple[np.ndarray, np.ndarray]:
    """A motionless 17-joint figure `(T, 17, 2)` spanning `height` px vertically, all seen."""
    base = np.zeros((S.NUM_JOINTS, 2))
    base[:, 1] = np.linspace(0.0, height, S.NUM_JOINTS)
    base[:, 0] = np.linspace(-20.0, 20.0, S.NUM_JOINTS)
    return np.repeat(base[None], T, axis=0), np.ones((T, S.NUM_JOINTS))


def test_median_per_sigma_matches_simulated_white_noise():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((200_000, 2))
    d = np.linalg.norm(x[1:-1] - 0.5 * (x[:-2] + x[2:]), axis=-1)
    assert np.median(d) == pytest.approx(DJ.MEDIAN_PER_SIGMA, rel=0.01)
    assert DJ.MEDIAN_PER_SIGMA == pytest.approx(1.4419, abs=1e-3)


def test_second_difference_of_hand_made_tracks():
    xy, conf = still_person(T=5, height=100.0)
    assert np.all(DJ.second_difference_median(xy, conf) == 0.0)  # still: no jitter
    # A joint at constant velocity has no second difference; one that steps out and back on
    # frame 2 has |(3, 4)| = 5 px there and 2.5 px on frames 1 and 3 (median of 2.5, 5, 2.5).
    xy[:, 3, 0] += np.arange(5) * 7.0
    xy[2, 5] += (3.0, 4.0)
    got = DJ.second_difference_median(xy, conf)
    assert got[3] == 0.0
    assert got[5] == pytest.approx(2.5 / 100.0)


def test_missing_joints_are_left_out_and_all_missing_is_nan():
    xy, conf = still_person(T=6)
    xy[2, 4] = (500.0, 500.0)  # a missed joint's coordinates are meaningless
    conf[2, 4] = 0.0
    conf[:, 7] = 0.0
    got = DJ.second_difference_median(xy, conf)
    assert got[4] == 0.0
    assert np.isnan(got[7])


def test_add_jitter_then_measure_recovers_sigma():
    xy, conf = still_person(T=3000, height=250.0)
    sigma = np.linspace(0.002, 0.01, S.NUM_JOINTS)
    jitter = DJ.DetectorJitter(sigma)
    shaken = DJ.add_jitter(xy[None], conf[None], jitter, np.random.default_rng(1))[0]
    measured = DJ.second_difference_median(shaken, conf) / DJ.MEDIAN_PER_SIGMA
    # The body height is measured on the shaken points, a little taller than 250 px.
    np.testing.assert_allclose(measured, sigma, rtol=0.06)


def test_add_jitter_leaves_missing_joints():
    xy, conf = still_person(T=50)
    conf[:, 2] = 0.0
    shaken = DJ.add_jitter(xy[None], conf[None], DJ.DetectorJitter(np.full(17, 0.01)), np.random.default_rng(2))[0]
    np.testing.assert_array_equal(shaken[:, 2], xy[:, 2])
    assert np.abs(shaken[:, 3] - xy[:, 3]).max() > 0


def test_fit_inverts_the_statistic_in_quadrature():
    baseline = np.full(17, 0.003)
    target = np.full(17, 0.005)
    got = DJ.fit_jitter([target * 0.8, target * 1.2], baseline)  # pooled mean: target
    np.testing.assert_allclose(got.sigma, 0.004 / DJ.MEDIAN_PER_SIGMA)
    # A real source quieter than the baseline adds nothing rather than a negative variance.
    assert np.all(DJ.fit_jitter([baseline * 0.5], baseline).sigma == 0.0)


def test_bad_sigma_is_refused():
    with pytest.raises(ValueError):
        DJ.DetectorJitter(np.full(16, 0.01))
    with pytest.raises(ValueError):
        DJ.DetectorJitter(np.full(17, -0.01))


def test_shipped_fit_round_trips_and_is_plausible(tmp_path):
    shipped = DJ.load_jitter()
    # Real detectors shake their ends more than their torso (bench/fit_detector_jitter.py).
    assert shipped.sigma[list(S.FEET)].min() > shipped.sigma[S.JOINT_NAMES.index("spine")]
    assert 0.001 < shipped.sigma.min() and shipped.sigma.max() < 0.03
    DJ.save_jitter(shipped.scaled(2.0), tmp_path / "j.json")
    np.testing.assert_allclose(DJ.load_jitter(tmp_path / "j.json").sigma, 2.0 * shipped.sigma, atol=1e-6)


def test_sampler_jitter_keeps_cameras_and_clean_samples():
    from dataclasses import replace

    from model.sampler import Sampler, SamplerConfig
    from model.synthetic import walking_library

    tiny_library = walking_library()

    cfg = SamplerConfig(own_skeleton_probability=1.0, bone_scale=(1.0, 1.0), mirror_probability=0.0)
    jitter = DJ.DetectorJitter(np.full(17, 0.01))
    plain = Sampler(tiny_library, cfg, seed=3)
    shaken = Sampler(tiny_library, replace(cfg, jitter=jitter), seed=3)
    clip = tiny_library.clips[0]
    a, b = plain.sample_clip(clip, clean=False), shaken.sample_clip(clip, clean=False)
    # Same camera, pose and confidences: only the 2D positions of the seen joints move.
    np.testing.assert_array_equal(a.up.numpy(), b.up.numpy())
    np.testing.assert_array_equal(a.confidence.numpy(), b.confidence.numpy())
    seen = a.confidence.numpy() > 0
    moved = np.linalg.norm((b.uv - a.uv).numpy(), axis=-1)
    assert np.all(moved[~seen] == 0.0) and np.median(moved[seen]) > 0
    # And the next clip's camera is the same as without jitter: its draws are its own.
    np.testing.assert_array_equal(plain.sample_clip(clip, clean=True).up.numpy(),
                                  shaken.sample_clip(clip, clean=True).up.numpy())
    np.testing.assert_array_equal(plain.sample_clip(clip, clean=True).uv.numpy(),
                                  shaken.sample_clip(clip, clean=True).uv.numpy())


def test_clip_jitter_is_the_median_over_joints():
    xy, conf = still_person(T=10, height=100.0)
    points = np.concatenate([xy, conf[..., None]], axis=-1)
    assert DJ.clip_jitter(points) == 0.0
    # One frame's step out and back moves 3 of the 8 second differences: the median over
    # frames stays 0.
    points[5, :9, 0] += 1.0
    assert DJ.clip_jitter(points) == 0.0
    # Nine of the 17 joints zig-zag by 1 px every frame: their second differences are 1 px on
    # a 100 px body (2 px beside frame 5, still a minority), the other eight stay 0, and the
    # median over the 17 joints is the ninth smallest, 0.01.
    points[1::2, :9, 0] += 1.0
    assert DJ.clip_jitter(points) == pytest.approx(0.01)
    assert DJ.clip_jitter(points[:2]) is None
    flat = points.copy()
    flat[..., 1] = 5.0  # every joint on one image row: no height to measure against
    assert np.all(np.isnan(DJ.second_difference_median(flat[..., :2], flat[..., 2])))
    assert DJ.clip_jitter(flat) is None
    points[..., 2] = 0.0
    assert DJ.clip_jitter(points) is None


def test_jitters_and_configs_holding_them_compare_by_value():
    from model.sampler import SamplerConfig

    a, b = DJ.load_jitter(), DJ.load_jitter()
    assert a == b and hash(a) == hash(b) and a != a.scaled(2.0)
    assert SamplerConfig(jitter=a) == SamplerConfig(jitter=b)
    assert len({SamplerConfig(jitter=a), SamplerConfig(jitter=b), SamplerConfig()}) == 2
