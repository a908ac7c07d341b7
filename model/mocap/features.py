"""Training attributes from 17-joint mocap positions: bone lengths, local joint rotations on the
project's T-pose, foot contacts, resampling to the training frame rate and left/right mirroring.

Everything here is pure (numpy in, numpy out) and vectorised over time; the only Python loops run
over the 17 joints. Input positions are `(T, 17, 3)` metres in the project's Y-up world, in the
joint order of `model.skeleton`.

Rotation fitting (`fit_rotations`), with the FK convention of `model.kinematics`
(`global[j] = global[parent] * local[j]`, `pos[c] = pos[parent] + global[parent] * offset[c]`):
- single-child joints get the rotation that turns their child's T-pose direction exactly onto
  the observed bone direction; what is left free is the twist about that bone:
  - hips and shoulders: twist chosen so that the knee / elbow bends about its own hinge axis
    (`HINGE_AXES`), i.e. the knee / elbow rotation is a pure hinge rotation. The hinge is only
    defined when the limb is bent, so the twist is blended towards the minimal twist (relative to
    the parent) as the limb straightens (`HINGE_BLEND_DEG`), and kept continuous in time
    (`_hinge_twist`), which keeps it free of pops;
  - spine: half of the upper body's twist relative to the pelvis (the rest goes to the thorax),
    so a torso twist is shared by the two spine joints instead of landing on one;
  - knees, elbows, neck: minimal (swing-only) rotation; nothing below them can show a twist.
- multi-child joints (root: hips + spine; thorax: neck + shoulders) get the weighted least-squares
  rotation (Kabsch / SVD) of their child directions, each child weighted by
  `length**2 * (joints in its subtree)`: the first-order squared position error that a direction
  error at that child adds to the whole skeleton.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.spatial.transform import Rotation

from .. import skeleton as S
from ..kinematics import np_forward_kinematics
from ..motion import Motion

J = S.JOINT_INDEX

# Local hinge axis of each knee / elbow, expressed in the frame its rotation acts in (its parent's
# frame, i.e. the T-pose axes for a limb in the T-pose), signed so that flexion is a *positive*
# rotation: the knees flex the shin backwards (-Z) about +X; the elbows bring the forearm forwards
# (+Z), which for the left arm (along +X) is a rotation about -Y and for the right arm about +Y.
# The signs are mirror-consistent: mirroring (w, x, y, z) -> (w, x, -y, -z) maps each onto its partner.
HINGE_AXES: dict[int, np.ndarray] = {
    J["right_knee"]: np.array([1.0, 0.0, 0.0]),
    J["left_knee"]: np.array([1.0, 0.0, 0.0]),
    J["left_elbow"]: np.array([0.0, -1.0, 0.0]),
    J["right_elbow"]: np.array([0.0, 1.0, 0.0]),
}
# Bend (degrees between upper and lower limb) over which the hip / shoulder twist blends from the
# minimal twist (straight limb: hinge undefined) to the hinge-aligned twist (smoothstep in between).
HINGE_BLEND_DEG: tuple[float, float] = (5.0, 20.0)

# Foot-contact rule of the paper, stated at 120 fps: within 20 mm of the ground and moving less
# than 1 mm/frame (= 0.12 m/s) over a 5-frame window (= 5/120 s).
CONTACT_HEIGHT_M = 0.02
CONTACT_SPEED_MPS = 0.001 * 120.0
CONTACT_WINDOW_S = 5.0 / 120.0
GROUND_FRACTION = 0.2
# A planted foot held through a crouch (`held_contacts`) stays where it was planted, and its
# ankle stays low:
# - within HELD_RADIUS_M of that place in the floor's plane (friction holds a loaded foot;
#   `postprocess.planted` carries a contact by the same 30 mm);
# - at most HELD_RISE_M above its standing level (a heel raised on the ball of the foot, about a
#   third of the foot's length) and at most `CONTACT_HEIGHT_M` above the other ankle (a foot
#   lifted off the floor rises above the one that stands; in a crouch both heels rise together);
# - rising slower than HELD_LIFT_SPEED_MPS (a foot pushing off for a hop or a step leaves faster);
# - sliding slower than HELD_SLIDE_SPEED_MPS in the floor's plane, averaged over
#   `CONTACT_WINDOW_S` (the paper's 0.12 m/s counts all three axes, so a rising heel breaks it; a
#   foot setting off on its swing passes 0.3 m/s within a few frames, before it has gone 30 mm).
HELD_RADIUS_M = 0.03
HELD_RISE_M = 0.10
HELD_LIFT_SPEED_MPS = 0.5
HELD_SLIDE_SPEED_MPS = 0.3

_EPS = 1e-12


# ---------------------------------------------------------------------------------------------
# validation


def _check_positions(positions: np.ndarray) -> np.ndarray:
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[1:] != (S.NUM_JOINTS, 3):
        raise ValueError(f"positions must be (T, {S.NUM_JOINTS}, 3), got {positions.shape}")
    if not np.all(np.isfinite(positions)):
        raise ValueError("positions contain NaN or Inf")
    return positions


def _check_fps(fps: float, name: str = "fps") -> float:
    fps = float(fps)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"{name} must be a positive number, got {fps}")
    return fps


# ---------------------------------------------------------------------------------------------
# bone lengths


def bone_lengths(positions: np.ndarray) -> np.ndarray:
    """Symmetric bone vector `(10,)` metres from positions `(T, 17, 3)` metres: per-bone median
    over frames (robust to a few bad frames), then left/right mean (`skeleton.BONE_NAMES` order)."""
    positions = _check_positions(positions)
    if positions.shape[0] == 0:
        raise ValueError("positions have no frames")
    return S.bone_lengths_from_positions(positions)


# ---------------------------------------------------------------------------------------------
# rotation helpers (scipy Rotation objects, one per joint, batched over T)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors `(..., 3)` and norms `(...)`; a zero vector stays zero."""
    n = np.linalg.norm(v, axis=-1)
    return v / np.maximum(n, _EPS)[..., None], n


