"""The two-fold depth ambiguity of a body seen nearly orthographically, resolved by gravity.

Seen from far away, a torso tilted toward the camera by some angle and one tilted away by the
same angle project to the same 2D: each is the other's mirror image through the plane at right
angles to the camera's ray. A camera high above a standing person is the case that matters.
The upright body's torso points back along the ray toward the camera, and its mirror leans
away from the camera by twice the camera's tilt. On such views MotioNet often puts the torso
near the image plane, between the two readings. The 2D fit (`model.refine`) then tilts it to
whichever side it started nearer, often the wrong one (bench/RESULTS.md 32: a standing actor
seen from 54 degrees above at 11 m, read at 83-94 degrees from vertical).

`mirror_runs` finds the runs of frames where the fit chose a side that the network had not, and
whose mirror stands at least `min_gain_deg` more upright by the gravity estimate. `mirrored`
turns the body's root in those runs to the mirror image, tapered at each end so the motion stays
continuous, for a second fit to start from. The caller keeps the second fit only where it
reprojects about as well as the first, so perspective, where the view shows it, still decides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from . import skeleton as S
from .gravity import angle_deg


@dataclass(frozen=True)
class MirrorSettings:
    """When a run of frames is turned to its depth mirror (bench/RESULTS.md 33).

    undecided: the network's torso lies this close to the image plane, |torso . ray| below it;
    decided: the fit's torso has left the plane, |torso . ray| above it;
    min_gain_deg: the mirror is at least this much nearer vertical than the fit;
    min_frames: the shortest run turned (frames at the network's rate);
    taper_frames: frames over which the turn grows at each end of a run;
    max_residual_ratio: the second fit is kept if its residual over the runs is at most this
        times the first fit's.
    """

    undecided: float = 0.35
    decided: float = 0.3
    min_gain_deg: float = 20.0
    min_frames: int = 10
    taper_frames: int = 8
    max_residual_ratio: float = 1.15


def depth_mirror(directions: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """The mirror images `(T, 3)` of unit `directions` through the planes at right angles to the
    unit camera `rays (T, 3)`: the direction a near-orthographic view cannot tell them from."""
    return directions - 2.0 * np.sum(directions * rays, axis=-1, keepdims=True) * rays


def _root_rays(joints: np.ndarray) -> np.ndarray:
    """Unit camera rays `(T, 3)` through the root of camera-frame `joints (T, 17, 3)`."""
    return joints[:, 0] / np.maximum(np.linalg.norm(joints[:, 0], axis=-1, keepdims=True), 1e-9)


def mirror_runs(network_joints: np.ndarray, fitted_joints: np.ndarray, up: np.ndarray,
                settings: MirrorSettings = MirrorSettings()) -> list[tuple[int, int]]:
    """Runs `[(start, end), ...]` (end exclusive) of frames whose fitted torso should be read as
    its depth mirror: the network's torso (`network_joints (T, 17, 3)`, camera frame, any
    unit) near the image plane, the fit's (`fitted_joints`) well out of it, and the mirror at
    least `min_gain_deg` nearer world `up (3,)` (camera frame) than the fit."""
    rays = _root_rays(fitted_joints)
    fitted = S.torso_directions(fitted_joints)
    network_depth = np.abs(np.sum(S.torso_directions(network_joints) * rays, axis=-1))
    fitted_depth = np.abs(np.sum(fitted * rays, axis=-1))
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    gain = angle_deg(fitted, up[None]) - angle_deg(depth_mirror(fitted, rays), up[None])
    wanted = (network_depth < settings.undecided) & (fitted_depth > settings.decided) & (gain >= settings.min_gain_deg)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], wanted.astype(np.int8), [0]])))
    return [(int(s), int(e)) for s, e in zip(edges[::2], edges[1::2]) if e - s >= settings.min_frames]


def mirrored(root_rotations: np.ndarray, fitted_joints: np.ndarray, runs: list[tuple[int, int]],
             taper_frames: int = MirrorSettings.taper_frames) -> np.ndarray:
    """Root rotations `(T, 4)` (w, x, y, z; camera frame) with the body turned, in each run,
    about its root so that its torso becomes its depth mirror (`depth_mirror`). The turn grows
    over `taper_frames` at each end of a run that lies inside the clip and is zero outside, so
    the motion stays continuous for the fit that starts from it."""
    rays = _root_rays(fitted_joints)
    torso = S.torso_directions(fitted_joints)
    mirror = depth_mirror(torso, rays)
    axis = np.cross(torso, mirror)
    sin = np.linalg.norm(axis, axis=-1)
    angle = np.arctan2(sin, np.sum(torso * mirror, axis=-1))
    T = len(torso)
    weight = np.zeros(T)
    for start, end in runs:
        # The turn grows from each end that has frames beyond it; at the clip's first or last
        # frame there is nothing to stay continuous with, so the turn is whole there.
        rising = np.arange(1, end - start + 1) if start > 0 else np.full(end - start, np.inf)
        falling = np.arange(end - start, 0, -1) if end < T else np.full(end - start, np.inf)
        weight[start:end] = np.minimum(np.minimum(rising, falling) / max(taper_frames, 1), 1.0)
    rotvec = axis / np.maximum(sin, 1e-9)[:, None] * (angle * weight)[:, None]
    turn = Rotation.from_rotvec(rotvec)
    xyzw = (turn * Rotation.from_quat(np.roll(root_rotations, -1, axis=-1))).as_quat()
    out = np.roll(xyzw, 1, axis=-1)
    return np.where((weight > 0)[:, None], out, root_rotations)
