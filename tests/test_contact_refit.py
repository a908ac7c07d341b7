"""model.contact_refit: E_Q's contact rows refitted on frozen features. Checked against a known
logistic model (the fit must recover its weights), and on a small network: every other weight
and every other output bit-identical, the fitting loss lower, the file loadable."""

from __future__ import annotations

import torch

from model import checkpoint as CK
from model.contact_refit import CONTACT_ROWS, fit_contact_rows, head_features, main, refit_contacts
from model.network import MotioNet, NetworkConfig
from model.sampler import Sampler, SamplerConfig
from model.synthetic import walking_library

CFG = NetworkConfig(channels=16, stages=1, dropout=0.0)


def test_fit_recovers_a_known_logistic_model():
    torch.manual_seed(0)
    x = torch.randn(200000, 6)
    w_true = torch.tensor([[1.5, -2.0, 0.0, 0.5, 0.0, 1.0], [0.0, 1.0, -1.0, 0.0, 2.0, 0.0]])
    b_true = torch.tensor([-0.5, 0.8])
    y = (torch.rand(200000, 2) < torch.sigmoid(x @ w_true.T + b_true)).float()
    w, b = fit_contact_rows(torch.zeros(2, 6), torch.zeros(2), x, y)
    torch.testing.assert_close(w, w_true, atol=0.06, rtol=0)  # sampling error: max 0.035 here
    torch.testing.assert_close(b, b_true, atol=0.03, rtol=0)


def _weights(tmp_path):
    torch.manual_seed(3)
    net = MotioNet(CFG).eval()
    path = tmp_path / "w.pt"
    CK.export_weights({"network_config": CFG.to_dict(), "model": net.state_dict(),
                       "train_config": {"cameras": "default"}}, path, half=False)
    return path


def test_only_the_contact_rows_change_and_the_fit_lowers_the_loss(tmp_path):
    obj = CK.load_dict(_weights(tmp_path))
    sampler = Sampler(walking_library(3, 240, seed=1), SamplerConfig(), seed=5)
    out, report = refit_contacts(obj, sampler, batches=6, batch_size=4)
    for key, value in obj["model"].items():
        if key not in ("rotation.head.weight", "rotation.head.bias"):
            assert out["model"][key] is value, key
    w0, w1 = obj["model"]["rotation.head.weight"], out["model"]["rotation.head.weight"]
    b0, b1 = obj["model"]["rotation.head.bias"], out["model"]["rotation.head.bias"]
    keep = torch.ones(w0.shape[0], dtype=torch.bool)
    keep[CONTACT_ROWS] = False
    assert torch.equal(w0[keep], w1[keep]) and torch.equal(b0[keep], b1[keep])
    assert not torch.equal(w0[CONTACT_ROWS], w1[CONTACT_ROWS])
    assert report.fit_loss_after < report.fit_loss_before
    assert report.frames > 0 and 0.0 < report.label_share < 1.0
    # the two networks: bones, rotations and depth identical, contact logits not
    before, after = CK.network_from_dict(obj), CK.network_from_dict(out)
    batch = Sampler(walking_library(2, 120, seed=9), SamplerConfig(), seed=1).sample(2)
    with torch.no_grad():
        a, b = before(batch.uv, batch.confidence), after(batch.uv, batch.confidence)
    for x, y in zip(a[:3], b[:3]):
        assert torch.equal(x, y)
    assert not torch.equal(a[3], b[3])
    # the logits are the refitted rows applied to the head's features
    with torch.no_grad():
        h = head_features(after, batch.uv, batch.confidence)
    w, bias = w1[CONTACT_ROWS, :, 0], b1[CONTACT_ROWS]
    torch.testing.assert_close(b[3], h @ w.T + bias, atol=1e-5, rtol=1e-5)


def test_command_writes_a_loadable_file_with_its_provenance(tmp_path, monkeypatch):
    import model.library as L

    monkeypatch.setattr(L, "build_library", lambda roots, cache_dir=None: walking_library(3, 240, seed=1))
    src, dst = _weights(tmp_path), tmp_path / "refit.pt"
    main([str(src), "--out", str(dst), "--batches", "4"])
    obj = CK.load_dict(dst)
    CK.network_from_dict(obj)
    meta = obj["metadata"]["contacts_refitted"]
    assert meta["cameras"] == "default" and meta["batches"] == 4 and meta["frames"] > 0
    assert "contact_threshold" not in obj["metadata"]  # none asked for: the predictor keeps 0.5


def test_a_stored_contact_threshold_reaches_the_predictor(tmp_path, monkeypatch):
    """--contact-threshold T is written into the file's metadata, and `load_predictor` then
    counts p > T as planted (`Predictor.contact_threshold`); a bad T is refused with one line."""
    import pytest

    import model.library as L
    from model.inference import DEFAULT_CONTACT_THRESHOLD, load_predictor

    monkeypatch.setattr(L, "build_library", lambda roots, cache_dir=None: walking_library(3, 240, seed=1))
    src, dst = _weights(tmp_path), tmp_path / "refit.pt"
    main([str(src), "--out", str(dst), "--batches", "2", "--contact-threshold", "0.7"])
    assert CK.load_dict(dst)["metadata"]["contact_threshold"] == 0.7
    assert load_predictor(dst, high_view_weights="none").contact_threshold == 0.7
    assert load_predictor(src, high_view_weights="none").contact_threshold == DEFAULT_CONTACT_THRESHOLD == 0.5
    with pytest.raises(SystemExit, match="strictly between 0 and 1"):
        main([str(src), "--out", str(dst), "--contact-threshold", "1.5"])
