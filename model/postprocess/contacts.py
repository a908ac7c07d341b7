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
percentile of 0.45-0.6 m/s, against the labels' limit of 0.12 m/s. Most of that noise lies
along the camera's viewing ray, the direction a single view does not see: at planted feet the
speed along the ray has a median of 0.13-0.17 m/s, the speed across it 0.06-0.12. So the speed
counts motion along the ray at a quarter (`DEPTH_SPEED_WEIGHT`), is averaged over 0.3 s and may
reach 0.3 m/s (a swinging foot moves at 2-4 m/s), and an ankle counts as down from 80 mm below
its standing height (the floor's level is an estimate, and a foot below it is not in the air)
to 40 mm above it. These numbers were chosen on training subjects only (CMU 02 and HDM05 bk,
then checked on CMU 01 and HDM05 dg, every third clip, the widened cameras, clean and noisy 2D;
a broad optimum), never on the validation subjects. Discounting the ray raised the whole path's
mean contact F1 there by 0.005 (02 + bk: 0.918 -> 0.923 clean, 0.910 -> 0.915 noisy) and by
0.017-0.021 on the harder pair (01 + dg: 0.711 -> 0.728, 0.695 -> 0.716), against the rule
that counted every direction alike with a 0.5 m/s limit (`bench/RESULTS.md` section 10c).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from .. import skeleton as S
from ..mocap.features import CONTACT_HEIGHT_M, odd_window_frames
from ..motion import Motion
from .foot_ik import clean_contacts

ABOVE_TOLERANCE_M = 2.0 * CONTACT_HEIGHT_M  # 40 mm above the standing ankle height
BELOW_TOLERANCE_M = 4.0 * CONTACT_HEIGHT_M  # 80 mm below it
SPEED_TOLERANCE_MPS = 0.3
SPEED_WINDOW_S = 0.3
DEPTH_SPEED_WEIGHT = 0.25  # how much motion along the camera's viewing ray counts
VIEW_STILL_MIN_S = 0.5  # `still_in_view`: a foot still in the image this long is planted
# `lower_foot_supports`: the lower foot of a frame with no contact is planted when the network
# gives it at least this probability and it lies at most this far above its standing height.
SUPPORT_MIN_PROBABILITY = 0.25
SUPPORT_ABOVE_TOLERANCE_M = 4.0 * CONTACT_HEIGHT_M  # 80 mm


@dataclass(frozen=True)
class ContactReport:
    """How many (frame, foot) contacts the network gave and how many the motion added."""

    from_network: int
    added_from_motion: int


def speed_window_frames(fps: float) -> int:
    """Odd window (frames) closest to `SPEED_WINDOW_S` at `fps`, at least 3: 9 at 30 fps, 37
    at 120 (always longer than the labels' own 5/120 s window)."""
    return max(odd_window_frames(SPEED_WINDOW_S, fps), 3)


def foot_speed(velocity: np.ndarray, view_axis: np.ndarray | None,
               depth_weight: float = DEPTH_SPEED_WEIGHT) -> np.ndarray:
    """Speed `(...)` m/s of velocities `(..., 3)` m/s with the part along the camera's viewing
    ray `view_axis` `(3,)` or one ray per velocity `(..., 3)` (any length, either sign; world
    frame) counted at `depth_weight` (0: only the motion across the ray, what the image shows).
    view_axis None: no camera is known, and every direction counts in full."""
    if view_axis is None:
        return np.linalg.norm(velocity, axis=-1)
    axis = np.asarray(view_axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    along = np.sum(velocity * axis, axis=-1)
    across = velocity - along[..., None] * axis
    return np.sqrt(np.sum(across**2, axis=-1) + (depth_weight * along) ** 2)


def mean_foot_speed(feet: np.ndarray, fps: float, view_axis: np.ndarray | None) -> np.ndarray:
    """`(T, 2)` m/s: the speed (`foot_speed`) of ankles `(T, 2, 3)` metres (T >= 2), averaged
    over a centred window of `speed_window_frames(fps)`: the motion rule's stillness measure."""
    speed = foot_speed(np.gradient(feet, 1.0 / fps, axis=0), view_axis)
    return uniform_filter1d(speed, size=speed_window_frames(fps), axis=0, mode="nearest")


def still_ankle_level(ankles: np.ndarray, up: np.ndarray, fps: float, min_share: float = 0.1) -> float | None:
    """The standing ankle level along `up` `(3,)` when no foot contact is known: the median
    height of the lower ankle over the frames where it is still, or None when it is still in
    fewer than `min_share` of the frames (or 5).

    ankles: `(T, 2, 3)` metres in the camera frame (camera at the origin), so each ankle's own
    position is its viewing ray and motion along it counts at `DEPTH_SPEED_WEIGHT`, as in
    `still_and_down`. Why not the lowest ankles: the network's depth noise puts a few frames'
    ankles well below the others, and a floor set there leaves the planted feet above the
    motion rule's 40 mm band (the MotioNet authors' OpenPose example lost two thirds of its
    contacts that way)."""
    ankles = np.asarray(ankles, dtype=np.float64)
    T = ankles.shape[0]
    if T < 2:
        return None
    speed = mean_foot_speed(ankles, fps, ankles)
    height = ankles @ (np.asarray(up, dtype=np.float64) / np.linalg.norm(up))  # (T, 2)
    lower = np.argmin(height, axis=1)
    frames = np.arange(T)
    still = speed[frames, lower] < SPEED_TOLERANCE_MPS
    if still.sum() < max(5, min_share * T):
        return None
    return float(np.median(height[frames, lower][still]))


def still_and_down(positions: np.ndarray, fps: float, ground_ankle_y: float | np.ndarray,
                   view_axis: np.ndarray | None = None,
                   above_tol: float = ABOVE_TOLERANCE_M, below_tol: float = BELOW_TOLERANCE_M,
                   speed_tol: float = SPEED_TOLERANCE_MPS) -> np.ndarray:
    """`(T, 2)` bool: the (right, left) ankle of world positions `(T, 17, 3)` metres lies between
    `below_tol` below and `above_tol` above `ground_ankle_y` (its height when standing; one value,
    or `(T,)` for a floor whose level changes, `floor_levels`), and its
    speed (`foot_speed`, motion along the camera's viewing ray `view_axis` `(3,)` discounted),
    averaged over `speed_window_frames(fps)`, is below `speed_tol` m/s."""
    feet = positions[:, list(S.FEET)]
    T = feet.shape[0]
    rise = feet[..., 1] - np.asarray(ground_ankle_y, dtype=np.float64)[..., None]
    near = (rise > -below_tol) & (rise < above_tol)
    if T < 2:
        return near
    return near & (mean_foot_speed(feet, fps, view_axis) < speed_tol)


def still_in_view(positions: np.ndarray, fps: float, camera_centre: np.ndarray,
                  speed_tol: float = SPEED_TOLERANCE_MPS, above_lower_m: float = ABOVE_TOLERANCE_M,
                  min_seconds: float = VIEW_STILL_MIN_S) -> np.ndarray:
    """`(T, 2)` bool: the (right, left) ankle of world positions `(T, 17, 3)` metres holds still
    across its camera ray (from `camera_centre (3,)`; motion along the ray, which the view does
    not see, not counted; averaged over `speed_window_frames`) below `speed_tol` m/s, lies at
    most `above_lower_m` above the lower ankle, and does both for at least `min_seconds`.

    Why: from a high camera the network's depth error moves the whole body up and down along
    the steep ray (a squat from 65 degrees: the planted ankles rose and sank 0.3 m), so a
    planted foot fails `still_and_down`'s height band and no contact is found at all. Neither
    test here depends on that depth: the image shows whether the foot moves, and a depth error
    shifts both ankles alike, so their height difference holds. A foot held up in the air
    stands above the other; the length limit leaves short pauses of a swing alone."""
    feet = np.asarray(positions, dtype=np.float64)[:, list(S.FEET)]
    T = feet.shape[0]
    if T < 2:
        return np.zeros((T, 2), dtype=bool)
    rays = feet - np.asarray(camera_centre, dtype=np.float64)
    speed = foot_speed(np.gradient(feet, 1.0 / fps, axis=0), rays, depth_weight=0.0)
    speed = uniform_filter1d(speed, size=speed_window_frames(fps), axis=0, mode="nearest")
    height = feet[..., 1]
    low = (height - height.min(axis=1, keepdims=True)) < above_lower_m
    planted = (speed < speed_tol) & low
    shortest = max(int(round(min_seconds * fps)), 1)  # runs shorter than this are dropped
    return np.stack([clean_contacts(planted[:, k], max_gap_frames=0, max_blip_frames=shortest - 1)
                     for k in range(2)], axis=1)


def add_view_contacts(motion: Motion, camera_centre: np.ndarray, threshold: float = 0.5) -> tuple[Motion, int]:
    """World-frame `motion` with contacts also where `still_in_view` says the foot is planted
    (probability 1); returns the motion and how many (frame, foot) were added."""
    said = np.asarray(motion.contacts) > threshold
    added = still_in_view(motion.positions(), motion.fps, camera_centre) & ~said
    return motion.with_(contacts=np.where(added, 1.0, motion.contacts)), int(added.sum())


def lower_foot_supports(positions: np.ndarray, probability: np.ndarray, down: np.ndarray,
                        ground_ankle_y: float | np.ndarray) -> np.ndarray:
    """`(T, 2)` bool: in each frame where neither foot is `down` `(T, 2)`, the lower ankle of
    world positions `(T, 17, 3)` metres, when the network's contact `probability` `(T, 2)` for
    it exceeds `SUPPORT_MIN_PROBABILITY` and it lies between `BELOW_TOLERANCE_M` below and
    `SUPPORT_ABOVE_TOLERANCE_M` above `ground_ankle_y` (one value or `(T,)`).

    Why: walking and standing have no flight phase, so some foot carries the body in every
    frame. On real footage of a small, distant walker (the Sports2D demo's second person) the
    stance foot jitters at 0.2-1.2 m/s and 3-9 cm above its standing height, too fast for the
    still-foot rule, and the network gives it 0.3-0.66, under its threshold; the swinging foot
    is the higher one. A jump's flight keeps both feet higher, and the probability bound keeps
    out frames the network reads as airborne."""
    feet_y = positions[:, list(S.FEET), 1]
    T = feet_y.shape[0]
    frames = np.arange(T)
    lower = np.argmin(feet_y, axis=1)
    rise = feet_y[frames, lower] - np.broadcast_to(np.asarray(ground_ankle_y, dtype=np.float64), (T,))
    supports = ((~np.asarray(down).any(axis=1)) & (np.asarray(probability)[frames, lower] > SUPPORT_MIN_PROBABILITY)
                & (rise > -BELOW_TOLERANCE_M) & (rise < SUPPORT_ABOVE_TOLERANCE_M))
    out = np.zeros((T, 2), dtype=bool)
    out[frames[supports], lower[supports]] = True
    return out


def add_motion_contacts(motion: Motion, ground_ankle_y: float | np.ndarray, view_axis: np.ndarray | None = None,
                        threshold: float = 0.5) -> tuple[Motion, ContactReport]:
    """World-frame `motion` with contacts where the network said so (p > threshold), where the
    foot is still at floor level (`still_and_down`; `view_axis` `(3,)`: the camera's viewing
    direction in the world frame, `WorldAlignment.view_axis`), and, in frames with neither,
    where the lower foot carries the body (`lower_foot_supports`); added contacts get
    probability 1."""
    said = np.asarray(motion.contacts) > threshold
    positions = motion.positions()
    rule = still_and_down(positions, motion.fps, ground_ankle_y, view_axis)
    rule |= lower_foot_supports(positions, motion.contacts, said | rule, ground_ankle_y)
    added = rule & ~said
    contacts = np.where(added, 1.0, motion.contacts)
    return motion.with_(contacts=contacts), ContactReport(int(said.sum()), int(added.sum()))
