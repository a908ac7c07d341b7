"""Planted feet that the view can vouch for, and the depth that puts them on the floor.

One camera sees where a foot is across its viewing ray, not along it. From a high camera the
ray runs steeply down, so an error in the network's depth moves the whole body up or down: in a
squat filmed from 65° above (a validation clip), the predicted hips stayed at 0.9 m while the
true ones sank to 0.36 m, and the planted feet rose 0.6 m off the floor. The contact head and
the still-and-down rule (`contacts`) then see a raised foot and drop the contact, foot IK pins
nothing, and the figure floats.

Two steps, in the world frame after `world.to_world`, both using only what the camera sees:

1. `persist_contacts`: a contact that began on the floor lasts while the ankle stays put
   across its camera ray (within `PERSIST_RADIUS_M`), whatever its height does: the image says
   the foot has not moved, and a foot that has not moved in the image is still standing where
   it stood (the head or `contacts.still_and_down` found the foot at first; this carries it
   through the frames where the depth error lifts it). These carried contacts only steer step 2.
2. `slide_onto_floor`: in each frame with a planted foot, the whole body moves along the ray
   through its root (so the root's image position is kept exactly, the others' to the change in
   distance) by the amount that puts the planted ankles at their standing height above Y = 0;
   between such frames the shift is interpolated, then smoothed. Where the ray is nearly level
   (a camera at hip height) the height says nothing about depth, and nothing moves.

Written here, not with a library: it is a few lines of ray geometry on the Motion's arrays
(the across-ray part is `contacts.foot_speed`'s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from .. import skeleton as S
from ..mocap.features import CONTACT_HEIGHT_M, odd_window_frames
from ..motion import Motion
from .contacts import foot_speed

PERSIST_RADIUS_M = 0.03  # across-ray distance from where the contact began
MIN_RAY_SLOPE = np.sin(np.radians(10.0))  # rays flatter than this leave the depth alone
MAX_DEPTH_CHANGE = 0.3  # at most 30 % nearer or farther along the root's ray
SMOOTH_S = 0.2  # the shift is smoothed over this window
HEIGHT_DEADBAND_M = CONTACT_HEIGHT_M  # 20 mm: planted ankles this close to their height stay

_FEET = list(S.FEET)


@dataclass(frozen=True)
class PlantedReport:
    """What `keep_planted` did: (frame, foot) contacts carried through by the image for the
    slide, frames whose depth moved, and the largest move (metres)."""

    contacts_carried: int
    frames_slid: int
    max_slide_m: float


def _carried_forward(said: np.ndarray, ankle: np.ndarray, camera_centre: np.ndarray, radius_m: float) -> np.ndarray:
    """`(T,)` bool: frames after a contact (`said (T,)`) whose ankle `(T, 3)` has stayed, since
    the contact's last frame, within `radius_m` across the camera ray through the ankle there."""
    T = said.shape[0]
    last = np.maximum.accumulate(np.where(said, np.arange(T), -1))  # latest contact frame so far
    after = ~said & (last >= 0)
    anchor = ankle[np.maximum(last, 0)]
    across = foot_speed(ankle - anchor, anchor - camera_centre, depth_weight=0.0)  # a distance here
    broken = np.cumsum(after & (across >= radius_m))  # once past the radius, the run is over
    return after & (broken == broken[np.maximum(last, 0)])


def persist_contacts(motion: Motion, camera_centre: np.ndarray, radius_m: float = PERSIST_RADIUS_M,
                     threshold: float = 0.5) -> tuple[Motion, int]:
    """World-frame `motion` whose contacts (p > threshold) are extended forward and backward in
    time while the ankle stays within `radius_m` across its camera ray of where it was at the
    contact's last (first) frame; `camera_centre (3,)` world metres (`WorldAlignment.translation`).
    Carried frames get probability 1. Returns the motion and how many (frame, foot) were added."""
    contacts = np.asarray(motion.contacts, dtype=np.float64)
    said = contacts > threshold
    ankles = motion.positions()[:, _FEET]  # (T, 2, 3)
    centre = np.asarray(camera_centre, dtype=np.float64)
    added = np.zeros_like(said)
    for foot in range(2):
        forward = _carried_forward(said[:, foot], ankles[:, foot], centre, radius_m)
        backward = _carried_forward(said[::-1, foot], ankles[::-1, foot], centre, radius_m)[::-1]
        added[:, foot] = forward | backward
    return motion.with_(contacts=np.where(added, 1.0, contacts)), int(added.sum())


