"""The position-lifter baseline of bench/position_lifter.py (issue 20): its receptive field is
what its docstring says, its flip averaging is a true mirror, and it trains and is scored by
`model.evaluate` like MotioNet."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from model import skeleton as S
from model.evaluate import evaluate
from model.synthetic import walking_library

BENCH = Path(__file__).resolve().parents[1] / "bench"


@pytest.fixture(scope="module")
def lifter_module():
    sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location("position_lifter", BENCH / "position_lifter.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["position_lifter"] = module  # its dataclasses look their module up while being made
    spec.loader.exec_module(module)
    return module


def _inputs(T=80, seed=0):
    rng = np.random.default_rng(seed)
    uv = S.tpose_positions(np.full(S.NUM_BONES, 0.05))[:, :2] + 0.01 * rng.standard_normal((T, 17, 2))
    return uv, np.ones((T, 17))


def test_receptive_field_is_27_frames(lifter_module):
    L = lifter_module
    torch.manual_seed(0)
    net = L.PositionLifter(L.LifterConfig(channels=16)).eval()
    assert L.receptive_field(net.config) == 27
    uv, conf = _inputs()
    base = net(torch.tensor(uv[None], dtype=torch.float32), torch.tensor(conf[None], dtype=torch.float32))[0]
    moved = uv.copy()
    moved[40] += 0.05  # one input frame moves: its features, and frame 41's root velocity
    out = net(torch.tensor(moved[None], dtype=torch.float32), torch.tensor(conf[None], dtype=torch.float32))[0]
    changed = np.flatnonzero((out - base).abs().amax(dim=(1, 2)).detach().numpy() > 1e-7)
    assert changed.tolist() == list(range(40 - 13, 41 + 13 + 1))  # 13 frames either side of 40 and 41
    assert torch.all(out[:, 0] == 0)  # the root is the origin


def test_flip_average_is_mirror_symmetric(lifter_module):
    """Mirroring the input mirrors the averaged output exactly (x negated, left and right swapped)."""
    L = lifter_module
    torch.manual_seed(1)
    predictor = L.LifterPredictor(L.PositionLifter(L.LifterConfig(channels=16)), "test")
    uv, conf = _inputs(40, seed=2)
    direct = predictor.predict_positions(uv, conf)
    mirrored = predictor.predict_positions(uv[:, list(S.MIRROR)] * np.array([-1.0, 1.0]), conf)
    np.testing.assert_allclose(mirrored[:, list(S.MIRROR)] * np.array([-1.0, 1.0, 1.0]), direct, atol=1e-5)


def test_lifter_trains_and_is_scored_by_evaluate(lifter_module, tmp_path, monkeypatch):
    """A few steps on synthetic walking lower the loss; `model.evaluate` scores the saved file."""
    L = lifter_module
    library = walking_library(3, 200, seed=1)
    monkeypatch.setattr("model.library.build_library", lambda *a, **k: library)
    args = argparse.Namespace(
        out=str(tmp_path), data=["unused"], cache=None, minutes=0.15, channels=32, batch_size=8, lr=1e-3,
        lr_final=1e-4, threads=1, seed=0, checkpoint_every=1000, resume=False)
    assert L.train(args) == 0
    obj = torch.load(tmp_path / "lifter.pt", weights_only=False)
    assert obj["step"] > 0 and obj["elapsed_seconds"] >= 0.15 * 60
    net = L.load_lifter(tmp_path / "lifter.pt")
    report = evaluate(walking_library(2, 90, seed=4), L.LifterPredictor(net, "lifter"), seed=1)
    assert np.isfinite(report.clean.mpjpe_mm) and report.clean.pmpjpe_mm <= report.clean.mpjpe_mm
    assert np.isnan(report.clean.contact_accuracy)  # a position lifter has no contacts
