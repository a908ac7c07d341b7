"""Camera frame -> a Y-up world frame with the floor at Y = 0.

The network predicts the motion in the camera frame (X right, Y up, Z toward the viewer), so a
tilted or rolled camera leaves the floor tilted. `to_world` finds the floor from the ankles while
the feet are predicted to be in contact, levels it, and turns/translates the clip so that the
performer starts at the origin facing +Z. The whole thing is one rigid transform applied to the
root (rotation pre-multiplied, position transformed); local joint rotations are untouched.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from .. import quaternion as Q
from .. import skeleton as S
from ..gravity import GravityEstimate, angle_deg
from ..motion import Motion, transform_motion
from .contacts import still_ankle_level
from .foot_ik import rotations_between

GroundMethod = Literal["plane", "line", "gravity", "camera_up", "identity"]
# With a gravity estimate, world up is the estimate and the contacts set only the floor's level.
# Measured on the validation subjects with the widened cameras (bench/bench_world.py, 19 clips):
# even with the *true* gravity, letting a floor plane or line fitted to the predicted ankles
# override it whenever the two agreed within 10 degrees cost 4.7 degrees of world-up error on
# average, against 0.0 for gravity alone: the ankles' predicted depths tilt such fits.

_HEAD = S.JOINT_INDEX["head"]
_FEET = list(S.FEET)


@dataclass(frozen=True)
class GroundFit:
    """The floor estimated from ankle positions (camera frame).

    normal: `(3,)` unit vector pointing from the floor toward the head.
    ankle_height: mean of `points @ normal` over the inliers, metres: the contact ankle level.
    inliers: `(N,)` bool, which input points defined the fit.
    method: "plane" (points spread in 2D: normal from a plane fit), "line" (spread along one
        direction only: the normal is the camera up made perpendicular to that direction) or
        "camera_up" (too few or clustered points: the camera's up axis, or the estimated
        gravity when the caller passes that as `camera_up`).
    """

    normal: np.ndarray
    ankle_height: float
    inliers: np.ndarray
    method: GroundMethod


@dataclass(frozen=True)
class WorldAlignment:
    """The rigid transform `world = R @ camera + t` that `to_world` applied.

    rotation: `(4,)` unit quaternion (w, x, y, z) camera -> world.
    translation: `(3,)` metres.
    ground_normal: `(3,)` fitted floor normal in the camera frame (maps to +Y).
    ground_method: how the normal was found: "plane" / "line" (fitted to the foot contacts,
        see `GroundFit`), "gravity" (the clip's estimated gravity, `model.gravity`), "camera_up"
        (no gravity estimate and too few contacts: the camera's up axis) or "identity".
    contact_frames_used: number of (frame, foot) ankle samples that defined the floor.
    gravity: the clip's gravity estimate in the camera frame, when there was one.
    floor_gravity_angle_deg: angle between the contact floor's normal and the gravity estimate
        (NaN when either is missing).
    level_from: what set the floor's level: "contacts" (the ankles in contact), "still ankles"
        (no contacts: where the lower ankle stands while still) or "lowest ankles" (neither).
    """

    rotation: np.ndarray
    translation: np.ndarray
    ground_normal: np.ndarray
    ground_method: GroundMethod
    contact_frames_used: int
    gravity: GravityEstimate | None = None
    floor_gravity_angle_deg: float = float("nan")
    level_from: str = "contacts"

    @staticmethod
    def identity() -> "WorldAlignment":
        """The alignment of `camera_space`: nothing moves."""
        return WorldAlignment(
            rotation=Q.np_qidentity(()), translation=np.zeros(3),
            ground_normal=np.array([0.0, 1.0, 0.0]), ground_method="identity",
            contact_frames_used=0,
        )

    def to_dict(self) -> dict:
        """JSON-ready description (for the NPZ summary and `--json` reports)."""
        return {
            "up_from": self.ground_method,
            "ground_normal_camera": [round(float(x), 6) for x in self.ground_normal],
            "contact_samples_used": int(self.contact_frames_used),
            "level_from": self.level_from,
            "gravity": None if self.gravity is None else {
                k: (round(v, 4) if isinstance(v, float) else v if k in ("given", "from_lines") else [round(x, 6) for x in v])
                for k, v in self.gravity.to_dict().items()},
            "floor_gravity_angle_deg": (None if not np.isfinite(self.floor_gravity_angle_deg)
                                        else round(float(self.floor_gravity_angle_deg), 3)),
            "rotation_wxyz": [round(float(x), 8) for x in self.rotation],
            "translation_m": [round(float(x), 6) for x in self.translation],
        }

    def matrix(self) -> np.ndarray:
        """`(3, 3)` rotation matrix R."""
        return Q.to_scipy(self.rotation).as_matrix()[0]

    def view_axis(self) -> np.ndarray:
        """`(3,)` unit vector: the direction the camera looks (camera -Z) in the world frame."""
        return self.matrix() @ np.array([0.0, 0.0, -1.0])

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame points `(..., 3)` -> world `(..., 3)`."""
        return np.asarray(points, dtype=np.float64) @ self.matrix().T + self.translation


def standing_ankle_height(bones: np.ndarray) -> float:
    """Height in metres of the ankle centre above the floor when standing, for `bones (10,)`:
    where `to_world` puts contact ankles, and the `ground_y` that `foot_ik` wants in world space."""
    return S.ANKLE_HEIGHT_FRACTION * S.stature(np.asarray(bones, dtype=np.float64))


def _robust_extent(proj: np.ndarray) -> float:
    """5-95 percentile range of 1-D projections (a spread that ignores a few outliers)."""
    lo, hi = np.percentile(proj, [5.0, 95.0])
    return float(hi - lo)


def _normal_from_points(
    points: np.ndarray, camera_up: np.ndarray, min_extent_m: float
) -> tuple[np.ndarray, GroundMethod]:
    """Floor normal (unoriented) of `points (N, 3)` and how it was found."""
    if len(points) >= 2:
        centred = points - points.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        axes = vt if vt.shape[0] == 3 else None
        ext = [_robust_extent(centred @ v) for v in vt[:2]]
        if axes is not None and ext[1] >= min_extent_m:
            return axes[2], "plane"
        if ext[0] >= min_extent_m:
            # The points lie along one line (e.g. walking straight): the floor contains that
            # line; its rotation about the line is unobservable, take the camera up for it.
            line = vt[0]
            n = camera_up - (camera_up @ line) * line
            if np.linalg.norm(n) > 1e-6:
                return n / np.linalg.norm(n), "line"
    return camera_up, "camera_up"


def fit_ground(
    points: np.ndarray,
    camera_up: np.ndarray,
    up_hint: np.ndarray | None = None,
    min_extent_m: float = 0.3,
    min_tolerance_m: float = 0.03,
    iterations: int = 4,
) -> GroundFit:
    """Robust floor fit to contact ankle positions `points (N, 3)` metres, camera frame.

    Least squares (SVD) on the points, then points whose distance from the plane deviates from
    the median by more than max(3 robust sigmas, `min_tolerance_m`) are dropped and the fit is
    repeated until the inlier set is stable. A direction counts as "spread" when the 5-95
    percentile extent of the points along it is at least `min_extent_m`; with too little spread
    the normal falls back as described in `GroundFit`. `up_hint (3,)` (e.g. mean head - ankle)
    orients a fitted normal toward the head; `camera_up (3,)` is used as is.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    up = np.asarray(camera_up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    hint = up if up_hint is None else np.asarray(up_hint, dtype=np.float64)
    mask = np.ones(len(points), dtype=bool)
    normal, method = up, "camera_up"
    for _ in range(iterations):
        if mask.sum() == 0:
            break
        normal, method = _normal_from_points(points[mask], up, min_extent_m)
        if method != "camera_up" and normal @ hint < 0:
            normal = -normal
        r = points @ normal
        med = np.median(r[mask])
        mad = np.median(np.abs(r[mask] - med))
        new_mask = np.abs(r - med) <= max(3.0 * 1.4826 * mad, min_tolerance_m)
        if np.array_equal(new_mask, mask):
            break
        mask = new_mask
    height = float(np.mean(points[mask] @ normal)) if mask.any() else float("nan")
    return GroundFit(normal=normal, ankle_height=height, inliers=mask, method=method)


def _forward_yaw(root_rotation: Rotation) -> Rotation:
    """Rotation about +Y that turns the horizontal forward direction of `root_rotation`
    (already levelled) onto +Z."""
    fwd = root_rotation.apply([0.0, 0.0, 1.0]).reshape(3)
    fwd[1] = 0.0
    if np.linalg.norm(fwd) < 0.3:
        # Torso nearly horizontal (lying, bending over): forward = hip axis (left, +X) x up.
        left = root_rotation.apply([1.0, 0.0, 0.0]).reshape(3)
        fwd = np.array([-left[2], 0.0, left[0]])
    heading = np.arctan2(fwd[0], fwd[2])  # angle from +Z toward +X
    return Rotation.from_rotvec([0.0, -heading, 0.0])


def to_world(
    motion: Motion,
    camera_up: np.ndarray | None = None,
    contact_threshold: float = 0.5,
    min_extent_m: float = 0.3,
    gravity: GravityEstimate | None = None,
) -> tuple[Motion, WorldAlignment]:
    """Camera-frame Motion -> Y-up world Motion and the transform applied.

    (a) World up. With a `gravity` estimate (the usual case, `model.gravity`) it is that
        estimate; the floor fitted to the ankles in contact (`fit_ground`) only reports its angle
        to it (`floor_gravity_angle_deg`). Without one: the floor fit, falling back to
        `camera_up (3,)` (default camera +Y). World up becomes +Y, which removes camera pitch and
        roll; `WorldAlignment.ground_method` says which evidence was used.
    (b) Y = 0 lies `skeleton.ANKLE_HEIGHT_FRACTION * stature` below the mean contact ankle
        height (the ankle centre sits above the sole). With no contacts at all, the ankle level
        is where the lower ankle stands while it is still (`contacts.still_ankle_level`), and
        the 10th percentile over frames of the lower ankle when it is never still for long.
    (c) A yaw about Y turns the body's forward direction at frame 0 onto +Z.
    (d) The root at frame 0 goes to X = Z = 0.
    """
    (out,), align = to_world_shared([motion], camera_up, contact_threshold, min_extent_m, gravity)
    return out, align


def to_world_shared(
    motions: Sequence[Motion],
    camera_up: np.ndarray | None = None,
    contact_threshold: float = 0.5,
    min_extent_m: float = 0.3,
    gravity: GravityEstimate | None = None,
) -> tuple[list[Motion], WorldAlignment]:
    """Camera-frame Motions of people filmed together -> one Y-up world frame for all, and the
    transform applied to each (`to_world` for one person).

    World up is `gravity` when given (one estimate for the shared camera: `pool_gravity` of
    each person's), else the floor fitted to the first person's contact ankles, as `to_world`
    does (pooling everyone's ankles fitted one tilted plane through two people whose floors
    were 0.5 m apart, tests/test_postprocess_world_shared.py). The floor's level is the lowest
    at which anyone's feet are in contact (the median of their contact ankles along world up),
    so someone on a box stands above Y = 0 and the others on it, as far as the network's
    depths agree (`own_floor_heights` then says where each stands); Y = 0 lies below that level
    by the first person's ankle height; the first person starts at X = Z = 0 facing +Z, and the
    others keep where they were relative to them.
    """
    if not motions:
        raise ValueError("no motion to place")
    up = np.array([0.0, 1.0, 0.0]) if camera_up is None else np.asarray(camera_up, dtype=np.float64)
    if up.shape != (3,) or not np.all(np.isfinite(up)) or np.linalg.norm(up) < 1e-9:
        raise ValueError(f"camera_up must be a finite non-zero 3-vector, got {camera_up!r}")
    if gravity is not None:
        up = np.asarray(gravity.up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    first = motions[0]
    if first.num_frames == 0:
        return list(motions), WorldAlignment.identity()

    ankles, contacts = [], []
    for m in motions:
        a = m.positions()[:, _FEET]  # (T, 2, 3)
        ankles.append(a)
        contacts.append(a[np.asarray(m.contacts) > contact_threshold])
    pos = first.positions()  # (T, 17, 3)
    hint = np.mean(pos[:, _HEAD] - ankles[0].mean(axis=1), axis=0)
    fit = fit_ground(contacts[0], up, up_hint=hint, min_extent_m=min_extent_m)
    normal, method = fit.normal, fit.method
    ankle_level = fit.ankle_height
    used = int(fit.inliers.sum())
    agreement = float(angle_deg(normal, up)) if gravity is not None and method == "plane" else float("nan")
    if gravity is not None:
        normal, method = up, "gravity"
        if used:  # the contacts still say where the floor is, along gravity
            ankle_level = float(np.median(contacts[0][fit.inliers] @ normal))
    if len(motions) > 1 and used:
        # The floor is the lowest level anyone stands on (someone on a box stands above it).
        ankle_level = min([ankle_level] + [float(np.median(c @ normal)) for c in contacts[1:] if len(c)])
    level_from = "contacts"
    if used == 0:
        still = still_ankle_level(ankles[0], normal, first.fps)
        if still is not None:
            ankle_level, level_from = still, "still ankles"
        else:
            ankle_level, level_from = float(np.percentile((ankles[0] @ normal).min(axis=1), 10.0)), "lowest ankles"
    floor = ankle_level - standing_ankle_height(first.bones)

    level = rotations_between(normal[None], np.array([[0.0, 1.0, 0.0]]))[0]
    yaw = _forward_yaw(level * Q.to_scipy(first.rotations[0, 0]))
    rot = yaw * level
    root0 = rot.apply(np.asarray(first.root_positions[0], dtype=np.float64))
    # R maps the normal to +Y, so (R p)_y = p . normal and the floor goes to Y = 0.
    translation = np.array([-root0[0], -floor, -root0[2]])
    out = [transform_motion(m, rot, translation) for m in motions]
    align = WorldAlignment(
        rotation=Q.from_scipy(Rotation.concatenate([rot]), ()), translation=translation,
        ground_normal=normal, ground_method=method, contact_frames_used=used,
        gravity=gravity, floor_gravity_angle_deg=agreement, level_from=level_from,
    )
    return out, align


# A person whose own contacts lie within this share of their stature of the shared floor stands
# on it: a step or the network's depth error, not a box. A tenth of the stature (17 cm at 1.75 m)
# is one stair's rise; it is a physical bound, not fitted. It can be smaller than the floor
# levels' quarter (`floor_levels`): a person held on their own contacts' level is held as
# following them alone would hold them, so a depth error here costs no more than it does there.
SAME_FLOOR_STATURE_SHARE = 0.1


def own_floor_heights(motions: Sequence[Motion], contact_threshold: float = 0.5,
                      same_floor_share: float = SAME_FLOOR_STATURE_SHARE) -> list[float]:
    """Where each of `to_world_shared`'s placed `motions` stands: the world Y (metres) of the
    floor under their own contacts, so that what runs after it (motion contacts, the slide onto
    the floor, foot IK) holds their feet there and does not drag someone on a box down to the
    shared floor. That floor is their contact ankles' median height less their standing ankle
    height; 0.0 (the shared floor) when it lies within `same_floor_share` of their stature of
    it, and when they have no contacts."""
    heights = []
    for m in motions:
        contact = np.asarray(m.contacts) > contact_threshold
        if not contact.any():
            heights.append(0.0)
            continue
        level = float(np.median(m.positions()[:, _FEET, 1][contact])) - standing_ankle_height(m.bones)
        heights.append(level if abs(level) > same_floor_share * S.stature(np.asarray(m.bones)) else 0.0)
    return heights


def start_at_origin(motions: Sequence[Motion]) -> list[Motion]:
    """World-frame motions moved together, horizontally, so that the first one's root starts at
    X = Z = 0 again (the floor stays at Y = 0; everyone keeps their place relative to the first).
    `to_world` puts it there; steps after it that move the body (`planted.keep_planted`) may
    shift it by a few centimetres."""
    if not motions or motions[0].num_frames == 0:
        return list(motions)
    offset = np.asarray(motions[0].root_positions[0], dtype=np.float64) * np.array([1.0, 0.0, 1.0])
    return [m.with_(root_positions=np.asarray(m.root_positions) - offset) for m in motions]


def pool_gravity(estimates: Sequence[GravityEstimate | None], frames: Sequence[int]) -> GravityEstimate | None:
    """One gravity estimate for people filmed by one camera, from each person's (`None`: that
    person had none): the unit mean of their `up (3,)` vectors weighted by `frames` (each
    person's frame count). `spread_deg` is the frame-weighted RMS, over people, of each
    estimate's own spread combined with its angle to the pooled up, so people who disagree
    make a large spread. With one estimate, that estimate; None when no one had one. When the
    scene's edges corrected every person's estimate, the angles they set or bounded stay marked
    (`from_lines`)."""
    pairs = [(g, float(n)) for g, n in zip(estimates, frames, strict=True) if g is not None and n > 0]
    if not pairs:
        return None
    if len(pairs) == 1:
        return pairs[0][0]  # one person: their estimate as the network gave it
    w = np.array([n for _, n in pairs])
    ups = np.array([np.asarray(g.up, dtype=np.float64) / np.linalg.norm(g.up) for g, _ in pairs])  # (P, 3)
    pooled = (w[:, None] * ups).sum(axis=0)
    if np.linalg.norm(pooled) < 1e-9:  # opposite estimates: keep the best-ranked person's
        pooled = ups[0]
    pooled = pooled / np.linalg.norm(pooled)
    off = np.array([float(angle_deg(u, pooled)) for u in ups])  # (P,) degrees
    own = np.array([g.spread_deg for g, _ in pairs])
    spread = float(np.sqrt(np.sum(w * (own ** 2 + off ** 2)) / w.sum()))
    # The scene's edges are the same for everyone: when they set every person's roll (and held
    # each pitch in the range they allow), the pooled up has that roll and a pitch in that range,
    # so it carries every angle they set or bounded for anyone.
    marks = [set(g.from_lines) for g, _ in pairs]
    from_lines = tuple(a for a in ("pitch", "roll") if any(a in m for m in marks)) if all(marks) else ()
    return replace(GravityEstimate.from_up(pooled, spread_deg=spread), from_lines=from_lines)


def camera_space(motion: Motion) -> tuple[Motion, WorldAlignment]:
    """The `--camera-space` path: the Motion unchanged and an identity alignment."""
    return motion, WorldAlignment.identity()
