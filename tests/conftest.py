"""Shared test fixtures. Tests that need ../shared use the `shared_dir` fixture and skip
cleanly when it is absent; everything else makes its own small data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from hypothesis import settings

torch.set_num_threads(1)  # CI has 2 cores; keep runs predictable

# Property tests draw the same examples on every run ("repeatable", the default), so a red CI
# reproduces on any machine and a pass is not luck of the draw: a random draw once failed CI on
# a case no earlier run had met (now `test_rig_mapper.test_a_decoy_on_each_side_is_told_from_the_limbs`).
# `HYPOTHESIS_PROFILE=explore` draws new examples each run, to hunt for more such cases; turn
# what it finds into fixed tests.
settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """`../shared`, or skip the test when it is not there."""
    if not (SHARED / "data").is_dir():
        pytest.skip("../shared is absent")
    return SHARED


def first_frames(video: Path, count: int, start: int = 0) -> list:
    """Frames `start .. start + count - 1` of `video` (BGR, decoded once; the reader stopped)."""
    import itertools

    from detectors.video import iter_frames

    frames = iter_frames(video)
    try:
        return list(itertools.islice(frames, start, start + count))
    finally:
        frames.close()


@pytest.fixture
def network_inputs(monkeypatch) -> list:
    """A list that receives, call by call, the normalised keypoints `(T, 17, 2)` that
    `Predictor.predict_normalised` (every network) reads; the predictor runs as it would."""
    from model import inference as I

    seen: list = []
    real = I.Predictor.predict_normalised

    def recording(self, uv, conf, *args, **kwargs):
        seen.append(uv.copy())
        return real(self, uv, conf, *args, **kwargs)

    monkeypatch.setattr(I.Predictor, "predict_normalised", recording)
    return seen
