"""ONNX backend: exported graphs reproduce torch (every output, dynamic time axis), the cache is
keyed by the weights, and Predictor gives the same motion on either backend."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

pytest.importorskip("onnxruntime")

from model.keypoints import Keypoints2D  # noqa: E402
from model import camera as C  # noqa: E402
from model import inference as I  # noqa: E402
from model import onnx_backend as OB  # noqa: E402
from model import skeleton as S  # noqa: E402
from model.errors import InputError  # noqa: E402
from model.network import MotioNet, NetworkConfig  # noqa: E402


def _random_net(seed: int = 0, dilations: tuple[int, ...] | None = None) -> MotioNet:
    """A small network with non-trivial BatchNorm statistics and feature normalisation, so the
    export's BatchNorm folding and every buffer matter."""
    torch.manual_seed(seed)
    net = MotioNet(NetworkConfig(channels=16, stages=len(dilations) if dilations else 2, dilations=dilations))
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, nn.BatchNorm1d):
                m.running_mean.normal_(0, 0.5)
                m.running_var.uniform_(0.5, 2.0)
                m.weight.uniform_(0.5, 1.5)
                m.bias.normal_(0, 0.2)
        net.norm.mean.normal_(0, 0.1)
        net.norm.std.uniform_(0.5, 2.0)
    return net.eval()


@pytest.fixture(scope="module", params=[None, (1, 1, 3)], ids=["two-stages", "grown-dilated"])
def net(request):
    return _random_net(dilations=request.param)


@pytest.fixture(scope="module")
def backend(net, tmp_path_factory):
    return OB.load_backend(net, cache_dir=tmp_path_factory.mktemp("onnx"), threads=1)


@pytest.mark.parametrize("T", [1, 7, 300, 3000])
def test_onnx_matches_torch_on_a_dynamic_time_axis(net, backend, T):
    gen = torch.Generator().manual_seed(T)
    x = torch.randn(1, net.norm.mean.shape[0], T, generator=gen) * 2.0
    bones = 0.5 + torch.rand(1, S.NUM_BONES, generator=gen)
    with torch.no_grad():
        h_ref = net.skeleton.body(x)
        q_ref, d_ref, c_ref = net.rotation(x, bones)
    h = backend.skeleton_body(x.numpy())
    q, d, c = backend.rotation(x.numpy(), bones.numpy())
    assert h.shape == (1, net.config.channels, T)
    assert q.shape == (1, T, S.NUM_ROTATED, 4) and d.shape == (1, T) and c.shape == (1, T, 2)
    for got, ref in ((h, h_ref), (q, q_ref), (d, d_ref), (c, c_ref)):
        np.testing.assert_allclose(got, ref.numpy(), rtol=0, atol=1e-4)
    # The edge padding is replicate, not zeros: a constant input gives constant outputs.
    const = backend.skeleton_body(np.ones((1, net.norm.mean.shape[0], 9), np.float32))
    np.testing.assert_allclose(const, np.broadcast_to(const[:, :, :1], const.shape), atol=1e-5)


def test_cache_is_reused_and_keyed_by_the_weights(net, tmp_path):
    first = OB.load_backend(net, cache_dir=tmp_path, threads=1)
    stamp = first.files.rotation.stat().st_mtime_ns
    again = OB.load_backend(net, cache_dir=tmp_path, threads=1)
    assert again.files == first.files and again.files.rotation.stat().st_mtime_ns == stamp
    other = _random_net(seed=1, dilations=net.config.dilations)
    assert OB.network_key(other) != OB.network_key(net)
    assert OB.network_key(_random_net(seed=0, dilations=net.config.dilations)) == OB.network_key(net)  # same weights, same key
    assert OB.load_backend(other, cache_dir=tmp_path, threads=1).files.rotation.parent != first.files.rotation.parent
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([OB.network_key(net), OB.network_key(other)])


def test_a_corrupt_cache_entry_is_exported_again(net, tmp_path):
    folder = tmp_path / OB.network_key(net)
    folder.mkdir()
    (folder / "skeleton_body.onnx").write_bytes(b"not onnx")
    (folder / "rotation.onnx").write_bytes(b"not onnx")
    backend = OB.load_backend(net, cache_dir=tmp_path, threads=1)
    assert max(OB.max_differences(net, backend, (5,)).values()) < 1e-4


def _keypoints(T: int, fps: float = 30.0) -> Keypoints2D:
    rng = np.random.default_rng(3)
    base = S.tpose_positions(np.full(10, 0.2))[:, :2] * np.array([200, -200]) + [320, 240]
    pts = np.zeros((T, 17, 3))
    pts[..., :2] = base + rng.normal(0, 3, (T, 17, 2)) + np.linspace(0, 60, T)[:, None, None]
    pts[..., 2] = rng.uniform(0.3, 1.0, (T, 17))
    pts[40:45, 5, 2] = 0.0  # a missing joint for a few frames
    return Keypoints2D(pts, fps, (640, 480), "test")