def _perpendicular(a: np.ndarray) -> np.ndarray:
    """A fixed unit vector perpendicular to the unit vector `a (3,)`."""
    trial = np.eye(3)[int(np.argmin(np.abs(a)))]
    return _unit(np.cross(a, trial))[0]


def _swing(a: np.ndarray, b: np.ndarray) -> Rotation:
    """Minimal rotation taking the unit vector `a (3,)` onto the unit vectors `b (T, 3)`.

    Half-angle form `q = (1 + a.b, a x b)` normalised. A zero `b` (degenerate bone) gives the
    identity; `b = -a` (undefined axis) turns about a fixed perpendicular axis.
    """
    w = 1.0 + b @ a
    xyz = np.cross(a, b)
    q = np.concatenate([xyz, w[:, None]], axis=1)  # scipy is scalar-last
    zero = np.linalg.norm(b, axis=1) < 0.5
    q[zero] = (0.0, 0.0, 0.0, 1.0)
    opposite = ~zero & (np.linalg.norm(q, axis=1) < 1e-9)
    q[opposite] = np.append(_perpendicular(a), 0.0)
    return Rotation.from_quat(q)


def _kabsch(rest: np.ndarray, target: np.ndarray, weights: np.ndarray) -> Rotation:
    """Rotations `R (T,)` minimising `sum_c w_c |R rest_c - target_c|^2`.

    rest: `(C, 3)` T-pose child directions; target: `(T, C, 3)` observed unit directions;
    weights: `(C,)`. Batched SVD of `A = sum_c w_c target_c rest_c^T` with the reflection fix.
    """
    A = np.einsum("c,tci,cj->tij", weights, target, rest)
    U, _, Vt = np.linalg.svd(A)
    d = np.sign(np.linalg.det(U @ Vt))
    d[d == 0] = 1.0
    D = np.ones((A.shape[0], 3))
    D[:, 2] = d
    return Rotation.from_matrix((U * D[:, None, :]) @ Vt)


