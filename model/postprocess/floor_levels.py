"""Floors at other levels: where a person steps or jumps down off what they stood on, or up onto
something, for long enough to stand there.

`world.to_world` puts one floor under the whole clip, at the level of the feet in contact. The
Sports2D demo's man does jumping jacks on a shed and then flips off it, landing about 2 m lower
and running off. After the landing his feet are 2 m below that floor, so nothing reads them as
planted (the motion-contact rule wants a foot at the floor's height) and foot IK holds nothing
there. This module finds such stretches from the motion itself: the lower ankle stays clearly
off the floor, at one steady height, for at least half a second. Each stretch gets its own floor
height, per frame, for the steps after it (`postprocess.feet.plant_feet`): the motion-contact
rule, the slide onto the floor and foot IK. The body is not moved. The stretches are always
found and reported; holding the feet on them is asked for (`--floor-levels`), because against
labels that know one floor per clip it costs contact F1 (bench/RESULTS.md section 38).

A level lies at least a quarter of the stature from the floor (44 cm at 1.75 m). Closer than
that, a stretch below the floor is as likely the network's depth error, which foot IK on the
one floor pulls back up (CMU 01_04 read at a tenth of the stature found such a "level" 22 cm
down, where the truth stood on the floor). Above the floor no contact is asked for: the contact
head was trained on labels with one floor per clip and calls none on a platform (CMU 01_04
stands 0.6 m up on playground equipment for 8 s), and feet held steadily high for half a second
stand on something or hang from it; either way holding them there is less wrong than sliding
them down to the floor.

Units: metres, world frame (+Y up, the person's own floor at Y = `floor_y`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import percentile_filter

from .. import skeleton as S
from ..motion import Motion
from .foot_ik import contact_runs
from .world import standing_ankle_height

# A level is another floor when it lies at least this share of the stature from the floor (see
# the module docstring for why a quarter and not a stair's rise).
MIN_STEP_STATURE_SHARE = 0.25
# Long enough to stand: a jump's flight or a kick's raised foot is shorter.
MIN_SECONDS = 0.5
# The lower ankle's height is read as a low percentile over a window this long, centred, so that
# during a walk or run it is the stance foot's height.
WINDOW_SECONDS = 0.5
SUPPORT_PERCENTILE = 25.0
# Steady: at least this share of the stretch lies within half a step of its level (a long fall
# or a slow climb is not a level).
MIN_STEADY_SHARE = 0.8


@dataclass(frozen=True)
class FloorLevels:
    """Where the person stands, per frame, relative to their floor.

    heights: `(T,)` metres above the person's floor (0 on it) of the floor under them.
    levels: `((start, end, height), ...)` the stretches on another level: frames
        `start:end` (end exclusive), their floor's height in metres.
    """

    heights: np.ndarray
    levels: tuple[tuple[int, int, float], ...] = ()

    @staticmethod
    def flat(frames: int) -> "FloorLevels":
        return FloorLevels(np.zeros(frames))


def find_floor_levels(motion: Motion, floor_y: float = 0.0,
                      min_step_share: float = MIN_STEP_STATURE_SHARE,
                      min_seconds: float = MIN_SECONDS) -> FloorLevels:
    """The stretches of `motion` (world frame, its floor at Y = `floor_y`) where the person
    stands at another level, from the lower ankle's height (see the module docstring)."""
    T = motion.num_frames
    if T == 0:
        return FloorLevels.flat(0)
    bones = np.asarray(motion.bones, dtype=np.float64)
    step = min_step_share * S.stature(bones)
    lower = motion.positions()[:, list(S.FEET), 1].min(axis=1) - (float(floor_y) + standing_ankle_height(bones))
    window = max(int(round(WINDOW_SECONDS * motion.fps)), 1)
    support = percentile_filter(lower, SUPPORT_PERCENTILE, size=window, mode="nearest")
    min_frames = max(int(round(min_seconds * motion.fps)), 1)
    heights = np.zeros(T)
    levels = []
    for start, end in zip(*(runs.tolist() for runs in contact_runs(np.abs(support) > step)), strict=True):
        if end - start < min_frames:
            continue
        height = float(np.median(support[start:end]))
        if np.mean(np.abs(support[start:end] - height) < 0.5 * step) < MIN_STEADY_SHARE:
            continue
        heights[start:end] = height
        levels.append((start, end, height))
    return FloorLevels(heights, tuple(levels))
