"""BVH export: the 17-joint skeleton as a Mixamo-named BVH hierarchy that Blender, MotionBuilder,
Unreal and Unity importers read without manual fixing.

Layout of the file:
- Y-up world (the Motion is already Y-up, facing +Z), units cm (default) or m.
- Rest pose = the skeleton's T-pose: every OFFSET is `skeleton.tpose_offsets(bones)` scaled to the
  unit, with zero rotations meaning the T-pose. The root OFFSET is 0 0 0 and its position
  channels carry the absolute root position, so importers that add OFFSET to the position
  channels and importers that replace it agree.
- Joint names `skeleton.EXPORT_NAMES`. The root (Hips) has 6 channels (positions, then rotations);
  every other joint has 3 rotation channels in one declared order. End effectors (feet, head,
  hands) are written as JOINTs (zero rotation) ending in an `End Site`, so humanoid mappers find
  the Foot/Hand/Head bones they require and every one of the 17 joints has a named position.
- BVH rotation semantics: channels "Z X Y" mean R = Rz * Rx * Ry applied to column vectors
  (intrinsic), which is scipy's upper-case `as_euler("ZXY")`.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from model import quaternion as Q
from model import skeleton as S
from model.errors import InputError
from model.motion import Motion
from model.atomic import write_text_atomic

UNIT_SCALE: dict[str, float] = {"cm": 100.0, "m": 1.0}
ROTATION_ORDERS: tuple[str, ...] = ("ZXY", "ZYX", "XYZ", "XZY", "YXZ", "YZX")

# Tip of the End Site below each end-effector joint, as (bone-vector entry, fraction, unit
# direction) in the T-pose: it only sets the displayed length/direction of the last bone in
# importers (no motion depends on it). Feet point forward (+Z) like a real foot, hands continue
# the arm, the head joint is already the top of the head so its tip is short and upward.
_END_SITE_TIPS: dict[int, tuple[int, float, tuple[float, float, float]]] = {
    S.JOINT_INDEX["right_ankle"]: (S.BONE_NAMES.index("lower_leg"), 0.35, (0.0, 0.0, 1.0)),
    S.JOINT_INDEX["left_ankle"]: (S.BONE_NAMES.index("lower_leg"), 0.35, (0.0, 0.0, 1.0)),
    S.JOINT_INDEX["head"]: (S.BONE_NAMES.index("head"), 0.25, (0.0, 1.0, 0.0)),
    S.JOINT_INDEX["left_wrist"]: (S.BONE_NAMES.index("forearm"), 0.4, (1.0, 0.0, 0.0)),
    S.JOINT_INDEX["right_wrist"]: (S.BONE_NAMES.index("forearm"), 0.4, (-1.0, 0.0, 0.0)),
}
assert set(_END_SITE_TIPS) == set(S.END_EFFECTORS)

# Six decimals: 1e-6 cm / 1e-6 m for positions and 1e-6 degrees for angles, far inside the 1e-4 m
# round-trip budget even along the longest chain, while keeping the file compact.
_DECIMALS = 6


def _fmt(values: np.ndarray) -> list[str]:
    """Compact fixed-point text for each value: trailing zeros dropped, never "-0"."""
    out = []
    for v in np.asarray(values, dtype=np.float64).ravel():
        s = f"{v:.{_DECIMALS}f}".rstrip("0").rstrip(".")
        out.append("0" if s in ("-0", "") else s)
    return out


def continuous_euler(rotations: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles `(T, J, 3)` degrees in `order` from unit quaternions `(T, J, 4)` wxyz,
    continuous over time.

    Each rotation has two Tait-Bryan solutions, (a, b, c) and (a + 180, 180 - b, c + 180), each up
    to multiples of 360 per angle. scipy returns the principal one; near the middle angle's ±90
    singularity that flips between solutions, and near ±180 it wraps. Frame by frame we keep the
    solution and the 360 shifts closest to the previous frame, so curves stay smooth in editors.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    T, J = rotations.shape[:2]
    if T == 0:
        return np.zeros((0, J, 3))
    with warnings.catch_warnings():  # gimbal lock: scipy still returns a valid solution
        warnings.simplefilter("ignore", UserWarning)
        principal = Q.to_scipy(rotations).as_euler(order, degrees=True).reshape(T, J, 3)
    alternative = principal * np.array([1.0, -1.0, 1.0]) + np.array([180.0, 180.0, 180.0])
    out = np.empty_like(principal)
    out[0] = principal[0]
    # Sequential by nature: each frame's choice depends on the previous frame's angles.
    for t in range(1, T):
        prev = out[t - 1]
        best = None
        best_cost = None
        for cand in (principal[t], alternative[t]):
            shifted = cand + 360.0 * np.round((prev - cand) / 360.0)
            cost = np.sum((shifted - prev) ** 2, axis=-1)  # (J,)
            if best is None:
                best, best_cost = shifted, cost
            else:
                take = cost < best_cost - 1e-9  # ties keep the principal solution
                best = np.where(take[:, None], shifted, best)
                best_cost = np.where(take, cost, best_cost)
        out[t] = best
    return out


def _check_options(path: Path, units: str, rotation_order: str) -> tuple[float, str]:
    if units not in UNIT_SCALE:
        raise InputError(f"unsupported BVH units {units!r} (use one of: {', '.join(UNIT_SCALE)})", path)
    order = rotation_order.upper()
    if order not in ROTATION_ORDERS:
        raise InputError(
            f"unsupported BVH rotation order {rotation_order!r} (use one of: {', '.join(ROTATION_ORDERS)})",
            path,
        )
    return UNIT_SCALE[units], order


def bvh_text(motion: Motion, units: str = "cm", rotation_order: str = "ZXY") -> str:
    """The whole BVH file for `motion` as text (pure; `write_bvh` adds checks and the atomic write)."""
    scale, order = _check_options(Path("<bvh>"), units, rotation_order)
    offsets = S.tpose_offsets(np.asarray(motion.bones, dtype=np.float64)) * scale  # (17, 3)
    offsets[0] = 0.0
    rot_channels = " ".join(f"{axis}rotation" for axis in order)
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        keyword = "ROOT" if j == 0 else "JOINT"
        lines.append(f"{pad}{keyword} {S.EXPORT_NAMES[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {' '.join(_fmt(offsets[j]))}")
        if j == 0:
            lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition {rot_channels}")
        else:
            lines.append(f"{pad}\tCHANNELS 3 {rot_channels}")
        for child in S.CHILDREN[j]:
            emit(child, depth + 1)
        if not S.CHILDREN[j]:
            bone, fraction, direction = _END_SITE_TIPS[j]
            tip = np.array(direction) * motion.bones[bone] * fraction * scale
            lines.append(f"{pad}\tEnd Site")
            lines.append(f"{pad}\t{{")
            lines.append(f"{pad}\t\tOFFSET {' '.join(_fmt(tip))}")
            lines.append(f"{pad}\t}}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    # Channel blocks in the depth-first order the hierarchy was written in.
    dfs: list[int] = []

    def walk(j: int) -> None:
        dfs.append(j)
        for child in S.CHILDREN[j]:
            walk(child)

    walk(0)
    T = motion.num_frames
    angles = continuous_euler(motion.rotations[:, dfs], order)  # (T, 17, 3) degrees
    # End effectors carry identity; write exact zeros rather than tiny round-off.
    for k, j in enumerate(dfs):
        if not S.CHILDREN[j]:
            angles[:, k] = 0.0
    frames = np.concatenate(
        [np.asarray(motion.root_positions, dtype=np.float64) * scale, angles.reshape(T, 3 * len(dfs))], axis=1
    )
    lines.append("MOTION")
    lines.append(f"Frames: {T}")
    # 12 decimals: Blender's importer (Update Scene FPS) sets fps = round(1 / frame time) and
    # fps_base = fps * frame time, a float32; 8 decimals left 60 fps as 59.99998 (fps_base
    # 1.0000002), 12 make fps_base exactly 1 at every common rate.
    lines.append(f"Frame Time: {1.0 / motion.fps:.12f}")
    for row in frames:
        lines.append(" ".join(_fmt(row)))
    return "\n".join(lines) + "\n"


def write_bvh(motion: Motion, path: str | Path, units: str = "cm", rotation_order: str = "ZXY") -> None:
    """Write `motion` as a BVH file at `path` (atomically).

    units: "cm" (default; positions and offsets x100) or "m".
    rotation_order: the declared Euler channel order, e.g. "ZXY" (intrinsic, BVH semantics).
    Raises ValueError for a Motion with NaN/Inf (nothing is written), InputError for bad options.
    """
    path = Path(path)
    _check_options(path, units, rotation_order)
    motion.check_finite()
    write_text_atomic(path, bvh_text(motion, units, rotation_order))
