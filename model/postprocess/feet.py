"""The feet after the world frame is set: contacts read from the motion itself, then foot IK
that pins each planted foot. One function, so that `motionet video` and the world-frame
evaluation (`model.world_eval`) cannot drift apart."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..motion import Motion
from .contacts import ContactReport, add_motion_contacts, add_view_contacts
from .floor_levels import FloorLevels, find_floor_levels
from .foot_ik import FootIKReport, foot_ik
from .planted import PlantedReport, keep_planted
from .sunk_feet import SunkFeetReport, lift_sunk_feet
from .world import standing_ankle_height


# On the floor, foot IK first lifts or lowers the whole body onto the planted feet and bends the
# legs only for what is left (`foot_ik(root_first=True, root_vertical_only=True)`). On training
# subjects (CMU 02 + HDM05 bk, CMU 01 + HDM05 dg, clean and noisy) it lowered gravity-aligned
# MPJPE by 0.07-1.5 mm, P-MPJPE by 0.5-1.9 mm and the floor error by 0.3-5.6 mm, for at most
# 2.7 % more root acceleration error; moving the root across the floor too bent the legs even
# less but shook the root's path more (bench/RESULTS.md section 20a).
FLOOR_IK_OPTIONS: dict[str, Any] = {"root_first": True, "root_vertical_only": True}


@dataclass(frozen=True)
class PlantedFeet:
    motion: Motion
    contact_report: ContactReport | None  # None in camera space or without motion contacts
    ik_report: FootIKReport | None  # None without foot IK
    planted_report: PlantedReport | None = None  # None without a camera centre or a floor
    floor_levels: FloorLevels | None = None  # None in camera space
    sunk_report: SunkFeetReport | None = None  # None in camera space or without foot IK


def plant_feet(motion: Motion, on_floor: bool = True, motion_contacts: bool = True,
               pin: bool = True, view_axis: np.ndarray | None = None,
               camera_centre: np.ndarray | None = None, view_contacts: bool = False,
               ik_options: Mapping[str, Any] | None = None, floor_y: float = 0.0,
               hold_levels: bool = False) -> PlantedFeet:
    """Contacts and foot IK for a motion placed by `world.to_world` (`on_floor`: its floor is
    Y = 0, so an ankle in contact stands `standing_ankle_height` above it) or left in camera
    space (no floor: no contacts are read from the motion, and each pin keeps its own mean
    height). motion_contacts: add the contacts the motion shows (a still ankle on the floor,
    `contacts.add_motion_contacts`) to the network's; pin: run `foot_ik`. view_axis `(3,)`:
    the camera's viewing direction in the motion's frame (`WorldAlignment.view_axis`), along
    which the motion rule discounts the ankles' speed; None counts every direction.
    camera_centre `(3,)`: the camera's position in that frame (`WorldAlignment.translation`);
    given, contacts are carried while the image shows the foot unmoved and the body is slid
    along its camera ray onto the floor (`planted.keep_planted`), the motion's contacts are
    read once more on the slid motion, and then foot IK runs. view_contacts: before the slide,
    also count a foot still in the image and level with the other foot as planted
    (`contacts.still_in_view`); off by default, because on training subjects it added more
    false contacts than it found (bench/RESULTS.md section 17c). ik_options: keyword arguments
    for `foot_ik` over `FLOOR_IK_OPTIONS` (on the floor), for comparing its settings. floor_y:
    the height (metres) of the floor this person stands on, for someone on a box among people
    filmed together (`world.own_floor_heights`); 0 for the shared floor. On the floor the
    stretches where the feet stand steadily at another level (stepped or jumped down off
    something, or up onto it) are always found (`floor_levels.find_floor_levels`, returned as
    `PlantedFeet.floor_levels`); hold_levels: hold the feet at that level there. Off by default:
    on the training subjects it cut the root path's error by 10 % clean and 30 % noisy, all in
    the two climbing clips, but lost 0.05 of contact F1 against labels that know one floor per
    clip (bench/RESULTS.md section 38b). With `pin`, on the floor, any foot still below it
    after foot IK is lifted onto it (`sunk_feet.lift_sunk_feet`, `PlantedFeet.sunk_report`)."""
    floor_levels = None
    ground_y: float | np.ndarray | None = None
    if on_floor:
        ground_y = float(floor_y) + standing_ankle_height(motion.bones)
        floor_levels = find_floor_levels(motion, floor_y)
        if hold_levels and floor_levels.levels:
            ground_y = ground_y + floor_levels.heights
    contact_report = None
    if on_floor and motion_contacts:
        motion, contact_report = add_motion_contacts(motion, ground_y, view_axis)
    planted_report = None
    if on_floor and camera_centre is not None:
        if motion_contacts and view_contacts:
            motion, in_view = add_view_contacts(motion, camera_centre)
            contact_report = ContactReport(contact_report.from_network, contact_report.added_from_motion + in_view)
        motion, planted_report = keep_planted(motion, camera_centre, ground_y)
        if motion_contacts:
            # The slide has just put feet that depth error had lifted back on the floor: read
            # the motion's contacts again, so those feet are pinned too. On training subjects
            # (CMU 02, HDM05 bk and dg; bench/RESULTS.md section 13) contact F1 rose by
            # 0.006-0.009 per foot, clean and noisy, recall 0.90 -> 0.94, floor error by
            # 0.5-0.8 mm, for 0.2 mm of gravity-aligned MPJPE.
            motion, again = add_motion_contacts(motion, ground_y, view_axis)
            contact_report = ContactReport(contact_report.from_network,
                                           contact_report.added_from_motion + again.added_from_motion)
    ik_report = sunk_report = None
    if pin:
        options = {**(FLOOR_IK_OPTIONS if on_floor else {}), **(ik_options or {})}
        motion, ik_report = foot_ik(motion, ground_y=ground_y, **options)
        if on_floor:  # the feet the contacts missed must not sink through the floor either
            motion, sunk_report = lift_sunk_feet(motion, ground_y)
    return PlantedFeet(motion, contact_report, ik_report, planted_report, floor_levels, sunk_report)
