"""The high-view network (`model.view_experts`): which network runs a clip, that the chosen one
really produces the output, how it is loaded beside the main weights, and what evaluate reports."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest
import torch

from model import camera as C
from model import checkpoint as CK
from model import inference as I
from model import view_experts as V
from model.errors import InputError
from model.evaluate import evaluate
from model.gravity import GravityConfig, GravityEstimate, GravityNet, save_gravity
from model.network import MotioNet, NetworkConfig
from model.synthetic import walking_library


def _up(pitch_deg: float) -> np.ndarray:
    p = np.radians(pitch_deg)
    return np.array([0.0, np.cos(p), np.sin(p)])  # camera frame: + pitch looks down


def _net(seed: int, **cfg) -> MotioNet:
    torch.manual_seed(seed)
    return MotioNet(NetworkConfig(channels=16, stages=2, **cfg)).eval()


def _clip(T=40):
    rng = np.random.default_rng(3)
    uv = 0.01 * rng.standard_normal((T, 17, 2)) + np.linspace(-0.15, 0.15, 17)[None, :, None] * [0.3, 1.0]
    return uv, np.full((T, 17), 0.9)


def test_pitch_above_the_threshold_picks_the_high_view_network():
    high = V.HighViewNetwork(net=None, min_pitch_deg=30.0)  # type: ignore[arg-type]  only its threshold is read
    assert V.network_for_pitch(45.0, high) == V.HIGH_VIEW_NETWORK
    assert V.network_for_pitch(30.5, high) == V.HIGH_VIEW_NETWORK
    assert V.network_for_pitch(30.0, high) == V.DEFAULT_NETWORK  # "above" is strict
    assert V.network_for_pitch(-40.0, high) == V.DEFAULT_NETWORK  # looking up: the default cameras' side
    assert V.network_for_pitch(None, high) == V.DEFAULT_NETWORK  # no estimate, no reason to leave the default
    assert V.network_for_pitch(float("nan"), high) == V.DEFAULT_NETWORK
    assert V.network_for_pitch(80.0, None) == V.DEFAULT_NETWORK  # none loaded
    assert V.HIGH_VIEW_MIN_PITCH_DEG == C.CameraRanges().elevation[1]  # the default cameras' top, not tuned


def test_the_chosen_network_produces_the_whole_output():
    """With a gravity estimate above 30 degrees every output (bones, rotations, depth, contacts)
    is the high-view network's, exactly; below it, the default's; and the two differ, so the
    comparison can fail."""
    uv, conf = _clip()
    main, other = _net(0), _net(1)
    pred = I.Predictor(main, refine=None, high_view=V.HighViewNetwork(other))
    alone_main = I.Predictor(main, refine=None).predict_normalised(uv, conf)
    alone_other = I.Predictor(other, refine=None).predict_normalised(uv, conf)
    assert not np.allclose(alone_main[1], alone_other[1], atol=1e-3)
    for pitch, expected, name in ((45.0, alone_other, V.HIGH_VIEW_NETWORK), (10.0, alone_main, V.DEFAULT_NETWORK)):
        out = pred.predict_normalised(uv, conf, gravity=GravityEstimate.from_up(_up(pitch)))
        assert pred.last_network == name
        for a, b in zip(out, expected, strict=True):
            np.testing.assert_allclose(a, b, atol=1e-6)


def test_without_an_estimate_the_predictor_estimates_gravity_itself(monkeypatch):
    """`predict_normalised` with no estimate given (as `motionet evaluate` calls it) asks the
    gravity network; `predict` passes on the estimate it made for world alignment, once."""
    uv, conf = _clip()
    pred = I.Predictor(_net(0), refine=None, gravity=GravityNet(GravityConfig(channels=8, dilations=(1,))),
                       high_view=V.HighViewNetwork(_net(1)))
    calls = []

    def fake(net, u, c):
        calls.append(u.shape)
        return GravityEstimate.from_up(_up(50.0))

    monkeypatch.setattr(I, "estimate_gravity", fake)
    pred.predict_normalised(uv, conf)
    assert pred.last_network == V.HIGH_VIEW_NETWORK and calls == [uv.shape]
    from model.keypoints import Keypoints2D

    size, focal = (1920, 1080), 1000.0
    px = C.normalised_to_pixels(uv, size, focal)
    kp = Keypoints2D(np.concatenate([px, conf[..., None]], axis=-1), 30.0, size)
    calls.clear()
    pred.predict(kp, focal_px=focal)
    assert pred.last_network == V.HIGH_VIEW_NETWORK and len(calls) == 1
    monkeypatch.setattr(I, "estimate_gravity", lambda *a: GravityEstimate.from_up(_up(5.0)))
    pred.predict(kp, focal_px=focal)
    assert pred.last_network == V.DEFAULT_NETWORK


def _weights(path, net: MotioNet):
    CK.export_weights({"model": net.state_dict(), "network_config": asdict(net.config)}, path, half=False)
    return path


def test_loading_pairs_the_shipped_high_view_network_only_with_the_shipped_weights(tmp_path, monkeypatch):
    main, high = _weights(tmp_path / "main.pt", _net(0)), _weights(tmp_path / "high.pt", _net(1))
    gravity = tmp_path / "gravity.pt"
    save_gravity(GravityNet(GravityConfig(channels=8, dilations=(1,))), gravity)
    monkeypatch.setattr(I, "DEFAULT_WEIGHTS", main)
    monkeypatch.setattr(I, "DEFAULT_GRAVITY_WEIGHTS", gravity)
    monkeypatch.setattr(I, "DEFAULT_CONTACT_WEIGHTS", tmp_path / "no_contacts.pt")
    monkeypatch.setattr(I, "DEFAULT_HIGH_VIEW_WEIGHTS", high)
    shipped = I.load_predictor()
    assert shipped.high_view is not None and shipped.high_view.source == str(high)
    assert I.load_predictor(main).high_view is None  # a user's --weights: not paired with the shipped one
    assert I.load_predictor(main, high_view_weights=high).high_view is not None
    assert I.load_predictor(high_view_weights="none").high_view is None
    monkeypatch.setattr(I, "DEFAULT_GRAVITY_WEIGHTS", tmp_path / "no_gravity.pt")
    assert I.load_predictor().high_view is None  # nothing to choose by
    with pytest.raises(InputError, match="gravity"):
        I.load_predictor(high_view_weights=high)


def test_a_network_reading_other_input_features_is_refused(tmp_path):
    other = _weights(tmp_path / "old.pt", _net(1, features=1))
    with pytest.raises(InputError, match="features"):
        V.load_high_view(other, _net(0))


def test_evaluate_counts_the_clips_the_high_view_network_ran(monkeypatch):
    lib = walking_library(2, 60, seed=4)
    pred = I.Predictor(_net(0), refine=None, gravity=GravityNet(GravityConfig(channels=8, dilations=(1,))),
                       high_view=V.HighViewNetwork(_net(1), source="high.pt"))
    monkeypatch.setattr(I, "estimate_gravity", lambda *a: GravityEstimate.from_up(_up(50.0)))
    high = evaluate(lib, pred, seed=1)
    assert high.high_view_clips == {"clean": 2, "noisy": 2} and high.high_view_weights == "high.pt"
    monkeypatch.setattr(I, "estimate_gravity", lambda *a: GravityEstimate.from_up(_up(0.0)))
    low = evaluate(lib, pred, seed=1)
    assert low.high_view_clips == {"clean": 0, "noisy": 0}
    assert low.clean.mpjpe_mm != high.clean.mpjpe_mm  # the other network really ran


def test_the_shipped_high_view_network_loads_beside_the_shipped_weights():
    """The repository ships both files; the default predictor pairs them, and the two are
    different networks of one architecture."""
    assert V.DEFAULT_HIGH_VIEW_WEIGHTS.is_file()
    pred = I.load_predictor()
    assert pred.high_view is not None and pred.high_view.source == str(V.DEFAULT_HIGH_VIEW_WEIGHTS)
    assert pred.high_view.net.config == pred.net.config
    main, high = pred.net.state_dict(), pred.high_view.net.state_dict()
    assert main.keys() == high.keys()
    assert any(not torch.equal(main[k], high[k]) for k in main)
    assert "high-view" in CK.load_dict(V.DEFAULT_HIGH_VIEW_WEIGHTS)["metadata"]["role"]
