"""Foot contacts that hold when the network's contact head misses them.

The network predicts contact probabilities from 2D alone, and on real footage it misses planted
feet that the motion itself shows: a foot that stays at floor level and does not move during a
one-legged stance, a long stand, a slow weight shift. Once the motion is in the world frame
(gravity known, floor at Y = 0) the mocap labels' own rule can be applied to the output: a foot
is down when its ankle is near its standing height and it is still (`model.mocap.features.
foot_contacts`, the rule training labels come from), with tolerances for the output's noise;
a contact is kept where either the head or the rule says so.

The output's ankles are much noisier than mocap: where the mocap foot is planted, the predicted
ankle's speed has a median of 0.14 m/s (clean 2D) to 0.21 m/s (detector noise) and a 90th
percentile of 0.45-0.6 m/s, against the labels' limit of 0.12 m/s. So the speed is averaged
over 0.3 s and may reach 0.5 m/s (a swinging foot moves at 2-4 m/s), and an ankle counts as
down from 80 mm below its standing height (the floor's level is an estimate, and a foot below
it is not in the air) to 40 mm above it. These four numbers were chosen on training subjects
only (CMU 02 and HDM05 bk, every third clip, the widened cameras, clean and noisy 2D; a broad
optimum), never on the validation subjects. The whole path's contact F1 there went from 0.889 /
0.908 to 0.903 / 0.912 with clean 2D and from 0.883 / 0.895 to 0.906 / 0.908 with detector noise
(`bench/RESULTS.md` section 10b).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from .. import skeleton as S
from ..mocap.features import CONTACT_HEIGHT_M, odd_window_frames
from ..motion import Motion

ABOVE_TOLERANCE_M = 2.0 * CONTACT_HEIGHT_M  # 40 mm above the standing ankle height
BELOW_TOLERANCE_M = 4.0 * CONTACT_HEIGHT_M  # 80 mm below it
SPEED_TOLERANCE_MPS = 0.5
SPEED_WINDOW_S = 0.3


@dataclass(frozen=True)
class ContactReport:
    """How many (frame, foot) contacts the network gave and how many the motion added."""

    from_network: int
    added_from_motion: int


def speed_window_frames(fps: float) -> int:
    """Odd window (frames) closest to `SPEED_WINDOW_S` at `fps`, at least 3: 9 at 30 fps, 37
    at 120 (always longer than the labels' own 5/120 s window)."""
    return max(odd_window_frames(SPEED_WINDOW_S, fps), 3)


def still_and_down(positions: np.ndarray, fps: float, ground_ankle_y: float,
                   above_tol: float = ABOVE_TOLERANCE_M, below_tol: float = BELOW_TOLERANCE_M,
                   speed_tol: float = SPEED_TOLERANCE_MPS) -> np.ndarray:
    """`(T, 2)` bool: the (right, left) ankle of world positions `(T, 17, 3)` metres lies between
    `below_tol` below and `above_tol` above `ground_ankle_y` (its height when standing), and its
    speed, averaged over `speed_window_frames(fps)`, is below `speed_tol` m/s."""
    feet = positions[:, list(S.FEET)]
    T = feet.shape[0]
    rise = feet[..., 1] - ground_ankle_y
    near = (rise > -below_tol) & (rise < above_tol)
    if T < 2:
        return near
    speed = np.linalg.norm(np.gradient(feet, 1.0 / fps, axis=0), axis=-1)
    window = speed_window_frames(fps)
    return near & (uniform_filter1d(speed, size=window, axis=0, mode="nearest") < speed_tol)


def add_motion_contacts(motion: Motion, ground_ankle_y: float, threshold: float = 0.5) -> tuple[Motion, ContactReport]:
    """World-frame `motion` with contacts where the network said so (p > threshold) or where the
    foot is still at floor level (`still_and_down`); added contacts get probability 1."""
    said = np.asarray(motion.contacts) > threshold
    rule = still_and_down(motion.positions(), motion.fps, ground_ankle_y)
    added = rule & ~said
    contacts = np.where(added, 1.0, motion.contacts)
    return motion.with_(contacts=contacts), ContactReport(int(said.sum()), int(added.sum()))
