"""Foot locking: pin each ankle while its foot is predicted to be on the floor and re-solve the
leg with analytic two-bone IK, so the feet stop sliding (paper, section 4.3: foot contact
labels drive an IK clean-up).

Per leg (hip -> knee -> ankle): the contact label is thresholded and cleaned (short gaps filled,
short blips dropped); each contact interval gets one pin, the mean ankle position over the
interval. The ankle target is the pin inside the interval and a smooth-step blend between the
original ankle trajectory and the pin over `blend_frames` frames on either side, so nothing
pops. The hip and knee local rotations are then rewritten so that FK puts the ankle on the
target; bone lengths are untouched because FK only rotates bone offsets.

With `root_first`, the body is moved before the legs are bent: each frame's root takes the
pin-weighted mean of the planted ankles' offsets from their pins, smoothed over `ROOT_SMOOTH_S`,
held at the contact's edge in the blends and ramped over `ROOT_BLEND_S` (`root_shift`), and the
legs then solve only what is left (two feet that disagree, and the smoothing's remainder). A
planted foot that drifts because the whole figure is misplaced, the usual case for a root placed
from one camera's depth, is then fixed where the error lies, and the leg keeps the pose the
network gave it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt, gaussian_filter1d
from scipy.spatial.transform import Rotation

from .. import quaternion as Q
from .. import skeleton as S
from ..mask_runs import true_runs as contact_runs  # runs of contact frames: (starts, ends)
from ..motion import Motion

# (hip, knee, ankle) joint indices and the contact column of each leg, in `contacts` order.
LEGS: tuple[tuple[int, int, int], tuple[int, int, int]] = (
    (S.JOINT_INDEX["right_hip"], S.JOINT_INDEX["right_knee"], S.JOINT_INDEX["right_ankle"]),
    (S.JOINT_INDEX["left_hip"], S.JOINT_INDEX["left_knee"], S.JOINT_INDEX["left_ankle"]),
)
assert tuple(leg[2] for leg in LEGS) == S.FEET

# How strongly the thigh's forward axis steers the knee plane, as a fraction of the thigh
# length added to the knee's offset from the hip-ankle line. Small: a visibly bent knee keeps
# its own plane; a nearly straight leg (whose plane is noise) bends forward, as knees do.
POLE_BIAS = 0.02

# Standard deviation (seconds) of the Gaussian that smooths the root's shift with `root_first`:
# a frame and a half at 30 fps, so the root does not take on the planted ankle's frame-to-frame
# noise, while a drift over a step is followed.
ROOT_SMOOTH_S = 0.05
# How long (seconds) the root's shift takes to come in before a contact and go after it, with
# `root_first`: longer than the legs' blend, because the whole body's path shows an abrupt
# change more than a leg does (its acceleration grows as offset / ramp^2).
ROOT_BLEND_S = 0.4


@dataclass(frozen=True)
class FootIKReport:
    """What `foot_ik` did. Pairs are (right, left). Slides are per-frame ankle displacements
    between consecutive contact frames (3-D, millimetres), pooled over both feet."""

    frames_pinned: tuple[int, int]
    frames_modified: tuple[int, int]
    unreachable_frames: tuple[int, int]
    slide_mean_before_mm: float
    slide_max_before_mm: float
    slide_mean_after_mm: float
    slide_max_after_mm: float
    max_correction_mm: float
    max_root_shift_mm: float = 0.0  # with root_first; 0 otherwise

    def summary(self) -> str:
        """One line for logs."""
        return (
            f"foot IK: pinned {self.frames_pinned[0]}/{self.frames_pinned[1]} frames (R/L), "
            f"slide {self.slide_mean_before_mm:.1f} -> {self.slide_mean_after_mm:.1f} mm/frame "
            f"(max {self.slide_max_before_mm:.1f} -> {self.slide_max_after_mm:.1f}), "
            f"max correction {self.max_correction_mm:.1f} mm"
            + (f", body moved up to {self.max_root_shift_mm:.0f} mm onto the pins" if self.max_root_shift_mm > 0 else "")
        )


# ---------------------------------------------------------------- contact intervals


def _mask_from_runs(T: int, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    d = np.zeros(T + 1, dtype=np.int64)
    np.add.at(d, starts, 1)
    np.add.at(d, ends, -1)
    return np.cumsum(d[:-1]) > 0


def clean_contacts(
    mask: np.ndarray, max_gap_frames: int = 2, max_blip_frames: int = 2
) -> np.ndarray:
    """Contact mask `(T,)` bool with interior gaps of up to `max_gap_frames` filled, then runs of
    up to `max_blip_frames` removed (a morphological close, then open, without edge effects:
    gaps touching the clip ends are not gaps)."""
    mask = np.asarray(mask, dtype=bool)
    T = len(mask)
    starts, ends = contact_runs(mask)
    if len(starts) > 1:
        gap = starts[1:] - ends[:-1]
        keep_break = gap > max_gap_frames
        starts = starts[np.concatenate([[True], keep_break])]
        ends = ends[np.concatenate([keep_break, [True]])]
    long_enough = ends - starts > max_blip_frames
    return _mask_from_runs(T, starts[long_enough], ends[long_enough])


def smoothstep(x: np.ndarray) -> np.ndarray:
    """3x^2 - 2x^3 on [0, 1] (clipped): monotone, flat at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _ramp(distance: np.ndarray, blend_frames: int) -> np.ndarray:
    """Pin weight of a frame `distance` frames outside its interval (0 = inside)."""
    w = smoothstep(1.0 - distance / (blend_frames + 1.0))
    return np.where(distance <= 0, 1.0, np.where(distance <= blend_frames, w, 0.0))


