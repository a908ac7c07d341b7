"""Post-processing of a predicted Motion, in pipeline order: `scale_to_height` (metres),
`to_world` (level floor at Y = 0, facing +Z; `camera_space` skips it), `keep_planted` (the
depth along the camera's rays that stands planted feet on the floor), `foot_ik` (feet pinned
during contact), `lift_sunk_feet` (no foot left below the floor) and the optional `smooth`; `feet.plant_feet` runs the contact steps in order.
All are pure Motion -> Motion functions."""

from .foot_ik import FootIKReport, clean_contacts, foot_ik, solve_two_bone
from .height import check_height, scale_to_height
from .planted import PlantedReport, keep_planted
from .smoothing import smooth
from .sunk_feet import SunkFeetReport, lift_sunk_feet
from .world import (
    GroundFit, WorldAlignment, camera_space, fit_ground, standing_ankle_height, to_world,
)

__all__ = [
    "FootIKReport", "GroundFit", "PlantedReport", "SunkFeetReport", "WorldAlignment",
    "camera_space", "check_height", "clean_contacts", "fit_ground", "foot_ik",
    "keep_planted", "lift_sunk_feet", "scale_to_height", "smooth", "solve_two_bone", "standing_ankle_height", "to_world",
]
