"""`RawClip`: joint positions of one mocap clip on its own rig, before mapping to the 17-joint
skeleton; plus the two pure helpers every reader shares (up-axis and unit detection).

World convention (the project's): right-handed, Y up, metres. Readers convert to it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class RawClip:
    """Global joint positions of a clip on the file's own rig.

    joint_names: (J,) names as in the file (BVH End Sites and ASF bone ends: see the readers).
    parents: (J,) index of each joint's parent, -1 for the root; parents precede children.
    positions: (T, J, 3) float64 metres, right-handed Y-up world.
    fps: frames per second; path: the file read; source: short format tag ("bvh", "asf/amc").
    metres_per_unit: the factor the reader applied to the file's lengths; unit_inferred: whether
    that factor was guessed from the clip's height (BVH has no unit field) rather than declared
    by the file (ASF `:units`) or the caller, so the rig mapper may revise it from bone lengths.
    world_rotation: (3, 3) the proper rotation the reader applied to the file's axes to make it
    Y-up (row 1 is the file axis that became up).
    """

    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    positions: np.ndarray
    fps: float
    path: Path
    source: str
    metres_per_unit: float = 1.0
    unit_inferred: bool = False
    world_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    @property
    def num_frames(self) -> int:
        return int(self.positions.shape[0])

    def index(self, name: str) -> int:
        """Index of joint `name` (exact match); ValueError when absent."""
        return self.joint_names.index(name)


# ---------------------------------------------------------------------------------------------
# Up axis. A file may be Y-up (BVH/Acclaim convention) or Z-up (3ds Max/Blender exports). We
# decide from the posed data, not the zero-rotation rest pose, because some rigs (iClone CC_Base)
# store offsets in rotated bone frames so their rest pose is not a human shape; the posed frames
# are the ground truth of the world frame. "Head above feet" is measured by joint names that
# every humanoid rig uses; a rig without such names is assumed to follow the BVH/ASF convention.

_HEAD_RE = re.compile(r"head", re.IGNORECASE)
_FOOT_RE = re.compile(r"foot|ankle|toe", re.IGNORECASE)

# Rotation taking each possible up direction (axis index, sign) onto +Y, as a proper rotation
# (never a mirror, so left stays left).
_TO_Y_UP: dict[tuple[int, int], np.ndarray] = {
    (1, 1): np.eye(3),
    (1, -1): np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], float),  # 180 deg about X
    (2, 1): np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float),  # -90 deg about X: Z -> Y
    (2, -1): np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float),  # +90 deg about X: -Z -> Y
    (0, 1): np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float),  # +90 deg about Z: X -> Y
    (0, -1): np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]], float),  # -90 deg about Z: -X -> Y
}


def axis_label(rotation: np.ndarray) -> str:
    """The file axis a Y-up rotation `(3, 3)` turned into +Y, as "+Y", "-Z", ... (row 1)."""
    row = np.asarray(rotation)[1]
    axis = int(np.argmax(np.abs(row)))
    return ("+" if row[axis] > 0 else "-") + "XYZ"[axis]


def to_y_up(axis: int, sign: int) -> np.ndarray:
    """The proper rotation `(3, 3)` taking world axis `axis` (0, 1, 2) with `sign` (+-1) onto +Y."""
    return _TO_Y_UP[(axis, sign)]


def sample_frames(num_frames: int, count: int = 32) -> np.ndarray:
    """Up to `count` evenly spaced frame indices `(k,)` covering the clip."""
    return np.unique(np.linspace(0, max(num_frames - 1, 0), min(count, max(num_frames, 1))).round().astype(int))


def up_rotation(positions: np.ndarray, joint_names: tuple[str, ...]) -> np.ndarray:
    """Rotation `(3, 3)` that makes the clip Y-up: the world axis along which the head joints sit
    above the foot joints (median over sampled frames of `positions` `(T, J, 3)`) goes to +Y.
    Identity when the rig has no joint named like a head or a foot."""
    heads = [i for i, n in enumerate(joint_names) if _HEAD_RE.search(n)]
    feet = [i for i, n in enumerate(joint_names) if _FOOT_RE.search(n)]
    if not heads or not feet or positions.shape[0] == 0:
        return np.eye(3)
    frames = positions[sample_frames(positions.shape[0])]
    up = np.median(frames[:, heads].mean(axis=1) - frames[:, feet].mean(axis=1), axis=0)
    axis = int(np.argmax(np.abs(up)))
    if up[axis] == 0.0:
        return np.eye(3)
    return _TO_Y_UP[(axis, 1 if up[axis] > 0 else -1)]


# ---------------------------------------------------------------------------------------------
# Units. BVH has no unit field. Metres per file unit for the units we meet in practice; "cmu" is
# the CMU/Acclaim unit of the CMU database, (1/0.45) inch.

UNIT_FACTORS: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.0254 / 0.45,
}
# Typical adult stature: the unit that brings the clip's height closest (in log scale) to this
# wins. Neighbouring candidates differ by >= 2.2x, so anyone from about 1.15 m to 2.5 m (or a
# pose 1.5x taller or shorter than standing) gets the right unit.
TYPICAL_STATURE_M = 1.7


def unit_factor(name: str) -> float:
    """Metres per file unit for a unit name in `UNIT_FACTORS` or a positive number as text;
    ValueError otherwise."""
    key = name.strip().lower()
    if key in UNIT_FACTORS:
        return UNIT_FACTORS[key]
    aliases = {"meter": "m", "meters": "m", "metre": "m", "metres": "m", "centimeters": "cm",
               "centimetres": "cm", "millimetres": "mm", "millimeters": "mm", "in": "inch",
               "inches": "inch", "acclaim": "cmu"}
    if key in aliases:
        return UNIT_FACTORS[aliases[key]]
    value = float(key)  # ValueError for anything else
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"unit factor must be positive, got {name!r}")
    return value


def clip_height(positions_y_up: np.ndarray) -> float:
    """Height of the clip in its own units: the 90th percentile over sampled frames of the
    vertical extent (max - min Y over joints) of `positions_y_up` `(T, J, 3)`. The percentile
    ignores the odd frame with raised arms and still finds a standing pose in clips that crouch."""
    frames = positions_y_up[sample_frames(positions_y_up.shape[0])]
    extent = frames[..., 1].max(axis=1) - frames[..., 1].min(axis=1)
    return float(np.percentile(extent, 90))


def infer_unit(positions_y_up: np.ndarray) -> tuple[str, float]:
    """(unit name, metres per unit) of `UNIT_FACTORS` making the clip's height most plausible."""
    height = clip_height(positions_y_up)
    if not np.isfinite(height) or height <= 0:
        return "m", 1.0
    name = min(UNIT_FACTORS, key=lambda u: abs(np.log(height * UNIT_FACTORS[u] / TYPICAL_STATURE_M)))
    return name, UNIT_FACTORS[name]
