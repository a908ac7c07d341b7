"""Shared test fixtures. Tests that need ../shared use the `shared_dir` fixture and skip
cleanly when it is absent; everything else makes its own small data."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

torch.set_num_threads(1)  # CI has 2 cores; keep runs predictable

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
