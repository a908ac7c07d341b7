"""No foot below the floor: the last step of the feet, after foot IK.

Foot IK holds the feet that are in contact on the floor. A foot the contacts miss can still
sink through it, and that is the first thing a user sees in Blender. On the Sports2D demo every
jumping-jack landing sank 4-7 cm into the shed's roof: the network gave the landing feet
p 0.0-0.14, and the landing is too fast for the still-foot rule. Calling those frames contacts
(rule 24) cost contact F1 and pose on the training subjects, so here the contacts are left as
they are and only the height is mended.

A flat foot's ankle stands at its standing height (`world.standing_ankle_height`) and nothing
but the output's error puts it lower. So each run of frames in which an ankle lies below that
height is lifted onto it, when the run's deepest point is at most `DEEPEST_M` down: deeper, the
foot stands on another level (`floor_levels`: a jump off a shed), not in this floor. Where both
feet are down the body rises by the smaller sink first (the root's height, smoothed as foot IK
smooths its own shift), and each leg bends (two-bone IK) for what is left, so a landing keeps
the pose the network gave the legs. On the training subjects this lowered the floor error by
0.08 mm and the foot slide by 0.03-0.07 mm/frame, for at most 0.02 mm of gravity-aligned MPJPE
and P-MPJPE (bench/RESULTS.md section 40).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from .. import skeleton as S
from ..motion import Motion
from .contacts import BELOW_TOLERANCE_M
from .foot_ik import LEGS, ROOT_SMOOTH_S, bend_leg, contact_runs

# A run of sunk frames deeper than this (metres below the standing ankle height) stands on
# another level and is left alone: the contact rule's own lower limit.
DEEPEST_M = BELOW_TOLERANCE_M
# Sinks this small (metres) are rounding: foot IK puts its pins on the floor to about this.
ROUNDING_M = 1e-6


@dataclass(frozen=True)
class SunkFeetReport:
    """What `lift_sunk_feet` did: frames lifted per foot (right, left), how far below the floor
    the deepest of them was (mm), and how far the body was raised at most (mm)."""

    frames_lifted: tuple[int, int]
    deepest_mm: float
    body_raised_mm: float

    @property
    def lifted(self) -> bool:
        return any(self.frames_lifted)

    def summary(self) -> str:
        """One line for the run's summary."""
        raised = f"; body raised up to {self.body_raised_mm:.0f} mm" if self.body_raised_mm >= 0.5 else ""
        return (f"{self.frames_lifted[0]}/{self.frames_lifted[1]} frames (R/L) lifted onto the floor, "
                f"from up to {self.deepest_mm:.0f} mm below it{raised}")


def sunk_depths(feet_y: np.ndarray, ground_y: float | np.ndarray, deepest_m: float = DEEPEST_M) -> np.ndarray:
    """`(T, 2)` metres: how far each ankle height `feet_y (T, 2)` lies below `ground_y` (one
    value or `(T,)`), over the runs of sunk frames (more than `ROUNDING_M` down) whose deepest
    point is at most `deepest_m` down; 0 everywhere else."""
    feet_y = np.asarray(feet_y, dtype=np.float64)
    ground = np.broadcast_to(np.asarray(ground_y, dtype=np.float64), feet_y.shape[:1])
    depth = ground[:, None] - feet_y
    out = np.zeros_like(depth)
    for foot in range(2):
        starts, ends = contact_runs(depth[:, foot] > ROUNDING_M)
        for start, end in zip(starts, ends):
            if depth[start:end, foot].max() <= deepest_m:
                out[start:end, foot] = depth[start:end, foot]
    return out


def lift_sunk_feet(motion: Motion, ground_y: float | np.ndarray, deepest_m: float = DEEPEST_M,
                   smooth_s: float = ROOT_SMOOTH_S) -> tuple[Motion, SunkFeetReport]:
    """World-frame `motion` (+Y up, metres) with every ankle that sinks below `ground_y` (the
    standing ankle height above the floor, one value or `(T,)`) by at most `deepest_m` lifted
    onto it; see the module docstring. The root rises by the smoothed smaller sink of the two
    feet, then the hip and knee rotations of each still-sunk leg are re-solved. Contacts,
    bones and every other joint's rotation are returned unchanged."""
    positions = motion.positions()
    feet = list(S.FEET)
    depth = sunk_depths(positions[:, feet, 1], ground_y, deepest_m)
    lifted = depth > 0.0
    if not lifted.any():
        return motion, SunkFeetReport((0, 0), 0.0, 0.0)
    changes = {}
    raise_y = depth.min(axis=1)  # both feet down: the body rises by the smaller sink
    if smooth_s > 0 and len(raise_y) > 1:
        raise_y = gaussian_filter1d(raise_y, smooth_s * motion.fps, mode="nearest")
    if raise_y.any():
        root = np.array(motion.root_positions, dtype=np.float64, copy=True)
        root[:, 1] += raise_y
        changes["root_positions"] = root
        positions = positions + np.array([0.0, 1.0, 0.0]) * raise_y[:, None, None]
    ground = np.broadcast_to(np.asarray(ground_y, dtype=np.float64), raise_y.shape)
    rotations = np.array(motion.rotations, dtype=np.float64, copy=True)
    lengths = S.per_joint_lengths(np.asarray(motion.bones, dtype=np.float64))
    for foot, leg in enumerate(LEGS):
        left_over = np.where(lifted[:, foot], ground - positions[:, leg[2], 1], 0.0)
        frames = np.flatnonzero(left_over > 0.0)
        if len(frames):
            targets = positions[frames, leg[2]] + np.array([0.0, 1.0, 0.0]) * left_over[frames, None]
            bend_leg(rotations, positions, leg, frames, targets, lengths)
    report = SunkFeetReport(frames_lifted=(int(lifted[:, 0].sum()), int(lifted[:, 1].sum())),
                            deepest_mm=float(1000.0 * depth.max()), body_raised_mm=float(1000.0 * raise_y.max()))
    return motion.with_(rotations=rotations, **changes), report
