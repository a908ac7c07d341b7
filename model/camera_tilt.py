"""The camera's tilt as the user knows it: pitch and roll in degrees, each optional.

Most footage comes from a camera whose tilt nobody measured, and `model.gravity` estimates it.
But a tripod with a spirit level, a phone that shows its own angle, or a fixed studio camera
give it exactly, and then it should replace the estimate (`gravity.with_known_tilt`). On the
validation subjects with the widened cameras, the true pitch and roll given this way bring the
torso lean (issue #18's definition) from 4.44 / 4.64 degrees to 3.39 / 3.53 (clean / noisy 2D)
and gravity-aligned MPJPE from 61.8 / 63.2 mm to 53.1 / 55.4 (bench/RESULTS.md section 21f).
Kept apart from `model.gravity` so that the command line can check the values before torch is
loaded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class CameraTilt:
    """The camera's pitch (degrees, > 0 looking down, strictly between -90 and 90) and roll
    (degrees, the turn about its view axis, within +-180; `camera.pitch_roll_deg`'s angles) as
    the user knows them; None = not known, so estimated. Raises ValueError for values out of
    range."""

    pitch_deg: float | None = None
    roll_deg: float | None = None

    def __post_init__(self):
        if self.pitch_deg is not None and not (math.isfinite(self.pitch_deg) and abs(self.pitch_deg) < 90.0):
            raise ValueError(f"camera pitch must lie strictly between -90 and 90 degrees, got {self.pitch_deg:g}")
        if self.roll_deg is not None and not (math.isfinite(self.roll_deg) and abs(self.roll_deg) <= 180.0):
            raise ValueError(f"camera roll must lie between -180 and 180 degrees, got {self.roll_deg:g}")

    @property
    def given(self) -> tuple[str, ...]:
        """The names of the angles that are known: (), ("pitch",), ("roll",) or ("pitch", "roll")."""
        return tuple(name for name, v in (("pitch", self.pitch_deg), ("roll", self.roll_deg)) if v is not None)