def test_predictor_gives_the_same_motion_on_both_backends(net, monkeypatch, tmp_path):
    monkeypatch.setenv("MOTIONET_CACHE", str(tmp_path))
    monkeypatch.setattr(I, "WINDOW", 40)  # several windows with margins
    kp = _keypoints(150)
    # The network on both backends (the 2D fit after it is plain torch either way).
    torch_p = I.Predictor(net, backend="torch", refine=None)
    onnx_p = I.Predictor(net, backend="onnx", refine=None)
    uv = C.pixels_to_normalised(kp.xy, kp.image_size, 800.0)
    for a, b in zip(torch_p.predict_normalised(uv, kp.confidence), onnx_p.predict_normalised(uv, kp.confidence)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-4)
    assert (torch_p.last_backend, onnx_p.last_backend) == ("torch", "onnx")
    m_t, m_o = torch_p.predict(kp, height_m=1.7), onnx_p.predict(kp, height_m=1.7)
    np.testing.assert_allclose(m_o.bones, m_t.bones, atol=1e-4)
    np.testing.assert_allclose(np.abs(np.sum(m_o.rotations * m_t.rotations, -1)), 1.0, atol=1e-4)
    np.testing.assert_allclose(m_o.root_positions, m_t.root_positions, atol=1e-3)  # metres, depth ~25 units


def test_each_network_gets_its_own_onnx_graphs(net, monkeypatch, tmp_path):
    """With a high-view network beside the main one, the onnx backend runs whichever the
    gravity estimate chose, each from its own export, and matches torch for both."""
    from model.gravity import GravityEstimate
    from model.view_experts import HighViewNetwork

    monkeypatch.setenv("MOTIONET_CACHE", str(tmp_path))
    other = _random_net(seed=5, dilations=net.config.dilations)
    kp = _keypoints(60)
    uv = C.pixels_to_normalised(kp.xy, kp.image_size, 800.0)
    onnx_p = I.Predictor(net, backend="onnx", refine=None, high_view=HighViewNetwork(other))
    for pitch, plain in ((45.0, other), (0.0, net)):
        p = np.radians(pitch)
        up = GravityEstimate.from_up(np.array([0.0, np.cos(p), np.sin(p)]))
        expected = I.Predictor(plain, backend="torch", refine=None).predict_normalised(uv, kp.confidence)
        got = onnx_p.predict_normalised(uv, kp.confidence, gravity=up)
        assert onnx_p.last_backend == "onnx"
        for a, b in zip(expected, got, strict=True):
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-4)
    assert len(onnx_p._onnx) == 2  # one export per network


def test_backend_switch(net, monkeypatch, tmp_path):
    monkeypatch.setenv("MOTIONET_CACHE", str(tmp_path))
    kp = _keypoints(20)
    monkeypatch.setenv(I.BACKEND_ENV, "torch")
    forced = I.Predictor(net)
    monkeypatch.setattr(I, "ONNX_MIN_FRAMES", 1)
    forced.predict(kp)
    assert forced.backend == "torch" and forced.last_backend == "torch"
    monkeypatch.delenv(I.BACKEND_ENV)
    default = I.Predictor(net)
    default.predict(kp)
    assert default.backend == I.DEFAULT_BACKEND == "torch" and default.last_backend == "torch"
    auto = I.Predictor(net, backend="auto")
    auto.predict(kp)
    assert auto.last_backend == "onnx"  # long enough for the (lowered) threshold
    monkeypatch.setattr(I, "ONNX_MIN_FRAMES", 10_000)
    auto.predict(kp)
    assert auto.last_backend == "torch"  # short clip: torch
    with pytest.raises(InputError, match="unknown network backend 'tensorrt'"):
        I.Predictor(net, backend="tensorrt")


def test_auto_falls_back_to_torch_when_onnx_is_unusable(net, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("no onnxruntime here")

    monkeypatch.setattr(OB, "load_backend", broken)
    monkeypatch.setattr(I, "ONNX_MIN_FRAMES", 1)
    kp = _keypoints(20)
    auto = I.Predictor(net, backend="auto")
    auto.predict(kp)
    assert auto.last_backend == "torch"
    with pytest.raises(RuntimeError, match="onnx backend is unavailable"):
        I.Predictor(net, backend="onnx").predict(kp)


# ------------------------------------------------------------ fast paths of model.inference


def _sequential_continuity(q: np.ndarray) -> np.ndarray:
    """The rule written as the plain per-frame loop (independent reference)."""
    q = np.array(q, dtype=np.float64, copy=True)
    for t in range(1, q.shape[0]):
        flip = np.sum(q[t] * q[t - 1], axis=-1, keepdims=True) < 0
        q[t] = np.where(flip, -q[t], q[t])
    return q


def test_vectorised_continuity_equals_the_sequential_rule():
    from model.quaternion import np_qcontinuous

    rng = np.random.default_rng(7)
    q = rng.normal(size=(400, 5, 4))
    q[rng.random((400, 5)) < 0.4] *= -1.0  # many sign flips
    q[100] = 0.0  # exact zero dot products on both sides: the loop forces "no flip" there
    q[250, 2] = [0.0, 1.0, 0.0, 0.0]
    q[251, 2] = [1.0, 0.0, 0.0, 0.0]  # orthogonal neighbours: dot exactly 0
    fast = np_qcontinuous(q, axis=0)
    assert np.array_equal(fast, _sequential_continuity(q))
    assert np.array_equal(np_qcontinuous(np.moveaxis(q, 0, 1), axis=1), np.moveaxis(fast, 0, 1))
    assert np.all(np.sum(fast[1:] * fast[:-1], -1)[np.sum(q[1:] * q[:-1], -1) != 0] > 0)
    # Hand case: the third quaternion is the second's antipode (plus a small step), then a reset.
    hand = np.array([[1, 0, 0, 0], [0.8, 0.6, 0, 0], [-0.8, -0.6, 0, 0.1], [0, 0, 0, 0], [-1, 0, 0, 0]], float)
    expected = hand * np.array([1, 1, -1, 1, 1])[:, None]
    assert np.array_equal(np_qcontinuous(hand), expected)
    assert np_qcontinuous(hand[:1]).tolist() == hand[:1].tolist()
