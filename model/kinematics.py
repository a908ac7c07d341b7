"""Forward kinematics on the 17-joint skeleton: bone lengths + local joint rotations (+ root
positions) -> joint positions. A differentiable torch layer for training and a numpy twin for
export; both walk the 17 joints once and are vectorised over every leading (batch, time) axis.

Rotation convention: `local[..., j]` is joint j's rotation relative to its parent's frame, and a
child's T-pose offset is turned by its parent's global rotation:
    global[j] = global[parent(j)] * local[j]
    pos[c]    = pos[parent(c)] + rotate(global[parent(c)], offset[c])
With identity rotations the result is the T-pose of `skeleton.py`.
"""

from __future__ import annotations

import numpy as np
import torch

from . import quaternion as Q
from . import skeleton as S

_DIRECTIONS = torch.from_numpy(S.TPOSE_DIRECTIONS).float()
_JOINT_BONE = torch.tensor([max(b, 0) for b in S.JOINT_BONE])
_ROTATED = torch.tensor(S.ROTATED_JOINTS)


def expand_rotations(rotated: torch.Tensor) -> torch.Tensor:
    """`(..., 12, 4)` rotations of the rotated joints -> `(..., 17, 4)`, identity at end effectors."""
    full = Q.qidentity(rotated.shape[:-2] + (S.NUM_JOINTS,), like=rotated)
    return full.index_copy(full.dim() - 2, _ROTATED.to(rotated.device), rotated)


def tpose_offsets(bones: torch.Tensor) -> torch.Tensor:
    """T-pose offsets `(..., 17, 3)` from the symmetric bone vector `(..., 10)`."""
    lengths = bones[..., _JOINT_BONE.to(bones.device)]  # (..., 17)
    return lengths[..., None] * _DIRECTIONS.to(bones)


def _levels() -> tuple[tuple[int, ...], ...]:
    """Non-root joints grouped by tree depth: every joint's parent is in an earlier group."""
    depth = [0] * S.NUM_JOINTS
    for j in range(1, S.NUM_JOINTS):
        depth[j] = depth[S.PARENTS[j]] + 1
    return tuple(tuple(j for j in range(S.NUM_JOINTS) if depth[j] == d) for d in range(1, max(depth) + 1))


# FK walks the 5 depth levels, each as one batched rotate/multiply over its joints, instead of
# 16 joints one by one: a third of the torch ops, which is what a small clip's backward pass
# (training steps, model.refine's iterations) pays for on a CPU.
_LEVELS = _levels()
_LEVEL_PARENTS = tuple(tuple(S.PARENTS[j] for j in level) for level in _LEVELS)


def forward_kinematics(
    bones: torch.Tensor,
    local_rotations: torch.Tensor,
    root_positions: torch.Tensor | None = None,
) -> torch.Tensor:
    """Joint positions `(..., T, 17, 3)`.

    bones: `(..., 10)` symmetric bone lengths (one skeleton per sequence).
    local_rotations: `(..., T, 17, 4)` unit quaternions (end-effector entries are ignored).
    root_positions: `(..., T, 3)` or None for a root at the origin.
    Units follow `bones`.
    """
    offsets = tpose_offsets(bones)[..., None, :, :]  # (..., 1, 17, 3)
    globals_: list[torch.Tensor | None] = [None] * S.NUM_JOINTS
    positions: list[torch.Tensor | None] = [None] * S.NUM_JOINTS
    globals_[0] = local_rotations[..., 0, :]
    positions[0] = (root_positions if root_positions is not None
                    else torch.zeros(local_rotations.shape[:-2] + (3,), dtype=bones.dtype, device=bones.device))
    for level, parents in zip(_LEVELS, _LEVEL_PARENTS):
        parent_rot = torch.stack([globals_[p] for p in parents], dim=-2)  # (..., T, n, 4)
        parent_pos = torch.stack([positions[p] for p in parents], dim=-2)
        idx = list(level)
        pos = parent_pos + Q.qrotate(parent_rot, offsets[..., idx, :])
        rot = Q.qmul(parent_rot, local_rotations[..., idx, :])
        for k, j in enumerate(level):
            positions[j] = pos[..., k, :]
            globals_[j] = rot[..., k, :]
    return torch.stack(positions, dim=-2)


def global_rotations(local_rotations: torch.Tensor) -> torch.Tensor:
    """Global joint rotations `(..., 17, 4)` from local ones."""
    out = [local_rotations[..., 0, :]]
    for j in range(1, S.NUM_JOINTS):
        out.append(Q.qmul(out[S.PARENTS[j]], local_rotations[..., j, :]))
    return torch.stack(out, dim=-2)


def np_forward_kinematics(
    bones: np.ndarray,
    local_rotations: np.ndarray,
    root_positions: np.ndarray | None = None,
) -> np.ndarray:
    """Numpy twin of `forward_kinematics` (via scipy rotations): `(T, 17, 3)` from
    `bones (10,)`, `local_rotations (T, 17, 4)`, `root_positions (T, 3)`."""
    local_rotations = np.asarray(local_rotations, dtype=np.float64)
    T = local_rotations.shape[0]
    offsets = S.tpose_offsets(np.asarray(bones, dtype=np.float64))
    rots = [Q.to_scipy(local_rotations[:, j]) for j in range(S.NUM_JOINTS)]
    glob = [rots[0]]
    pos = np.zeros((T, S.NUM_JOINTS, 3))
    if root_positions is not None:
        pos[:, 0] = root_positions
    for j in range(1, S.NUM_JOINTS):
        p = S.PARENTS[j]
        pos[:, j] = pos[:, p] + glob[p].apply(np.tile(offsets[j], (T, 1)))
        glob.append(glob[p] * rots[j])
    return pos
