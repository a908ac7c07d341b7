"""`Motion`: what the network (after post-processing) hands to the exporters. Arrays only, one
object per clip (no per-frame objects)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import skeleton as S
from .kinematics import np_forward_kinematics


@dataclass(frozen=True)
class Motion:
    """A clip on the 17-joint skeleton.

    bones: `(10,)` symmetric bone lengths in metres (order `skeleton.BONE_NAMES`).
    rotations: `(T, 17, 4)` local unit quaternions (w, x, y, z); identity at end effectors.
    root_positions: `(T, 3)` metres.
    contacts: `(T, 2)` foot-contact probabilities in [0, 1] for (right, left) ankle.
    fps: frames per second.
    root_depth: `(T,)` raw network root depth (skeleton units), kept for NPZ export; optional.
    """

    bones: np.ndarray
    rotations: np.ndarray
    root_positions: np.ndarray
    contacts: np.ndarray
    fps: float
    root_depth: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        T = self.rotations.shape[0]
        checks = [
            (self.bones.shape == (S.NUM_BONES,), f"bones shape {self.bones.shape}"),
            (self.rotations.shape == (T, S.NUM_JOINTS, 4), f"rotations shape {self.rotations.shape}"),
            (self.root_positions.shape == (T, 3), f"root_positions shape {self.root_positions.shape}"),
            (self.contacts.shape == (T, 2), f"contacts shape {self.contacts.shape}"),
            (self.fps > 0, f"fps {self.fps}"),
        ]
        bad = [msg for ok, msg in checks if not ok]
        if bad:
            raise ValueError("invalid Motion: " + ", ".join(bad))

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def duration(self) -> float:
        """Seconds."""
        return self.num_frames / self.fps

    def positions(self) -> np.ndarray:
        """World joint positions `(T, 17, 3)` metres."""
        return np_forward_kinematics(self.bones, self.rotations, self.root_positions)

    def check_finite(self) -> None:
        """Raise ValueError if anything is NaN/Inf or a quaternion is not unit length (1e-4)."""
        for name in ("bones", "rotations", "root_positions", "contacts"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"Motion.{name} contains NaN or Inf")
        norms = np.linalg.norm(self.rotations, axis=-1)
        if self.num_frames and np.max(np.abs(norms - 1.0)) > 1e-4:
            raise ValueError("Motion.rotations are not unit quaternions")

    def with_(self, **changes) -> "Motion":
        """A copy with some fields replaced."""
        return replace(self, **changes)


def transform_motion(motion: Motion, rotation, translation: np.ndarray) -> Motion:
    """Apply the rigid transform `p -> R p + t` to a Motion (`rotation`: a scipy Rotation):
    the root rotation is pre-multiplied by R and root positions `(T, 3)` are transformed;
    local joint rotations, bones and contacts are unchanged, so every FK joint position moves
    rigidly. Used to leave a virtual camera (inference) and to enter the world frame."""
    from . import quaternion as Q

    rotations = np.array(motion.rotations, dtype=np.float64, copy=True)
    T = motion.num_frames
    if T:
        root = rotation * Q.to_scipy(rotations[:, 0])
        rotations[:, 0] = Q.from_scipy(root, (T,))
    roots = np.asarray(motion.root_positions, dtype=np.float64)
    roots = roots @ rotation.as_matrix().T + np.asarray(translation, dtype=np.float64)
    return motion.with_(rotations=rotations, root_positions=roots)
