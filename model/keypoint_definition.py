"""Where a detector puts its torso keypoints, against where the mocap puts its joints.

The mocap's joints are joint centres: the hips are the femur heads and the thorax is the mean of
the two shoulder joint centres (`detectors.layouts`). A detector marks what it sees on the
skin, trained on people labelled by hand, and its hips and shoulders need not lie at those
centres. `detectors.layouts` measured one such gap on the two real clips here: BlazePose's
torso is 1.44 thigh lengths long on the Sports2D demo, against 1.31 (sd 0.08) over the training
skeletons (OpenPose on the shared example: 1.34). One person per detector cannot tell the
person's build from the detector's habit, so no fixed correction was made. This module moves
the torso keypoints of known 3D joints along the body's own torso axis, so that the effect of
such a gap on the output can be measured (`world_eval`) and trained against.

Units: `shoulders` and `hips` are fractions of each frame's torso length (root to thorax),
positive toward the head. Moving the shoulders by +0.10 lengthens the 2D torso by about 10 %
when seen square, which is the BlazePose gap above put on the shoulders; moving the hips by
-0.042 gives the same torso/thigh ratio with the gap put on the hips.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import skeleton as S

_J = S.JOINT_INDEX
_SHOULDER_POINTS = (_J["thorax"], _J["left_shoulder"], _J["right_shoulder"])
_HIP_POINTS = (_J["root"], _J["left_hip"], _J["right_hip"])
# The detector layouts place the neck 0.62 of the way from the thorax to the ears
# (`layouts.NECK_FROM_EARS`): a thorax moved by d moves that neck by 0.38 d.
_NECK_SHARE = 1.0 - 0.62


@dataclass(frozen=True)
class TorsoOffsets:
    """How far a detector's torso keypoints sit from the mocap's joints, along the torso axis.

    shoulders: shoulder and thorax points, fraction of the torso length (+ toward the head).
    hips: hip and root points, the same units.
    """

    shoulders: float = 0.0
    hips: float = 0.0

    @property
    def is_zero(self) -> bool:
        return self.shoulders == 0.0 and self.hips == 0.0

    @staticmethod
    def parse(text: str) -> "TorsoOffsets":
        """"S,H" (e.g. "0.1,0") as given on a command line."""
        try:
            shoulders, hips = (float(x) for x in text.split(","))
        except ValueError as exc:
            raise ValueError(f"torso offsets must be two numbers 'SHOULDERS,HIPS', got {text!r}") from exc
        return TorsoOffsets(shoulders, hips)


def move_torso_points(joints: np.ndarray, offsets: TorsoOffsets) -> np.ndarray:
    """`joints (..., 17, 3)` (any frame, any unit) with the torso keypoints moved by `offsets`.

    Each frame's torso axis is the unit vector root -> thorax of the joints given. The shoulders
    and thorax move by `offsets.shoulders` torso lengths along it, the hips and root by
    `offsets.hips`, the neck by 0.38 of the thorax's move (as the layouts derive it), and the
    spine by the mean of the two moves, since both the mocap and the layouts put it midway. Limbs
    and head stay where they are: a detector's elbows, knees and face are not in question here.
    """
    joints = np.asarray(joints, dtype=np.float64)
    out = joints.copy()
    if offsets.is_zero:
        return out
    torso = joints[..., _J["thorax"], :] - joints[..., _J["root"], :]
    length = np.linalg.norm(torso, axis=-1, keepdims=True)
    axis = torso / np.maximum(length, 1e-9)
    up_shoulders = offsets.shoulders * length * axis
    up_hips = offsets.hips * length * axis
    for j in _SHOULDER_POINTS:
        out[..., j, :] += up_shoulders
    for j in _HIP_POINTS:
        out[..., j, :] += up_hips
    out[..., _J["neck"], :] += _NECK_SHARE * up_shoulders
    out[..., _J["spine"], :] += 0.5 * (up_shoulders + up_hips)  # it stays midway between root and thorax
    return out
