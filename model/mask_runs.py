"""Runs of True in a boolean mask over frames: the one helper that foot contacts, floor levels,
sunk feet and the keypoint smoothing share (it sits below all of them)."""

from __future__ import annotations

import numpy as np


def true_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Runs of True in a `(T,)` bool mask: `starts (K,)` and exclusive `ends (K,)` frame indices."""
    edges = np.diff(np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