def slide_onto_floor(motion: Motion, camera_centre: np.ndarray, ground_ankle_y: float | np.ndarray,
                     threshold: float = 0.5) -> tuple[Motion, int, float]:
    """World-frame `motion` (floor Y = 0) moved, frame by frame, along the ray from
    `camera_centre (3,)` through its root so that the ankles in contact (p > threshold) sit at
    `ground_ankle_y` (one value, or `(T,)` per frame) on average; frames between planted ones
    get the interpolated move, the move is smoothed over `SMOOTH_S`, limited to
    `MAX_DEPTH_CHANGE` of the distance, and left
    out where the root's ray is flatter than `MIN_RAY_SLOPE`; ankles within `HEIGHT_DEADBAND_M`
    of their height count as on the floor (only the rest of the error is corrected). Returns the motion, the number of
    frames that moved and the largest move in metres."""
    T = motion.num_frames
    planted = np.asarray(motion.contacts) > threshold  # (T, 2)
    root = np.asarray(motion.root_positions, dtype=np.float64)
    ray = root - np.asarray(camera_centre, dtype=np.float64)  # (T, 3), camera -> root
    distance = np.linalg.norm(ray, axis=-1)
    slope = ray[:, 1] / np.maximum(distance, 1e-9)
    ankle_y = motion.positions()[:, _FEET, 1]
    have = planted.any(axis=1) & (np.abs(slope) > MIN_RAY_SLOPE)
    if T == 0 or not have.any():
        return motion, 0, 0.0
    rise = ankle_y - np.asarray(ground_ankle_y, dtype=np.float64)[..., None]  # (T, 2)
    error = np.where(planted, rise, 0.0).sum(axis=1) / np.maximum(planted.sum(axis=1), 1)
    # A planted ankle is as much as the labels' own tolerance off its standing height (heel
    # strike, toe off): only what lies beyond it is a depth error.
    error = np.sign(error) * np.maximum(np.abs(error) - HEIGHT_DEADBAND_M, 0.0)
    # root + s * ray lowers the ankles by -s * ray_y: s = -error / ray_y, as a fraction of distance
    s = np.zeros(T)
    s[have] = np.clip(-error[have] / ray[have, 1], -MAX_DEPTH_CHANGE, MAX_DEPTH_CHANGE)
    frames = np.arange(T)
    s = np.interp(frames, frames[have], s[have])
    s = uniform_filter1d(s, size=odd_window_frames(SMOOTH_S, motion.fps), mode="nearest")
    s = np.clip(s, -MAX_DEPTH_CHANGE, MAX_DEPTH_CHANGE)
    move = s[:, None] * ray
    moved = np.linalg.norm(move, axis=-1)
    return motion.with_(root_positions=root + move), int((moved > 1e-4).sum()), float(moved.max())


def keep_planted(motion: Motion, camera_centre: np.ndarray,
                 ground_ankle_y: float | np.ndarray) -> tuple[Motion, PlantedReport]:
    """`slide_onto_floor` with the contacts `persist_contacts` carries; the motion keeps its own
    contacts. Carried contacts steer only the depth: output as contacts (so foot IK pinned
    them), they cost contact precision on training subjects (CMU 02 + HDM05 bk: 0.90 -> 0.88 at
    a 15 mm radius, 0.86 at 30) for a smaller floor error (bench/RESULTS.md section 10c)."""
    carried_motion, carried = persist_contacts(motion, camera_centre, PERSIST_RADIUS_M)
    slid, frames, largest = slide_onto_floor(carried_motion, camera_centre, ground_ankle_y)
    return slid.with_(contacts=motion.contacts), PlantedReport(carried, frames, largest)
