"""The 17-joint positions of any rig, for callers that want only the arrays: thin wrappers over
`model.mocap.rig_mapper.map_rig`, which finds the joints by the rig's structure and names (the
five rig families this module once listed by table, CMU/HDM05 Acclaim, CMU FBX->BVH, Mixamo,
iClone CC_Base and DAZ, are now cases that mapper gets right; tests/test_rig_mapper.py)."""

from __future__ import annotations

import numpy as np

from model.errors import InputError
from model.mocap.clip import RawClip
from model.mocap.rig_mapper import JointMap, head_top_from_eyes, map_rig

__all__ = ["head_top_from_eyes", "to_skeleton17", "toes"]


def to_skeleton17(clip: RawClip, joint_map: JointMap | None = None) -> np.ndarray:
    """17-joint positions `(T, 17, 3)` metres, Y-up, model.skeleton order. Raises InputError
    (one line naming what is missing) for a rig that is not a humanoid."""
    return map_rig(clip, joint_map).positions


def toes(clip: RawClip, joint_map: JointMap | None = None) -> np.ndarray:
    """Toe (ball of foot or toe base) positions `(T, 2, 3)` metres, (right, left) like
    `Motion.contacts`. Raises InputError when the rig has none."""
    mapped = map_rig(clip, joint_map)
    if mapped.toes is None:
        raise InputError("rig has no toe joints (no joint after the ankle on either leg)", clip.path)
    return mapped.toes