def _twist_angle(rot: Rotation, axis: np.ndarray) -> np.ndarray:
    """Angle `(T,)` radians in (-pi, pi] of the twist part of `rot` about the unit `axis (3,)`
    (swing-twist decomposition: twist = 2 atan2(q_vec . axis, q_w), sign-invariant)."""
    q = rot.as_quat()
    angle = 2.0 * np.arctan2(q[:, :3] @ axis, q[:, 3])
    return _wrap(angle)


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)


def _smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _subtree_sizes() -> np.ndarray:
    size = np.ones(S.NUM_JOINTS)
    for j in range(S.NUM_JOINTS - 1, 0, -1):  # children have larger indices than parents
        size[S.PARENTS[j]] += size[j]
    return size


def canonical_continuous(q: np.ndarray) -> np.ndarray:
    """Sign-fix quaternion tracks `(T, ..., 4)` (w, x, y, z) without changing the rotations:
    consecutive frames in one hemisphere (q_t . q_{t-1} >= 0, a cumulative product of signs, so
    no per-frame loop), then the whole track flipped where needed so that its summed w is >= 0
    (every frame w >= 0 whenever the track never passes a half turn; ties keep frame 0's w >= 0)."""
    q = np.array(q, dtype=np.float64, copy=True)
    if q.shape[0] == 0:
        return q
    step = np.sign(np.sum(q[1:] * q[:-1], axis=-1))
    step[step == 0] = 1.0
    sign = np.concatenate([np.ones((1,) + step.shape[1:]), np.cumprod(step, axis=0)], axis=0)
    q *= sign[..., None]
    total = np.sum(q[..., 0], axis=0)
    first = q[0, ..., 0]
    flip = (total < -1e-12) | ((np.abs(total) <= 1e-12) & (first < 0))
    q *= np.where(flip, -1.0, 1.0)[None, ..., None]
    return q


# ---------------------------------------------------------------------------------------------
# rotation fitting