def pin_targets(
    ankle: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    pins: np.ndarray,
    blend_frames: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Ankle targets `(T, 3)` and pin weights `(T,)` in [0, 1].

    ankle: `(T, 3)` original trajectory; starts/ends `(K,)` sorted disjoint intervals; pins
    `(K, 3)`. Inside an interval the target is its pin. Outside, the previous and the next
    interval each pull with a smooth-step weight that falls to 0 at `blend_frames + 1` frames
    away; where both pull with a total above 1 (short gaps) they are normalised, so the target
    slides from one pin to the next instead of jumping. Only the two neighbouring intervals of
    a frame are considered (vectorised with searchsorted, O(T)).
    """
    ankle = np.asarray(ankle, dtype=np.float64)
    T, K = len(ankle), len(starts)
    if K == 0:
        return ankle.copy(), np.zeros(T)
    t = np.arange(T)
    prev = np.searchsorted(starts, t, side="right") - 1  # last interval starting at or before t
    has_prev = prev >= 0
    prev_c = np.clip(prev, 0, K - 1)
    inside = has_prev & (t < ends[prev_c])
    nxt = prev + 1
    has_next = nxt < K
    nxt_c = np.clip(nxt, 0, K - 1)
    w_prev = np.where(has_prev, _ramp(t - (ends[prev_c] - 1), blend_frames), 0.0)
    w_next = np.where(has_next, _ramp(starts[nxt_c] - t, blend_frames), 0.0)
    w_prev = np.where(inside, 1.0, w_prev)
    w_next = np.where(inside, 0.0, w_next)
    total = w_prev + w_next
    norm = np.maximum(total, 1.0)[:, None]
    pull = w_prev[:, None] * (pins[prev_c] - ankle) + w_next[:, None] * (pins[nxt_c] - ankle)
    target = ankle + pull / norm
    return target, np.minimum(total, 1.0)


# ---------------------------------------------------------------- two-bone IK


def _unit(v: np.ndarray, eps: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors `(N, 3)` and norms `(N,)`; zero vectors stay zero."""
    n = np.linalg.norm(v, axis=-1)
    return v / np.maximum(n, eps)[..., None], n


def _any_perpendicular(v: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each unit `v (N, 3)`."""
    helper = np.where(np.abs(v[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    return _unit(np.cross(v, helper))[0]


def rotations_between(a: np.ndarray, b: np.ndarray) -> Rotation:
    """Smallest rotations `(N,)` taking the directions of `a (N, 3)` onto those of `b (N, 3)`
    (scipy's align_vectors is one pair at a time; this is the batched closed form)."""
    a, _ = _unit(np.atleast_2d(np.asarray(a, dtype=np.float64)))
    b, _ = _unit(np.atleast_2d(np.asarray(b, dtype=np.float64)))
    axis, s = _unit(np.cross(a, b))
    c = np.sum(a * b, axis=-1)
    degenerate = s < 1e-12
    axis = np.where((degenerate & (c < 0))[:, None], _any_perpendicular(a), axis)
    angle = np.where(degenerate, np.where(c < 0, np.pi, 0.0), np.arctan2(s, c))
    return Rotation.from_rotvec(axis * angle[:, None])


@dataclass(frozen=True)
class TwoBoneSolution:
    """New knee and ankle positions `(N, 3)` and whether each target was reachable `(N,)`."""

    knee: np.ndarray
    ankle: np.ndarray
    reached: np.ndarray


def solve_two_bone(
    hip: np.ndarray,
    knee: np.ndarray,
    ankle: np.ndarray,
    target: np.ndarray,
    thigh: float,
    shin: float,
    forward: np.ndarray | None = None,
) -> TwoBoneSolution:
    """Analytic two-bone IK, vectorised over N legs (all `(N, 3)`, metres).

    The ankle goes to `target` at distance d from the hip, clamped to the reachable range
    [|thigh - shin|, thigh + shin] (out of reach: the leg is straight, pointing at the target).
    The knee sits at distance a = (thigh^2 - shin^2 + d^2) / 2d along the hip->target axis and
    h = sqrt(thigh^2 - a^2) off it, on the side of the original knee: the pole is the original
    knee's offset from the original hip-ankle line, nudged by `POLE_BIAS` toward `forward`
    (the thigh's forward axis, optional) so a straight leg still has a stable bend plane.
    """
    hip, knee, ankle, target = (np.asarray(x, dtype=np.float64) for x in (hip, knee, ankle, target))
    u, d = _unit(target - hip)
    old_axis, old_len = _unit(ankle - hip)
    fallback_axis = np.where((old_len > 1e-12)[:, None], old_axis, [[0.0, -1.0, 0.0]])
    u = np.where((d > 1e-12)[:, None], u, fallback_axis)

    lo, hi = abs(thigh - shin), thigh + shin
    reached = (d <= hi * (1.0 + 1e-12)) & (d >= lo * (1.0 - 1e-12))
    dc = np.maximum(np.clip(d, lo, hi), 1e-12)
    a = (thigh * thigh - shin * shin + dc * dc) / (2.0 * dc)
    h = np.sqrt(np.maximum(thigh * thigh - a * a, 0.0))

    thigh_vec = knee - hip
    pole = thigh_vec - np.sum(thigh_vec * old_axis, axis=-1, keepdims=True) * old_axis
    if forward is not None:
        f = np.asarray(forward, dtype=np.float64)
        f = f - np.sum(f * old_axis, axis=-1, keepdims=True) * old_axis
        pole = pole + POLE_BIAS * thigh * _unit(f)[0]
    pole = pole - np.sum(pole * u, axis=-1, keepdims=True) * u
    pole, pole_len = _unit(pole)
    pole = np.where((pole_len > 1e-9)[:, None], pole, _any_perpendicular(u))

    new_knee = hip + a[:, None] * u + h[:, None] * pole
    new_ankle = hip + dc[:, None] * u
    return TwoBoneSolution(knee=new_knee, ankle=new_ankle, reached=reached)


def bend_leg(rotations: np.ndarray, positions: np.ndarray, leg: tuple[int, int, int], frames: np.ndarray,
             targets: np.ndarray, lengths: np.ndarray, root_rotation: Rotation | None = None) -> np.ndarray:
    """Rewrite the hip and knee local rotations of `leg` (hip, knee, ankle joint indices) in
    `rotations (T, 17, 4)` (in place) so that FK puts its ankle on `targets (N, 3)` metres at
    `frames (N,)`, by `solve_two_bone`; `positions (T, 17, 3)` are the motion's FK positions
    (with any root shift already applied), `lengths (17,)` each joint's bone length
    (`skeleton.per_joint_lengths`), `root_rotation` the root's rotations at `frames` (read from
    `rotations` when None). The thigh is swung onto the new knee and the swung shin onto the new
    ankle by the smallest rotations, so the leg's twist is kept, and each quaternion keeps the
    sign of the one it replaces. Returns `(N,)` bool: whether each target was within reach."""
    hip_j, knee_j, ankle_j = leg
    g0 = Q.to_scipy(rotations[frames, 0]) if root_rotation is None else root_rotation
    g_hip = g0 * Q.to_scipy(rotations[frames, hip_j])
    g_knee = g_hip * Q.to_scipy(rotations[frames, knee_j])
    hip, knee, ank = positions[frames, hip_j], positions[frames, knee_j], positions[frames, ankle_j]
    sol = solve_two_bone(hip, knee, ank, targets, lengths[knee_j], lengths[ankle_j],
                         forward=g_hip.apply(np.array([0.0, 0.0, 1.0])))
    swing_thigh = rotations_between(knee - hip, sol.knee - hip)
    swing_shin = rotations_between(swing_thigh.apply(ank - knee), sol.ankle - sol.knee)
    new_hip = swing_thigh * g_hip
    new_knee = swing_shin * swing_thigh * g_knee
    for joint, q in ((hip_j, g0.inv() * new_hip), (knee_j, new_hip.inv() * new_knee)):
        quat = Q.from_scipy(q, (len(frames),))
        same_side = np.sum(quat * rotations[frames, joint], axis=-1, keepdims=True) >= 0
        rotations[frames, joint] = np.where(same_side, quat, -quat)
    return sol.reached


# ---------------------------------------------------------------- the pass


def root_shift(ankles: np.ndarray, pinned: np.ndarray, pins: np.ndarray, weights: np.ndarray, fps: float,
               smooth_s: float = ROOT_SMOOTH_S, vertical_only: bool = False) -> np.ndarray:
    """Per-frame root translation `(T, 3)` that moves planted ankles onto their pins.

    ankles: `(T, 2, 3)` metres; pinned: `(T, 2)` bool, the frames inside a contact interval;
    pins: `(T, 2, 3)`, the pin of each such frame's interval (any value elsewhere); weights:
    `(T, 2)` pin weights in [0, 1] (`pin_targets`). A foot's offset is pin - ankle inside its
    intervals, smoothed there with a Gaussian of `smooth_s` seconds (a normalised convolution,
    so frames outside do not pull), and held at the nearest interval frame's value outside: in
    the blend before a contact the ankle is still swinging in, and the body must not be pulled
    towards where it will land. Each frame's shift is sum_f w_f offset_f / max(sum_f w_f, 1): one
    planted foot moves the body onto its pin by its own weight, two by the mean of their offsets,
    and a frame with no pin weight is not moved at all. vertical_only: only Y moves.
    """
    w = np.asarray(weights, dtype=np.float64)
    inside = np.asarray(pinned, dtype=bool)
    offsets = np.where(inside[..., None], np.asarray(pins, dtype=np.float64) - np.asarray(ankles, dtype=np.float64), 0.0)
    sigma = smooth_s * fps
    if sigma > 0 and len(w) > 1:
        smooth = lambda x: gaussian_filter1d(x, sigma, axis=0, mode="nearest")  # noqa: E731
        mass = inside.astype(np.float64)[..., None]
        offsets = np.where(inside[..., None], smooth(offsets) / np.maximum(smooth(mass), 1e-12), 0.0)
    for foot in range(2):
        if inside[:, foot].any() and not inside[:, foot].all():
            nearest = distance_transform_edt(~inside[:, foot], return_distances=False, return_indices=True)[0]
            offsets[:, foot] = offsets[nearest, foot]
    shift = np.sum(w[..., None] * offsets, axis=1) / np.maximum(w.sum(axis=1), 1.0)[:, None]
    if vertical_only:
        shift[:, [0, 2]] = 0.0
    return shift


def _slides_mm(ankle: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Ankle displacement `(M,)` mm between consecutive frames that are both in contact."""
    both = mask[1:] & mask[:-1]
    return 1000.0 * np.linalg.norm(ankle[1:] - ankle[:-1], axis=-1)[both]


def foot_ik(
    motion: Motion,
    threshold: float = 0.5,
    blend_frames: int = 4,
    ground_y: float | np.ndarray | None = None,
    max_gap_frames: int = 2,
    max_blip_frames: int = 2,
    root_first: bool = False,
    root_vertical_only: bool = False,
    root_smooth_s: float = ROOT_SMOOTH_S,
    root_blend_s: float | None = ROOT_BLEND_S,
    keep_raised_m: float | None = None,
) -> tuple[Motion, FootIKReport]:
    """Pin the ankles during predicted contact and re-solve the legs; see the module docstring.

    threshold: contact probability above which a foot is in contact.
    blend_frames: frames of smooth-step blend before and after each contact interval.
    ground_y: in world space, the Y of the ankle centre when standing on the floor
        (`skeleton.ANKLE_HEIGHT_FRACTION * stature` after `to_world`): every pin's height is
        set to it; `(T,)` for a floor whose level changes (`floor_levels`): each pin at its
        interval's mean of it. None (default, and always in camera space) keeps each pin at
        its interval's mean ankle height.
    root_first: move the root first (`root_shift`), then bend the legs for the rest;
    root_vertical_only: that move only along Y; root_smooth_s: its smoothing (seconds);
    root_blend_s: how long it ramps in and out around a contact (None: `blend_frames`).
    keep_raised_m: with ground_y, a pin keeps its interval's mean height when that lies up to
        this far above ground_y (a heel raised on the ball of the foot); below the floor it
        comes up to ground_y. None: every pin at ground_y.
    Only the hip and knee local rotations (joints 1, 2 and 4, 5) change, and only on frames
    with a non-zero pin weight, and with root_first the root positions; every other value is
    returned bit-identical.
    """
    if blend_frames < 0:
        raise ValueError(f"blend_frames must be >= 0, got {blend_frames}")
    T = motion.num_frames
    lengths = S.per_joint_lengths(np.asarray(motion.bones, dtype=np.float64))
    rotations = np.array(motion.rotations, dtype=np.float64, copy=True)
    empty = FootIKReport((0, 0), (0, 0), (0, 0), 0.0, 0.0, 0.0, 0.0, 0.0)
    if T == 0:
        return motion, empty

    pos_in = pos = motion.positions()
    masks, pins_per_leg, runs_per_leg = [], [], []
    for foot, (hip_j, knee_j, ankle_j) in enumerate(LEGS):
        raw = np.asarray(motion.contacts[:, foot]) > threshold
        mask = clean_contacts(raw, max_gap_frames, max_blip_frames)
        masks.append(mask)
        starts, ends = contact_runs(mask)
        ankle = pos[:, ankle_j]
        csum = np.concatenate([np.zeros((1, 3)), np.cumsum(ankle, axis=0)])
        pins = (csum[ends] - csum[starts]) / (ends - starts)[:, None]
        if ground_y is not None:
            ground = np.asarray(ground_y, dtype=np.float64)
            if ground.ndim:  # per frame: each pin at its interval's mean floor
                gsum = np.concatenate([[0.0], np.cumsum(np.broadcast_to(ground, (T,)))])
                ground = (gsum[ends] - gsum[starts]) / (ends - starts)
            pins[:, 1] = ground if keep_raised_m is None else np.clip(pins[:, 1], ground, ground + keep_raised_m)
        pins_per_leg.append(pins)
        runs_per_leg.append((starts, ends))

    changes: dict = {}
    max_shift_mm = 0.0
    if root_first:
        root_blend = blend_frames if root_blend_s is None else max(int(round(root_blend_s * motion.fps)), 0)
        weights = np.stack([pin_targets(pos[:, leg[2]], *runs, pins, root_blend)[1]
                            for leg, runs, pins in zip(LEGS, runs_per_leg, pins_per_leg)], axis=1)
        frame_pins = np.zeros((T, 2, 3))
        for foot, ((starts, ends), pins) in enumerate(zip(runs_per_leg, pins_per_leg)):
            for start, end, pin in zip(starts, ends, pins):
                frame_pins[start:end, foot] = pin
        shift = root_shift(pos[:, list(S.FEET)], np.stack(masks, axis=1), frame_pins, weights,
                           motion.fps, smooth_s=root_smooth_s, vertical_only=root_vertical_only)
        if np.any(shift):
            changes["root_positions"] = np.asarray(motion.root_positions, dtype=np.float64) + shift
            pos = pos + shift[:, None]
            max_shift_mm = float(1000.0 * np.linalg.norm(shift, axis=-1).max())

    root_rot = Q.to_scipy(rotations[:, 0])
    pinned, modified, unreachable = [], [], []
    for (hip_j, knee_j, ankle_j), mask, (starts, ends), pins in zip(LEGS, masks, runs_per_leg, pins_per_leg):
        ankle = pos[:, ankle_j]
        target, weight = pin_targets(ankle, starts, ends, pins, blend_frames)
        frames = np.flatnonzero(weight > 0.0)
        pinned.append(int(mask.sum()))
        modified.append(int(len(frames)))
        if len(frames) == 0:
            unreachable.append(0)
            continue

        reached = bend_leg(rotations, pos, (hip_j, knee_j, ankle_j), frames, target[frames], lengths, root_rot[frames])
        unreachable.append(int((~reached).sum()))

    out = motion.with_(rotations=rotations, **changes)
    new_pos = out.positions()
    pos = pos_in  # the slides and corrections are against the input
    feet = list(S.FEET)
    before = np.concatenate([_slides_mm(pos[:, j], m) for j, m in zip(feet, masks)])
    after = np.concatenate([_slides_mm(new_pos[:, j], m) for j, m in zip(feet, masks)])
    correction = 1000.0 * np.linalg.norm(new_pos[:, feet] - pos[:, feet], axis=-1)
    report = FootIKReport(
        frames_pinned=(pinned[0], pinned[1]),
        frames_modified=(modified[0], modified[1]),
        unreachable_frames=(unreachable[0], unreachable[1]),
        slide_mean_before_mm=float(before.mean()) if before.size else 0.0,
        slide_max_before_mm=float(before.max()) if before.size else 0.0,
        slide_mean_after_mm=float(after.mean()) if after.size else 0.0,
        slide_max_after_mm=float(after.max()) if after.size else 0.0,
        max_correction_mm=float(correction.max()),
        max_root_shift_mm=max_shift_mm,
    )
    return out, report
