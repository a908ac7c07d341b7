"""`Keypoints2D`: what every 2D detector yields, in the model's 17-joint layout."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model import skeleton as S


@dataclass(frozen=True)
class Keypoints2D:
    """A clip of 2D keypoints for one person.

    points: `(T, 17, 3)`: x, y in pixels (origin top-left, y down) and confidence in [0, 1];
        a missing joint has confidence 0 (its x, y are then meaningless, conventionally 0).
    fps: frames per second of the source.
    image_size: (width, height) in pixels.
    source: short human-readable description (detector name, file).
    """

    points: np.ndarray
    fps: float
    image_size: tuple[int, int]
    source: str = ""

    def __post_init__(self) -> None:
        if self.points.ndim != 3 or self.points.shape[1:] != (S.NUM_JOINTS, 3):
            raise ValueError(f"Keypoints2D.points must be (T, 17, 3), got {self.points.shape}")
        if not self.fps > 0:
            raise ValueError(f"Keypoints2D.fps must be positive, got {self.fps}")

    @property
    def num_frames(self) -> int:
        return int(self.points.shape[0])

    @property
    def xy(self) -> np.ndarray:
        """`(T, 17, 2)` pixels."""
        return self.points[..., :2]

    @property
    def confidence(self) -> np.ndarray:
        """`(T, 17)` in [0, 1]."""
        return self.points[..., 2]

    def frames_missing(self) -> int:
        """Frames where no joint was detected."""
        return int(np.sum(np.all(self.confidence <= 0, axis=1)))
