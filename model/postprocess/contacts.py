"""Foot contacts that hold when the network's contact head misses them.

The network predicts contact probabilities from 2D alone, and on real footage it misses planted
feet that the motion itself shows: a foot that stays at floor level and does not move during a
one-legged stance, a long stand, a slow weight shift. Once the motion is in the world frame
(gravity known, floor at Y = 0) the mocap labels' own rule can be applied to the output: a foot
is down when its ankle is near its standing height and it is still (`model.mocap.features.
foot_contacts`, the rule training labels come from). The output's joints are noisier than mocap,
so the thresholds here are twice the labels' (chosen so, not tuned on any data); a contact is
kept where either the head or the rule says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from .. import skeleton as S
from ..mocap.features import CONTACT_HEIGHT_M, CONTACT_SPEED_MPS, contact_window_frames
from ..motion import Motion

HEIGHT_TOLERANCE_M = 2.0 * CONTACT_HEIGHT_M
SPEED_TOLERANCE_MPS = 2.0 * CONTACT_SPEED_MPS


@dataclass(frozen=True)
class ContactReport:
    """How many (frame, foot) contacts the network gave and how many the motion added."""

    from_network: int
    added_from_motion: int


def still_and_down(positions: np.ndarray, fps: float, ground_ankle_y: float,
                   height_tol: float = HEIGHT_TOLERANCE_M, speed_tol: float = SPEED_TOLERANCE_MPS) -> np.ndarray:
    """`(T, 2)` bool: the (right, left) ankle of world positions `(T, 17, 3)` metres is within
    `height_tol` of `ground_ankle_y` (its height when standing) and its speed, averaged over the
    labels' window, is below `speed_tol` m/s."""
    feet = positions[:, list(S.FEET)]
    T = feet.shape[0]
    near = np.abs(feet[..., 1] - ground_ankle_y) < height_tol
    if T < 2:
        return near
    speed = np.linalg.norm(np.gradient(feet, 1.0 / fps, axis=0), axis=-1)
    window = max(contact_window_frames(fps), 3)  # at 30 fps the labels' window is one frame
    return near & (uniform_filter1d(speed, size=window, axis=0, mode="nearest") < speed_tol)


def add_motion_contacts(motion: Motion, ground_ankle_y: float, threshold: float = 0.5) -> tuple[Motion, ContactReport]:
    """World-frame `motion` with contacts where the network said so (p > threshold) or where the
    foot is still at floor level (`still_and_down`); added contacts get probability 1."""
    said = np.asarray(motion.contacts) > threshold
    rule = still_and_down(motion.positions(), motion.fps, ground_ankle_y)
    added = rule & ~said
    contacts = np.where(added, 1.0, motion.contacts)
    return motion.with_(contacts=contacts), ContactReport(int(said.sum()), int(added.sum()))