def fit_rotations(positions: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """Local joint rotations `(T, 17, 4)` (w, x, y, z unit quaternions, identity at end effectors)
    on the project's T-pose so that `np_forward_kinematics(bones, rotations, positions[:, 0])`
    reproduces the bone directions of `positions (T, 17, 3)`: exactly at single-child joints,
    least-squares at the root and thorax (see the module docstring for the twist choices).

    bones: `(10,)` metres (from `bone_lengths`); only the multi-child weights depend on it.
    Frames are a time sequence: the hip/shoulder twist and the quaternion signs are made
    continuous along it (`_hinge_twist`, `canonical_continuous`).
    """
    positions = _check_positions(positions)
    bones = np.asarray(bones, dtype=np.float64)
    if bones.shape != (S.NUM_BONES,):
        raise ValueError(f"bones must be ({S.NUM_BONES},), got {bones.shape}")
    T = positions.shape[0]
    out = np.zeros((T, S.NUM_JOINTS, 4))
    out[..., 0] = 1.0
    if T == 0:
        return out

    parents = np.array(S.PARENTS[1:])
    world_dirs = np.zeros_like(positions)
    world_dirs[:, 1:] = _unit(positions[:, 1:] - positions[:, parents])[0]
    rest = S.TPOSE_DIRECTIONS
    weights = S.per_joint_lengths(bones) ** 2 * _subtree_sizes()

    def kabsch_at(j: int) -> Rotation:
        kids = list(S.CHILDREN[j])
        return _kabsch(rest[kids], world_dirs[:, kids], weights[kids])

    glob: dict[int, Rotation] = {}
    local: dict[int, Rotation] = {}
    root = J["root"]
    glob[root] = local[root] = kabsch_at(root)
    thorax_global = kabsch_at(J["thorax"])

    for j in S.ROTATED_JOINTS:
        if j == root:
            continue
        p = S.PARENTS[j]
        if j == J["thorax"]:
            local[j] = glob[p].inv() * thorax_global
        else:
            (c,) = S.CHILDREN[j]
            v1 = glob[p].inv().apply(world_dirs[:, c])  # child direction in the parent's frame
            rot = _swing(rest[c], v1)
            if c in HINGE_AXES:
                (g,) = S.CHILDREN[c]
                v2 = glob[p].inv().apply(world_dirs[:, g])
                rot = rot * Rotation.from_rotvec(np.outer(_hinge_twist(rot, v1, v2, HINGE_AXES[c]), rest[c]))
            elif j == J["spine"]:
                # thorax relative to a minimal-twist spine: give the spine half its twist.
                tau = _twist_angle((glob[p] * rot).inv() * thorax_global, rest[c])
                rot = rot * Rotation.from_rotvec(np.outer(0.5 * tau, rest[c]))
            local[j] = rot
        glob[j] = glob[p] * local[j]

    for j, rot in local.items():
        out[:, j] = rot.as_quat()[:, [3, 0, 1, 2]]
    return canonical_continuous(out)


def _hinge_twist(swing: Rotation, v1: np.ndarray, v2: np.ndarray, hinge: np.ndarray) -> np.ndarray:
    """Twist `(T,)` radians about the upper-limb bone to apply after `swing` (the minimal rotation
    of the upper limb, in its parent's frame) so that the hinge axis `hinge (3,)` of the lower joint
    lands on the limb-plane normal `v1 x v2` (upper x lower limb directions `(T, 3)`, parent frame):
    the lower joint then bends about its hinge axis by the (positive) flexion angle.

    The full twist `phi` is scaled by a smoothstep of the bend angle (`HINGE_BLEND_DEG`): 0 for a
    straight limb, where the plane is undefined, so it falls back to the minimal twist. A scaled
    angle cannot be continuous on the whole circle (w * phi jumps by 2 w pi where phi wraps
    round), which real data hit when a slightly bent limb bends the "wrong" way relative to the
    minimal twist (raised arms, a hyperextended elbow). So `phi` is unwrapped in time within each
    run of frames with a non-zero weight (re-wrapped to (-pi, pi] at the start of every run): the
    twist then follows the data continuously, and the hinge-aligned result (weight 1) is the same
    rotation as the wrapped one. Frames are therefore taken to be a time sequence.
    """
    cross = np.cross(v1, v2)
    bend = np.arctan2(np.linalg.norm(cross, axis=1), np.sum(v1 * v2, axis=1))
    normal = _unit(cross)[0]
    current = swing.apply(hinge)  # hinge axis under the minimal twist, perpendicular to v1
    phi = np.arctan2(np.sum(v1 * np.cross(current, normal), axis=1), np.sum(current * normal, axis=1))
    weight = _smoothstep(np.degrees(bend), *HINGE_BLEND_DEG)
    active = weight > 0.0
    starts = active & ~np.concatenate([[False], active[:-1]])
    unwrapped = np.unwrap(phi)
    offsets = np.concatenate([[0.0], (unwrapped - phi)[starts]])  # multiples of 2 pi per run
    return weight * (unwrapped - offsets[np.cumsum(starts)])


def fk_residual(positions: np.ndarray, bones: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Per-joint distance `(T, 17)` metres between `positions (T, 17, 3)` and the FK of
    `bones (10,)`, `rotations (T, 17, 4)` rooted at `positions[:, 0]` (fit quality)."""
    positions = _check_positions(positions)
    fk = np_forward_kinematics(bones, rotations, positions[:, 0])
    return np.linalg.norm(fk - positions, axis=-1)


# ---------------------------------------------------------------------------------------------
# foot contacts


def odd_window_frames(seconds: float, fps: float) -> int:
    """Odd window length (frames, at least 1) closest to `seconds` at `fps`."""
    half = int(np.floor((seconds * _check_fps(fps) - 1.0) / 2.0 + 0.5))
    return 2 * max(half, 0) + 1


def contact_window_frames(fps: float) -> int:
    """Odd window length (frames) closest to `CONTACT_WINDOW_S` at `fps`; 5 at 120 fps, 1 at 30."""
    return odd_window_frames(CONTACT_WINDOW_S, fps)


def lowest_level(heights: np.ndarray) -> float:
    """Mean of the lowest `GROUND_FRACTION` of `heights` (any shape, metres): a point's standing
    level over a clip, robust to the few frames it dips lower."""
    heights = np.sort(np.asarray(heights, dtype=np.float64).ravel())
    count = max(1, int(np.ceil(GROUND_FRACTION * heights.size)))
    return float(heights[:count].mean())


def ground_height(positions: np.ndarray) -> float:
    """Ankle ground level, metres: `lowest_level` of both ankles' heights over the clip
    `(T, 17, 3)`. It is the height of the ankle joint centre while standing (about 8 cm above
    the sole), so contact heights are measured from the ankle's own standing level."""
    return lowest_level(positions[:, list(S.FEET), 1])


def _still_near(points: np.ndarray, level: float, fps: float) -> np.ndarray:
    """`(T, 2)` bool: points `(T, 2, 3)` metres within `CONTACT_HEIGHT_M` above `level` and
    slower than `CONTACT_SPEED_MPS`, averaged over `CONTACT_WINDOW_S` (the paper's rule)."""
    near = points[..., 1] - level < CONTACT_HEIGHT_M
    if points.shape[0] < 2:
        return near
    speed = np.linalg.norm(np.gradient(points, 1.0 / fps, axis=0), axis=-1)  # (T, 2) m/s
    mean_speed = uniform_filter1d(speed, size=contact_window_frames(fps), axis=0, mode="nearest")
    return near & (mean_speed < CONTACT_SPEED_MPS)


def _held_forward(said: np.ndarray, ok: np.ndarray, ground_xz: np.ndarray, radius_m: float) -> np.ndarray:
    """`(T,)` bool: frames after a contact run of `said (T,)` that `held_contacts` carries it
    through: every frame since the run's last one is `ok (T,)` and within `radius_m` of the
    ankle's floor-plane position `ground_xz (T, 2)` at that last frame."""
    T = said.shape[0]
    last = np.maximum.accumulate(np.where(said, np.arange(T), -1))  # latest contact frame so far
    after = ~said & (last >= 0)
    near = np.linalg.norm(ground_xz - ground_xz[np.maximum(last, 0)], axis=-1) < radius_m
    broken = np.cumsum(after & ~(near & ok))  # once a frame fails, the carry is over
    return after & (broken == broken[np.maximum(last, 0)])


def held_contacts(contacts: np.ndarray, ankles: np.ndarray, level: float, fps: float) -> np.ndarray:
    """Contacts `(T, 2)` bool carried forward and backward through a crouch.

    In a deep squat the heel rises and the mocap foot tilts: the ankle climbs 40-80 mm above its
    standing level, and on HDM05's rigs the right toe joint swings up with it (it ends above the
    ankle in 8 % of squat frames), so neither the ankle nor the toe passes the paper's 20 mm
    rule while the foot has not moved. A contact found by that rule is therefore carried while
    the ankle `(T, 2, 3)` metres stays within `HELD_RADIUS_M` in the floor's plane of where the
    contact ended (began), at most `HELD_RISE_M` above `level` (`ground_height`) and
    `CONTACT_HEIGHT_M` above the other ankle, rises slower than `HELD_LIFT_SPEED_MPS` and moves
    slower than `HELD_SLIDE_SPEED_MPS` in the floor's plane.
    """
    contacts = np.asarray(contacts, dtype=bool)
    if contacts.shape[0] < 2:
        return contacts.copy()
    velocity = np.gradient(ankles, 1.0 / fps, axis=0)  # (T, 2, 3) m/s
    lift = velocity[..., 1]  # + up
    slide = uniform_filter1d(np.linalg.norm(velocity[..., [0, 2]], axis=-1), size=contact_window_frames(fps),
                             axis=0, mode="nearest")
    heights = ankles[..., 1]
    low = (heights - level < HELD_RISE_M) & (heights - heights[:, ::-1] < CONTACT_HEIGHT_M)
    low &= slide < HELD_SLIDE_SPEED_MPS
    out = contacts.copy()
    for foot in range(2):
        xz = ankles[:, foot][:, [0, 2]]
        ok_fwd = low[:, foot] & (lift[:, foot] < HELD_LIFT_SPEED_MPS)
        ok_bwd = low[:, foot] & (-lift[:, foot] < HELD_LIFT_SPEED_MPS)  # backwards in time, a landing
        out[:, foot] |= _held_forward(contacts[:, foot], ok_fwd, xz, HELD_RADIUS_M)
        out[:, foot] |= _held_forward(contacts[::-1, foot], ok_bwd[::-1], xz[::-1], HELD_RADIUS_M)[::-1]
    return out


def foot_contacts(positions: np.ndarray, fps: float, toes: np.ndarray | None = None,
                  held: bool = True) -> np.ndarray:
    """Foot contacts `(T, 2)` bool for (right, left) foot from positions `(T, 17, 3)` metres.

    The paper's rule, expressed in metres and seconds so it holds at any frame rate: an ankle is in
    contact when it is within `CONTACT_HEIGHT_M` (20 mm) above the ankle ground level
    (`ground_height`; the ankle sits ~8 cm above the sole, so it is compared with its own standing
    height, not the floor) and its speed, averaged over a centred window of `CONTACT_WINDOW_S`
    (5 frames at 120 fps), is below `CONTACT_SPEED_MPS` (1 mm/frame at 120 fps = 0.12 m/s).
    Speeds are central differences (one-sided at the ends); the window is clamped at the ends.

    toes: the rig's toe (ball of the foot) positions `(T, 2, 3)` metres, (right, left), when it
    has them. A foot is then also in contact when its toe passes the same rule against the toes'
    own ground level (`lowest_level` of both toes' heights): a foot standing on its ball with the
    heel raised, the support foot of a kick or a push-off, is on the floor although its ankle is
    30-50 mm up (issue #18's label review; `bench/RESULTS.md` section 19).

    held (default): a contact found so is then carried while the foot stays where it was planted
    (`held_contacts`): through a crouch, whose raised heel and tilted mocap foot pass neither
    20 mm rule, and through the heel-to-toe roll of a stance, which the 0.12 m/s limit rejects
    although the foot is low and has not moved (`bench/RESULTS.md` section 20). False: the two
    still-and-near rules alone.
    """
    positions = _check_positions(positions)
    fps = _check_fps(fps)
    T = positions.shape[0]
    if T == 0:
        return np.zeros((0, 2), dtype=bool)
    feet = positions[:, list(S.FEET)]  # (T, 2, 3)
    level = ground_height(positions)
    contacts = _still_near(feet, level, fps)
    if toes is not None:
        toes = np.asarray(toes, dtype=np.float64)
        if toes.shape != (T, 2, 3):
            raise ValueError(f"toes shape {toes.shape}, expected {(T, 2, 3)}")
        contacts |= _still_near(toes, lowest_level(toes[..., 1]), fps)
    return held_contacts(contacts, feet, level, fps) if held else contacts


# ---------------------------------------------------------------------------------------------
# resampling


def resampled_length(num_frames: int, src_fps: float, dst_fps: float) -> int:
    """Frames after resampling: `floor((T - 1) * dst / src) + 1` (0 for an empty clip), so the
    last output frame never lies past the last input frame."""
    src_fps, dst_fps = _check_fps(src_fps, "src_fps"), _check_fps(dst_fps, "dst_fps")
    if num_frames <= 0:
        return 0
    return int(np.floor((num_frames - 1) * dst_fps / src_fps + 1e-9)) + 1


def _sample_points(num_frames: int, src_fps: float, dst_fps: float) -> np.ndarray:
    """Fractional source-frame index `(T',)` of each output frame; near-integers snapped so that
    coincident times hit input frames exactly."""
    n = resampled_length(num_frames, src_fps, dst_fps)
    s = np.arange(n) * (float(src_fps) / float(dst_fps))
    nearest = np.rint(s)
    s = np.where(np.abs(s - nearest) < 1e-9, nearest, s)
    return np.clip(s, 0.0, num_frames - 1)


def _bracket(s: np.ndarray, num_frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    i0 = np.minimum(np.floor(s).astype(int), max(num_frames - 2, 0))
    i1 = np.minimum(i0 + 1, num_frames - 1)
    return i0, i1, s - i0


def resample_positions(positions: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """Linear interpolation in time of `positions (T, ...)` from `src_fps` to `dst_fps`:
    `(T', ...)` with `T' = resampled_length(T, src, dst)`; frames at coincident times are copied."""
    positions = np.asarray(positions, dtype=np.float64)
    T = positions.shape[0]
    s = _sample_points(T, src_fps, dst_fps)
    if T == 0:
        return positions.copy()
    i0, i1, a = _bracket(s, T)
    a = a.reshape((-1,) + (1,) * (positions.ndim - 1))
    out = (1.0 - a) * positions[i0] + a * positions[i1]
    exact = (a == 0.0).reshape(-1)
    out[exact] = positions[i0[exact]]
    return out


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Shortest-path spherical interpolation of unit quaternions `(..., 4)` at fractions `t (...)`.

    Hand-written because scipy's `Slerp` interpolates one track at a time; this one is vectorised
    over all frames and joints at once (tests compare it with scipy's). Falls back to normalised
    linear interpolation below 1e-6 rad, where the two agree to rounding.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-6
    safe = np.where(small, 1.0, sin)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(small, t, np.sin(t * theta) / safe)
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def resample_rotations(rotations: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """Slerp in time of quaternion tracks `rotations (T, ..., 4)` (w, x, y, z) from `src_fps` to
    `dst_fps`: `(T', ..., 4)`, coincident frames copied, then `canonical_continuous`."""
    rotations = np.asarray(rotations, dtype=np.float64)
    T = rotations.shape[0]
    s = _sample_points(T, src_fps, dst_fps)
    if T == 0:
        return rotations.copy()
    i0, i1, a = _bracket(s, T)
    frac = np.broadcast_to(a.reshape((-1,) + (1,) * (rotations.ndim - 2)), rotations[i0].shape[:-1])
    out = slerp(rotations[i0], rotations[i1], frac)
    exact = a == 0.0
    out[exact] = rotations[i0[exact]]
    return canonical_continuous(out)


def resample_contacts(contacts: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """Nearest-frame resampling of `contacts (T, ...)` (ties take the later frame): `(T', ...)`."""
    contacts = np.asarray(contacts)
    T = contacts.shape[0]
    s = _sample_points(T, src_fps, dst_fps)
    idx = np.minimum(np.floor(s + 0.5).astype(int), max(T - 1, 0))
    return contacts[idx] if T else contacts.copy()


# ---------------------------------------------------------------------------------------------
# mirroring (left/right flip augmentation across the YZ plane, x -> -x)

_MIRROR = list(S.MIRROR)


def mirror_positions(positions: np.ndarray) -> np.ndarray:
    """Mirror image `(T, 17, 3)` of positions `(T, 17, 3)`: x negated, left/right joints swapped."""
    positions = np.asarray(positions, dtype=np.float64)
    return positions[:, _MIRROR] * np.array([-1.0, 1.0, 1.0])


def mirror_rotations(rotations: np.ndarray) -> np.ndarray:
    """Local rotations `(T, 17, 4)` of the mirrored motion: a rotation reflected across the YZ
    plane is `M R M` with `M = diag(-1, 1, 1)`, i.e. (w, x, y, z) -> (w, x, -y, -z); the T-pose is
    mirror-symmetric, so joints are simply swapped with their partners."""
    rotations = np.asarray(rotations, dtype=np.float64)
    return rotations[:, _MIRROR] * S.MIRROR_QUATERNION_SIGNS


# ---------------------------------------------------------------------------------------------
# one clip


@dataclass(frozen=True)
class ClipFeatures:
    """Training attributes of one mocap clip at `fps`.

    bones: `(10,)` metres; rotations: `(T, 17, 4)` local unit quaternions (w, x, y, z), identity
    at end effectors; root_positions: `(T, 3)` metres; contacts: `(T, 2)` bool (right, left
    ankle); fps: frames per second; positions: `(T, 17, 3)` metres, the resampled input.
    """

    bones: np.ndarray
    rotations: np.ndarray
    root_positions: np.ndarray
    contacts: np.ndarray
    fps: float
    positions: np.ndarray

    def __post_init__(self) -> None:
        T = self.rotations.shape[0]
        checks = [
            (self.bones.shape == (S.NUM_BONES,), f"bones shape {self.bones.shape}"),
            (self.rotations.shape == (T, S.NUM_JOINTS, 4), f"rotations shape {self.rotations.shape}"),
            (self.root_positions.shape == (T, 3), f"root_positions shape {self.root_positions.shape}"),
            (self.contacts.shape == (T, 2) and self.contacts.dtype == bool,
             f"contacts shape {self.contacts.shape} dtype {self.contacts.dtype}"),
            (self.positions.shape == (T, S.NUM_JOINTS, 3), f"positions shape {self.positions.shape}"),
            (self.fps > 0, f"fps {self.fps}"),
        ]
        bad = [msg for ok, msg in checks if not ok]
        if bad:
            raise ValueError("invalid ClipFeatures: " + ", ".join(bad))

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    def residual(self) -> np.ndarray:
        """FK fit error `(T, 17)` metres of `rotations` against `positions`."""
        return fk_residual(self.positions, self.bones, self.rotations)

    def mirrored(self) -> "ClipFeatures":
        """The left/right mirror image of the clip (flip augmentation)."""
        return ClipFeatures(
            bones=self.bones.copy(),
            rotations=mirror_rotations(self.rotations),
            root_positions=self.root_positions * np.array([-1.0, 1.0, 1.0]),
            contacts=self.contacts[:, ::-1].copy(),
            fps=self.fps,
            positions=mirror_positions(self.positions),
        )

    def to_motion(self) -> Motion:
        """The clip as a `Motion` (contacts as 0/1 probabilities)."""
        return Motion(
            bones=self.bones.copy(),
            rotations=self.rotations.copy(),
            root_positions=self.root_positions.copy(),
            contacts=self.contacts.astype(np.float64),
            fps=self.fps,
        )


def extract_features(positions: np.ndarray, fps: float, target_fps: float = 30.0,
                     toes: np.ndarray | None = None) -> ClipFeatures:
    """All training attributes of a clip `positions (T, 17, 3)` metres at `fps`, at `target_fps`.

    Bones use every native frame. Contacts are detected at the native rate (the rule's speeds and
    window are defined on dense samples) and then taken at the nearest frame. Positions are
    resampled linearly and the rotations fitted on the resampled frames, so FK matches the
    returned positions exactly where the data allow (integer rate ratios just pick frames).
    toes: `(T, 2, 3)` metres, the rig's toes when it has them, for the contacts (`foot_contacts`).
    """
    positions = _check_positions(positions)
    fps = _check_fps(fps)
    target_fps = _check_fps(target_fps, "target_fps")
    if positions.shape[0] == 0:
        raise ValueError("positions have no frames")
    bones = bone_lengths(positions)
    contacts = resample_contacts(foot_contacts(positions, fps, toes), fps, target_fps)
    resampled = resample_positions(positions, fps, target_fps)
    rotations = fit_rotations(resampled, bones)
    return ClipFeatures(
        bones=bones,
        rotations=rotations,
        root_positions=resampled[:, 0].copy(),
        contacts=contacts,
        fps=target_fps,
        positions=resampled,
    )
