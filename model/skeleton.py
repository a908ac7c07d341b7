"""The 17-joint MotioNet skeleton: the single source of truth for joint names, parents,
left/right symmetry, which joints carry rotations, the symmetric bone-length vector, the
T-pose and the names used on export.

Conventions (used everywhere in the project):
- Right-handed, Y up. In the T-pose the body faces +Z, so the performer's left is +X.
- The T-pose has the root at the origin, legs along -Y, spine and head along +Y, arms along ±X
  (paper, section 3.1: limbs along the axes).
- A rotation is stored at every joint that has children; it turns that joint's child bones.
  End effectors (ankles, head, wrists) carry none.

Joint definitions (what each joint *is*, which every data source maps to):
- root: midpoint of the two hip joint centres.
- hips: femur-head centres; knees, ankles: joint centres.
- thorax: midpoint of the two shoulder joint centres (OpenPose's "Neck" keypoint; the paper's
  synthetic spine is the mean of root and this point).
- spine: mean of root and thorax (synthetic, paper section 3.3).
- neck: base of the skull (upper end of the neck).
- head: forehead level on the head's axis (the end of a mocap head bone, about 5 % of stature
  below the top of the skull; detectors see no head top, so ears and eyes give this point).
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "root",
    "right_hip", "right_knee", "right_ankle",
    "left_hip", "left_knee", "left_ankle",
    "spine", "thorax", "neck", "head",
    "left_shoulder", "left_elbow", "left_wrist",
    "right_shoulder", "right_elbow", "right_wrist",
)
NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15)

# Mirror partner of each joint (itself on the midline); used for left/right flip augmentation.
MIRROR: tuple[int, ...] = (0, 4, 5, 6, 1, 2, 3, 7, 8, 9, 10, 14, 15, 16, 11, 12, 13)

CHILDREN: tuple[tuple[int, ...], ...] = tuple(
    tuple(c for c, p in enumerate(PARENTS) if p == j) for j in range(NUM_JOINTS)
)
END_EFFECTORS: tuple[int, ...] = tuple(j for j in range(NUM_JOINTS) if not CHILDREN[j])
ROTATED_JOINTS: tuple[int, ...] = tuple(j for j in range(NUM_JOINTS) if CHILDREN[j])
NUM_ROTATED = len(ROTATED_JOINTS)  # 12
FEET: tuple[int, int] = (JOINT_INDEX["right_ankle"], JOINT_INDEX["left_ankle"])
# MIRROR restricted to ROTATED_JOINTS: position in ROTATED_JOINTS of each rotated joint's partner.
ROTATED_MIRROR: tuple[int, ...] = tuple(ROTATED_JOINTS.index(MIRROR[j]) for j in ROTATED_JOINTS)
# A left/right mirror (x -> -x) maps a local rotation (w, x, y, z) to (w, x, -y, -z).
MIRROR_QUATERNION_SIGNS = np.array([1.0, 1.0, -1.0, -1.0])

# Symmetric bone-length vector: one entry per bone type, shared by left and right.
BONE_NAMES: tuple[str, ...] = (
    "hip", "upper_leg", "lower_leg",
    "spine", "chest", "neck", "head",
    "shoulder", "upper_arm", "forearm",
)
NUM_BONES = len(BONE_NAMES)  # 10
# For each joint, the bone-vector entry of the bone from its parent (-1 for the root).
JOINT_BONE: tuple[int, ...] = (-1, 0, 1, 2, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 7, 8, 9)

# Unit direction of each joint's offset from its parent in the T-pose.
TPOSE_DIRECTIONS = np.array(
    [
        [0, 0, 0],
        [-1, 0, 0], [0, -1, 0], [0, -1, 0],   # right leg
        [1, 0, 0], [0, -1, 0], [0, -1, 0],    # left leg
        [0, 1, 0], [0, 1, 0], [0, 1, 0], [0, 1, 0],  # spine, thorax, neck, head
        [1, 0, 0], [1, 0, 0], [1, 0, 0],      # left arm
        [-1, 0, 0], [-1, 0, 0], [-1, 0, 0],   # right arm
    ],
    dtype=np.float64,
)

# Topological order is the index order (every parent precedes its children).
assert all(p < j for j, p in enumerate(PARENTS))


def subtree(joint: int) -> tuple[int, ...]:
    """`joint` and every joint below it, in index order."""
    inside = [False] * NUM_JOINTS
    inside[joint] = True
    for j in range(joint + 1, NUM_JOINTS):  # parents precede children
        inside[j] = PARENTS[j] >= 0 and inside[PARENTS[j]]
    return tuple(j for j in range(NUM_JOINTS) if inside[j])


# The spine and everything it carries (torso, neck, head, both arms): 7..16.
UPPER_BODY: tuple[int, ...] = subtree(JOINT_INDEX["spine"])

# FBX/Mixamo-style humanoid names so retargeting tools map the BVH without manual work.
# Joint 9 (base of the skull) carries the head's rotation, so it is Mixamo's "Head"; joint 10
# (top of the head) is its "HeadTop_End". The thorax rotation turns neck and shoulders together,
# so there is no separate "Neck" (optional in Unity's humanoid).
EXPORT_NAMES: tuple[str, ...] = (
    "Hips",
    "RightUpLeg", "RightLeg", "RightFoot",
    "LeftUpLeg", "LeftLeg", "LeftFoot",
    "Spine", "Spine1", "Head", "HeadTop_End",
    "LeftArm", "LeftForeArm", "LeftHand",
    "RightArm", "RightForeArm", "RightHand",
)


def bone_vector_from_lengths(per_joint: np.ndarray) -> np.ndarray:
    """Average per-joint bone lengths `(..., 17)` (index 0 ignored) into the symmetric vector `(..., 10)`."""
    per_joint = np.asarray(per_joint, dtype=np.float64)
    out = np.zeros(per_joint.shape[:-1] + (NUM_BONES,))
    counts = np.zeros(NUM_BONES)
    for j in range(1, NUM_JOINTS):
        out[..., JOINT_BONE[j]] += per_joint[..., j]
        counts[JOINT_BONE[j]] += 1
    return out / counts


def per_joint_lengths(bones: np.ndarray) -> np.ndarray:
    """Expand the symmetric bone vector `(..., 10)` to per-joint offset lengths `(..., 17)` (root 0)."""
    bones = np.asarray(bones)
    index = np.array([max(b, 0) for b in JOINT_BONE])
    out = bones[..., index]
    out[..., 0] = 0.0
    return out


def tpose_offsets(bones: np.ndarray) -> np.ndarray:
    """Offsets of each joint from its parent in the T-pose, `(..., 17, 3)` in the units of `bones`."""
    return per_joint_lengths(bones)[..., None] * TPOSE_DIRECTIONS


def tpose_positions(bones: np.ndarray) -> np.ndarray:
    """Joint positions of the T-pose with the root at the origin, `(..., 17, 3)`."""
    offsets = tpose_offsets(bones)
    pos = np.zeros_like(offsets)
    for j in range(1, NUM_JOINTS):
        pos[..., j, :] = pos[..., PARENTS[j], :] + offsets[..., j, :]
    return pos


def bone_lengths_from_positions(positions: np.ndarray) -> np.ndarray:
    """Symmetric bone vector `(10,)` from joint positions `(T, 17, 3)`: median over frames, then L/R mean."""
    positions = np.asarray(positions, dtype=np.float64)
    parents = np.array(PARENTS[1:])
    lengths = np.linalg.norm(positions[:, 1:] - positions[:, parents], axis=-1)  # (T, 16)
    per_joint = np.concatenate([[0.0], np.median(lengths, axis=0)])
    return bone_vector_from_lengths(per_joint)


# The ankle joint centre stands about 3.9 % of stature above the floor (Drillis & Contini,
# 1966, segment proportions); the skeleton stops at the ankle, so stature adds it back.
ANKLE_HEIGHT_FRACTION = 0.039
# The head joint sits about 0.09 m (5.1 % of a 1.75 m stature) below the top of the skull:
# measured between the CMU ASF head-bone end and the detector ear/eye mapping (detectors/layouts.py).
HEAD_TOP_FRACTION = 0.051


def skeleton_height(bones: np.ndarray) -> float:
    """Height of the T-pose from ankle centre to head top, same units as `bones` `(10,)`."""
    pos = tpose_positions(bones)
    return float(pos[JOINT_INDEX["head"], 1] - pos[JOINT_INDEX["right_ankle"], 1])


def stature(bones: np.ndarray) -> float:
    """Standing height floor to top of skull implied by `bones` `(10,)`, same units."""
    return skeleton_height(bones) / (1.0 - ANKLE_HEIGHT_FRACTION - HEAD_TOP_FRACTION)


def torso_directions(joints: np.ndarray) -> np.ndarray:
    """Unit vectors `(..., 3)` from the hip centre to the shoulder centre of `joints (..., 17, 3)`:
    the torso's axis, whose angle from up is the issue's torso lean."""
    hips = joints[..., [JOINT_INDEX["right_hip"], JOINT_INDEX["left_hip"]], :].mean(axis=-2)
    shoulders = joints[..., [JOINT_INDEX["right_shoulder"], JOINT_INDEX["left_shoulder"]], :].mean(axis=-2)
    v = shoulders - hips
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
