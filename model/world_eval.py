"""World-frame evaluation: what a user sees after import, not an aligned pose.

Each held-out clip is seen by a seeded random camera of `camera.WIDE_CAMERAS` (pitch -20..60
degrees, roll +-15, the performer anywhere in a 16:9 frame, focal errors), turned into pixels,
and run through the same path as `motionet video`: `Predictor.predict` (virtual camera, network,
2D fit, gravity estimate), `postprocess.world.to_world` and contact foot IK. The result is
compared with the mocap in its own gravity-aligned world.

Metrics (frame-weighted over clips unless said otherwise):
- torso_lean_error_deg: angle between the predicted and the true torso direction (hip centre ->
  shoulder centre) after one rotation about the vertical for the whole clip, so that only the
  lean (and its direction) counts, not the heading;
- lean_from_vertical_error_deg: |angle of the predicted torso from vertical - the true one|, per
  frame: issue #18's own definition ("angle of hips -> shoulders from vertical, output against
  truth"). It ignores which way the torso leans, so it is never above torso_lean_error_deg (the
  triangle inequality on the sphere); for a torso lying flat, a heading error within the clip
  counts in torso_lean_error_deg and not here;
- gravity_mpjpe_mm: root-relative joint error after one rotation about the vertical and one
  scale for the whole clip (tilt and lean count, unlike PA-MPJPE);
- up_error_deg: angle between the world up the output used and the true one (per clip);
  pitch_error_deg / roll_error_deg: the gravity estimate's errors (per clip, median);
- contact_f1_right / contact_f1_left: F1 of the output's foot contacts (p > 0.5) against the
  mocap labels (F1, not accuracy: a head that always says "contact" scores well on accuracy);
  contact_precision / contact_recall: both feet pooled, to tell false alarms from misses;
- floor_error_mm: mean |predicted - true| ankle height above the floor over the frames where
  the mocap foot is in contact (a floating or sinking foot scores its height);
- sunk_share, sunk_mm: over every frame and both feet, the share of ankles more than
  `SUNK_LIMIT_M` (2 cm) below the output's own standing ankle height (its floor, scaled to the true
  stature), and the mean depth below it in mm (0 above it): "nothing sinks", read from the output
  alone, in frames with and without contact; the mocap's own figures, against the truth's
  standing height, are sunk_share_truth and sunk_truth_mm;
- foot_slide_mm: mean ankle displacement (3-D, mm per frame at `MODEL_FPS`) between consecutive
  frames where the mocap foot is in contact in both, the prediction scaled to the true stature:
  how far a planted foot skates in the output (GVHMR's "foot sliding", on ankles). The mocap's
  own figure is foot_slide_truth_mm, since its labels allow up to 0.12 m/s;
- root_error_mm: mean distance of the predicted world root from the true one after one rotation
  about the vertical and one translation for the whole clip (the prediction scaled to the true
  stature): whether the path through the room is right, which root-relative numbers ignore;
- root_accel_error_mm: mean |predicted - true| acceleration of the world root (mm/frame^2):
  jitter that the world placement and foot IK add to the path;
- pmpjpe_mm: per-frame Procrustes error of the same run, for reference;
- torso_lean_by_pitch_deg: torso_lean_error_deg over the clips in each band of true camera
  pitch (`PITCH_BANDS`), because a high camera is where real footage leaned most (issue #18).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Callable

import numpy as np
import torch

from . import camera as C
from . import kinematics as K
from . import skeleton as S
from .keypoint_definition import TorsoOffsets, move_torso_points
from .keypoints import Keypoints2D
from .library import MODEL_FPS, MotionLibrary
from .sampler import Batch, Sampler, SamplerConfig

_FEET = list(S.FEET)
# Camera pitch bands (degrees, + looks down) that the lean is also reported over: looking up,
# the range MotioNet's default training cameras cover, and higher mounts.
PITCH_BANDS = ((-90.0, 0.0), (0.0, 30.0), (30.0, 90.0))
IMAGE_SIZE = (1920, 1080)  # the evaluation camera's frame; focal = its diagonal (the default)
SUNK_LIMIT_M = 0.02  # an ankle this far below its standing height counts as sunk (the labels' contact height)


@dataclass(frozen=True)
class WorldMetrics:
    clips: int
    frames: int
    torso_lean_error_deg: float
    lean_from_vertical_error_deg: float
    gravity_mpjpe_mm: float
    pmpjpe_mm: float
    up_error_deg: float  # mean over clips
    up_error_median_deg: float
    pitch_error_median_deg: float  # of the gravity estimate; NaN without one
    roll_error_median_deg: float
    contact_f1_right: float
    contact_f1_left: float
    contact_precision: float  # both feet; NaN when the output claims no contact
    contact_recall: float  # both feet; NaN when the labels have none
    floor_error_mm: float
    sunk_share: float
    sunk_mm: float
    sunk_share_truth: float
    sunk_truth_mm: float
    foot_slide_mm: float
    foot_slide_truth_mm: float
    root_error_mm: float
    root_accel_error_mm: float
    up_from: dict  # how often each kind of evidence set world up: {"plane": n, "gravity": n, ...}
    # torso_lean_error_deg over the clips whose true camera pitch lies in each band (PITCH_BANDS;
    # NaN for an empty band): a camera looking down steeply is where real footage leaned most.
    torso_lean_by_pitch_deg: dict

    def to_dict(self) -> dict:
        return asdict(self)


def _best_yaw(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The rotation `(3, 3)` about +Y that best maps points `p (N, 3)` onto `t (N, 3)` (least
    squares, closed form). Rotation about Y by a: x' = cos a x + sin a z, z' = -sin a x + cos a z."""
    a = np.sum(p[:, 0] * t[:, 0] + p[:, 2] * t[:, 2])
    b = np.sum(p[:, 2] * t[:, 0] - p[:, 0] * t[:, 2])
    ang = np.arctan2(b, a)
    c, s = np.cos(ang), np.sin(ang)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def yaw_scale_align(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Best single rotation about +Y and scale (least squares) of `pred (N, J, 3)` onto
    `target (N, J, 3)`, both already root-relative; returns the aligned `pred`."""
    p, t = pred.reshape(-1, 3), target.reshape(-1, 3)
    rp = p @ _best_yaw(p, t).T
    scale = np.sum(rp * t) / max(np.sum(rp * rp), 1e-12)
    return (scale * rp).reshape(pred.shape)


def yaw_translation_align(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Best single rotation about +Y and translation (least squares, no scale) of the
    trajectory `pred (T, 3)` onto `target (T, 3)`; returns the aligned `pred`."""
    p, t = np.asarray(pred, dtype=np.float64), np.asarray(target, dtype=np.float64)
    pc, tc = p - p.mean(axis=0), t - t.mean(axis=0)
    return pc @ _best_yaw(pc, tc).T + t.mean(axis=0)


def contact_slides(ankles: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Ankle displacements `(M,)` (units of `ankles (T, 2, 3)`) between consecutive frames in
    which `contact (T, 2)` holds for that foot in both, pooled over both feet."""
    step = np.linalg.norm(np.diff(ankles, axis=0), axis=-1)  # (T-1, 2)
    return step[contact[1:] & contact[:-1]]


def torso_lean_errors(pred: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame torso errors `(N,)` degrees of `pred (N, 17, 3)` against `true (N, 17, 3)`, both
    +Y up and already turned to a common heading: the angle between the two torso directions,
    and the difference of their angles from vertical (see the module docstring)."""
    p, t = S.torso_directions(pred), S.torso_directions(true)
    between = np.degrees(np.arccos(np.clip(np.sum(p * t, axis=-1), -1.0, 1.0)))
    from_vertical = np.abs(np.degrees(np.arccos(np.clip(p[:, 1], -1.0, 1.0)))
                           - np.degrees(np.arccos(np.clip(t[:, 1], -1.0, 1.0))))
    return between, from_vertical


def f1(pred: np.ndarray, truth: np.ndarray) -> float:
    """F1 score of boolean arrays; NaN when neither has a positive."""
    tp = float(np.sum(pred & truth))
    denom = float(np.sum(pred) + np.sum(truth))
    return float("nan") if denom == 0 else 2.0 * tp / denom


def _share(part: np.ndarray, whole: np.ndarray) -> float:
    """`part.sum() / whole.sum()` of boolean arrays; NaN when `whole` has no positive."""
    n = float(np.sum(whole))
    return float("nan") if n == 0 else float(np.sum(part)) / n


def _true_world(batch: Batch) -> tuple[np.ndarray, float]:
    """The clip's true joints `(T, 17, 3)` in a gravity-aligned frame (metres, +Y up, Y = 0 on
    the floor estimated from the contact ankles) and the camera centre's height above that
    floor (metres)."""
    from .postprocess.foot_ik import rotations_between

    mm = float(batch.metres_per_unit[0])
    cam = (batch.positions[0].numpy() + batch.true_root()[0, :, None].numpy()).astype(np.float64) * mm
    up = batch.up[0].numpy().astype(np.float64)
    rot = rotations_between(up[None], np.array([[0.0, 1.0, 0.0]]))[0].as_matrix()
    world = cam @ rot.T
    bones = batch.bones[0].numpy().astype(np.float64) * mm
    contact = batch.contacts[0].numpy() > 0.5
    ankle_y = world[:, _FEET, 1]
    level = np.median(ankle_y[contact]) if contact.any() else np.percentile(ankle_y.min(axis=1), 10)
    shift = level - S.ANKLE_HEIGHT_FRACTION * S.stature(bones)
    world[..., 1] -= shift
    return world, float(-shift)  # the camera centre, at the camera frame's origin, moved by the shift


def with_torso_offsets(batch: Batch, offsets: TorsoOffsets) -> Batch:
    """`batch` with its 2D torso keypoints where a detector with `offsets` would put them
    (`keypoint_definition.move_torso_points`, applied to the true camera-frame joints and
    projected by the same camera). Only the 2D changes: the targets stay the mocap's joints,
    and any detector noise already in `batch.uv` is kept on top of the move."""
    scale = batch.focal_scale if batch.focal_scale is not None else torch.ones(batch.uv.shape[0])
    cam = (batch.positions + batch.true_root()[:, :, None]).numpy().astype(np.float64)
    moved = move_torso_points(cam, offsets)
    fs = scale.numpy().astype(np.float64)[:, None, None, None]
    shift = (moved[..., :2] / -moved[..., 2:3] - cam[..., :2] / -cam[..., 2:3]) * fs
    seen = (batch.confidence > 0).numpy()[..., None]
    uv = batch.uv.numpy().astype(np.float64) + np.where(seen, shift, 0.0)
    return replace(batch, uv=torch.tensor(uv, dtype=batch.uv.dtype))


def _keypoints(batch: Batch, lens_k1: float = 0.0) -> tuple[Keypoints2D, float]:
    """The batch's 2D as a detector would hand it over: pixels of IMAGE_SIZE at MODEL_FPS,
    seen through a lens with radial distortion `lens_k1` (`lens_distortion.distort`; 0: none)."""
    focal = C.default_focal_px(IMAGE_SIZE)
    uv = batch.uv[0].numpy().astype(np.float64)
    conf = batch.confidence[0].numpy().astype(np.float64)
    px = C.normalised_to_pixels(uv, IMAGE_SIZE, focal)
    if lens_k1:
        from .lens_distortion import distort

        px = distort(px, IMAGE_SIZE, lens_k1)
    pts = np.concatenate([np.where((conf > 0)[..., None], px, 0.0), conf[..., None]], axis=-1)
    return Keypoints2D(points=pts, fps=MODEL_FPS, image_size=IMAGE_SIZE, source="evaluation"), focal


def _scene_edges(batch: Batch, camera_height_m: float, true_focal_px: float, seed: int, verticals: int = 12,
                 clutter: int = 20):
    """Eight frames of one random scene's edges (`synthetic_scene.fixed_camera_frames`:
    `verticals` posts, 12 wall edges, `clutter` edges at random angles) seen by the batch's true
    camera: its pitch and roll, its height above the true floor, `true_focal_px`, and walls at a
    random azimuth to the view (a wall square to the view is the special case, not the rule)."""
    from .synthetic_scene import SceneCamera, fixed_camera_frames

    rng = np.random.default_rng(seed)
    pitch, roll = (float(a) for a in C.pitch_roll_deg(batch.up[0].numpy().astype(np.float64)))
    cam = SceneCamera(pitch, roll, float(rng.uniform(0.0, 360.0)), height_m=max(camera_height_m, 0.05),
                      focal_px=true_focal_px, image_size=IMAGE_SIZE)
    return fixed_camera_frames(cam, rng, verticals=verticals, clutter=clutter)


def clip_world_metrics(batch: Batch, predictor, foot_ik: bool = True, oracle_gravity: bool = False,
                       motion_contacts: bool = True, keep_planted: bool = True, view_contacts: bool = False,
                       ik_options: dict | None = None, given_tilt: bool = False, scene: str = "",
                       scene_seed: int = 0, torso_offsets: TorsoOffsets | None = None,
                       floor_levels: bool = False) -> dict:
    """One clip's raw world-frame errors (see the module docstring). oracle_gravity: align with
    the true world up instead of the estimate (an upper bound that isolates the pose's share).
    given_tilt: hand the predictor the true camera pitch and roll (`--camera-pitch`,
    `--camera-roll`: what a user who knows the camera's tilt gets; the network is then chosen
    by the true pitch too).
    scene: "" none; "edges": the straight edges of a random man-made scene seen by the clip's
    true camera (`synthetic_scene.scene_segments`: 12 posts, 12 wall edges, 20 clutter edges a
    frame, 8 frames of one fixed scene, 0.5 px of noise), handed to the predictor as
    `motionet video` hands it a video's (`detectors.scene_lines`), read with the assumed focal
    length; "edges+focal": the same, and the true focal length given (`--focal`), so that the
    edges set the pitch too; "edges+known": the assumed focal length taken as known (a focal
    length a video file recorded, off the true one by the sampler's focal error, e.g. a
    stabilisation crop), so the edges set the pitch with it; "edges+scenefocal": the focal length from the scene's horizontal
    edges where they give one (`--focal-from-scene`, `model.scene_focal`); any of them with
    "@V:C": V posts and C clutter edges instead (a sparser or busier scene), and any of them
    with "~K1": the camera's lens bends both the person and the scene with radial distortion K1
    (`lens_distortion.distort`; the scene's edges as a detector's chains of pieces,
    `synthetic_scene.bent_pieces`). Seeded by
    `scene_seed`. `scene_focal_error` is the focal length the scene's edges gave over the true
    one, minus 1 (NaN where they gave none).
    Also the ankles' heights above the floor, `feet_y` (output, scaled to the true stature) and
    `true_feet_y`, `(T, 2)` metres (right, left), for tests of what the feet do."""
    from .postprocess import world as W
    from .postprocess.feet import plant_feet

    true_world, camera_height = _true_world(batch)
    mm = float(batch.metres_per_unit[0])
    true_bones = batch.bones[0].numpy().astype(np.float64) * mm
    scene, _, lens = scene.partition("~")
    lens_k1 = float(lens) if lens else 0.0
    if torso_offsets is not None and not torso_offsets.is_zero:
        batch = with_torso_offsets(batch, torso_offsets)
    kp, focal = _keypoints(batch, lens_k1)
    from .camera_tilt import CameraTilt

    tilt = CameraTilt(*(float(a) for a in C.pitch_roll_deg(batch.up[0].numpy().astype(np.float64)))) if given_tilt else None
    edges = None
    if scene:
        # The sampler's keypoints are the true camera's scaled by focal_scale: a pixel is
        # f_assumed u_assumed = f_assumed focal_scale u_true, so the true focal is their product.
        scale = float(batch.focal_scale[0]) if batch.focal_scale is not None else 1.0
        true_focal = focal * scale
        kind, _, counts = scene.partition("@")
        verticals, clutter = (int(x) for x in counts.split(":")) if counts else (12, 20)
        edges = _scene_edges(batch, camera_height, true_focal, scene_seed, verticals, clutter)
        if lens_k1:
            from .synthetic_scene import bent_pieces

            edges = bent_pieces(edges, lens_k1)
        if kind == "edges+focal":
            focal = true_focal
    motion = predictor.predict(kp, focal_px=focal, height_m=S.stature(true_bones), camera_tilt=tilt,
                               scene_lines=edges, pitch_from_lines=scene.startswith(("edges+focal", "edges+known")),
                               focal_from_scene=scene.startswith("edges+scenefocal"))
    gravity = getattr(predictor, "last_gravity", None)
    found_focal = getattr(predictor, "last_scene_focal", None)
    # The focal length the scene's horizontal edges gave, over the true one, minus 1 (NaN: none).
    focal_error = (found_focal.focal_px / true_focal - 1.0) if scene and found_focal is not None and found_focal.found \
        else float("nan")
    if oracle_gravity:
        from .gravity import GravityEstimate

        gravity = GravityEstimate.from_up(batch.up[0].numpy().astype(np.float64))
    motion, align = W.to_world(motion, gravity=gravity)
    feet = plant_feet(motion, motion_contacts=motion_contacts, pin=foot_ik, view_axis=align.view_axis(),
                      camera_centre=align.translation if keep_planted else None,
                      view_contacts=view_contacts, ik_options=ik_options, hold_levels=floor_levels)
    motion = feet.motion
    other_levels = len(feet.floor_levels.levels) if feet.floor_levels is not None else 0
    pred = motion.positions()
    true_up = batch.up[0].numpy().astype(np.float64)

    pred_rel = pred - pred[:, :1]
    true_rel = true_world - true_world[:, :1]
    aligned = yaw_scale_align(pred_rel, true_rel)
    g_err = np.linalg.norm(aligned - true_rel, axis=-1).mean(axis=1) * 1000.0

    lean, from_vertical = torso_lean_errors(aligned, true_rel)
    from .evaluate import procrustes_align

    p_err = np.linalg.norm(procrustes_align(pred_rel, true_rel) - true_rel, axis=-1).mean(axis=1) * 1000.0
    up_used = align.ground_normal
    up_err = float(np.degrees(np.arccos(np.clip(up_used @ true_up, -1.0, 1.0))))
    tp, tr = C.pitch_roll_deg(true_up)
    if gravity is not None:
        pitch_err, roll_err = abs(gravity.pitch_deg - float(tp)), abs(gravity.roll_deg - float(tr))
    else:
        pitch_err = roll_err = float("nan")
    truth = batch.contacts[0].numpy() > 0.5
    said = np.asarray(motion.contacts) > 0.5
    # Heights above the floor, the prediction scaled to the true stature (it is already, up to
    # the height rescale) and compared where the mocap foot is down.
    ratio = S.stature(true_bones) / S.stature(motion.bones)
    floor_err = np.abs(pred[:, _FEET, 1] * ratio - true_world[:, _FEET, 1])[truth] * 1000.0
    standing_y = W.standing_ankle_height(true_bones)  # both ankles' standing height, true stature
    sunk = np.maximum(standing_y - pred[:, _FEET, 1] * ratio, 0.0)  # (T, 2) metres below the output's floor
    sunk_truth = np.maximum(standing_y - true_world[:, _FEET, 1], 0.0)
    slide = contact_slides(pred[:, _FEET] * ratio, truth) * 1000.0
    slide_truth = contact_slides(true_world[:, _FEET], truth) * 1000.0
    root_pred, root_true = pred[:, 0] * ratio, true_world[:, 0]
    root_err = np.linalg.norm(yaw_translation_align(root_pred, root_true) - root_true, axis=-1) * 1000.0
    accel = lambda x: np.diff(x, n=2, axis=0)  # noqa: E731
    root_accel = np.linalg.norm(accel(root_pred) - accel(root_true), axis=-1) * 1000.0
    return {
        "gravity_mpjpe": g_err, "lean": lean, "lean_from_vertical": from_vertical, "pmpjpe": p_err,
        "up": up_err, "pitch": pitch_err, "roll": roll_err, "said": said, "truth": truth,
        "floor": floor_err, "sunk": sunk.ravel(), "sunk_truth": sunk_truth.ravel(), "slide": slide, "slide_truth": slide_truth, "root": root_err,
        "root_accel": root_accel, "method": align.ground_method, "camera_pitch": float(tp),
        "feet_y": pred[:, _FEET, 1] * ratio, "true_feet_y": true_world[:, _FEET, 1],
        "network": getattr(predictor, "last_network", ""),
        "from_lines": tuple(getattr(gravity, "from_lines", ())) if gravity is not None else (),
        "scene_focal_error": focal_error,
        "other_floor_levels": other_levels,
    }


def combine(parts: list[dict]) -> WorldMetrics:
    cat = lambda k: np.concatenate([p[k] for p in parts])  # noqa: E731
    said, truth = cat("said"), cat("truth")
    methods: dict[str, int] = {}
    for p in parts:
        methods[p["method"]] = methods.get(p["method"], 0) + 1
    floor = cat("floor")
    return WorldMetrics(
        clips=len(parts), frames=int(sum(len(p["lean"]) for p in parts)),
        torso_lean_error_deg=float(cat("lean").mean()),
        lean_from_vertical_error_deg=float(cat("lean_from_vertical").mean()),
        gravity_mpjpe_mm=float(cat("gravity_mpjpe").mean()),
        pmpjpe_mm=float(cat("pmpjpe").mean()),
        up_error_deg=float(np.mean([p["up"] for p in parts])),
        up_error_median_deg=float(np.median([p["up"] for p in parts])),
        pitch_error_median_deg=float(np.median([p["pitch"] for p in parts])),
        roll_error_median_deg=float(np.median([p["roll"] for p in parts])),
        contact_f1_right=f1(said[:, 0], truth[:, 0]),
        contact_f1_left=f1(said[:, 1], truth[:, 1]),
        contact_precision=_share(said & truth, said),
        contact_recall=_share(said & truth, truth),
        floor_error_mm=float(floor.mean()) if floor.size else float("nan"),
        sunk_share=float(np.mean(cat("sunk") > SUNK_LIMIT_M)), sunk_mm=1000.0 * float(cat("sunk").mean()),
        sunk_share_truth=float(np.mean(cat("sunk_truth") > SUNK_LIMIT_M)),
        sunk_truth_mm=1000.0 * float(cat("sunk_truth").mean()),
        foot_slide_mm=_mean(cat("slide")),
        foot_slide_truth_mm=_mean(cat("slide_truth")),
        root_error_mm=_mean(cat("root")),
        root_accel_error_mm=_mean(cat("root_accel")),
        up_from=methods,
        torso_lean_by_pitch_deg=_lean_by_pitch(parts),
    )


def _mean(values: np.ndarray) -> float:
    """Mean of `values`; NaN when empty."""
    return float(values.mean()) if values.size else float("nan")


def _lean_by_pitch(parts: list[dict]) -> dict:
    """{"lo..hi": frame-weighted torso_lean_error_deg of the clips with lo <= pitch < hi}."""
    out = {}
    for lo, hi in PITCH_BANDS:
        inside = [p["lean"] for p in parts if lo <= p["camera_pitch"] < hi]
        out[f"{lo:g}..{hi:g}"] = float(np.concatenate(inside).mean()) if inside else float("nan")
    return out


def clip_summary(name: str, part: dict) -> dict:
    """One clip's headline numbers from `clip_world_metrics`'s output: frames, mean torso lean
    (both definitions) and gravity-aligned MPJPE, world up / pitch / roll error (deg), the true
    camera pitch (deg, + looks down), floor error (mm; NaN when the mocap foot is never down),
    contact F1 per foot (NaN when neither side has a contact), and which network lifted it
    (`model.view_experts`; "" for a predictor that does not say), and the camera angles the
    scene's edges set or bounded (`from_lines`), and how many stretches stood at another floor
    level (`postprocess.floor_levels`)."""
    mean = lambda x: float(np.mean(x)) if np.size(x) else float("nan")  # noqa: E731
    return {"clip": name, "frames": int(len(part["lean"])), "lean_deg": mean(part["lean"]),
            "lean_from_vertical_deg": mean(part["lean_from_vertical"]),
            "camera_pitch_deg": float(part["camera_pitch"]),
            "gravity_mpjpe_mm": mean(part["gravity_mpjpe"]), "up_error_deg": float(part["up"]),
            "pitch_error_deg": float(part["pitch"]), "roll_error_deg": float(part["roll"]),
            "floor_error_mm": mean(part["floor"]), "sunk_mm": 1000.0 * mean(part["sunk"]),
            "foot_slide_mm": mean(part["slide"]),
            "root_error_mm": mean(part["root"]), "up_from": part["method"],
            "contact_f1_right": f1(part["said"][:, 0], part["truth"][:, 0]),
            "contact_f1_left": f1(part["said"][:, 1], part["truth"][:, 1]),
            "network": part.get("network", ""), "from_lines": list(part.get("from_lines", ())),
            "scene_focal_error": float(part.get("scene_focal_error", float("nan"))),
            "other_floor_levels": int(part.get("other_floor_levels", 0))}


def evaluate_world(library: MotionLibrary, predictor, clean: bool = True, seed: int = 2020,
                   cameras: C.CameraRanges = C.WIDE_CAMERAS, foot_ik: bool = True,
                   oracle_gravity: bool = False, motion_contacts: bool = True, keep_planted: bool = True,
                   view_contacts: bool = False, ik_options: dict | None = None,
                   progress: Callable[[int, int], None] | None = None,
                   per_clip: list[dict] | None = None, given_tilt: bool = False,
                   scene: str = "", torso_offsets: TorsoOffsets | None = None,
                   floor_levels: bool = False, jitter=None) -> WorldMetrics:
    """World-frame metrics of `predictor` over every clip of `library`, each seen by one seeded
    camera of `cameras` (the same cameras for every predictor and run). per_clip: a list that
    receives each clip's `clip_summary`, to see which clips carry the error. ik_options: keyword
    arguments for `postprocess.foot_ik.foot_ik`. given_tilt, scene: see `clip_world_metrics`
    (each clip's scene seeded by its index). torso_offsets: the 2D torso keypoints moved as a
    detector with that habit would place them (`with_torso_offsets`); the cameras stay the same.
    floor_levels: hold the feet at another level where they stand there steadily
    (`postprocess.floor_levels`, `motionet video --floor-levels`). jitter: a
    `detector_jitter.DetectorJitter` added to the noisy 2D (`clean=False`) on top of the
    paper's noise, a real detector's frame-to-frame shake; the cameras and poses stay those of
    the run without it."""
    cfg = SamplerConfig(own_skeleton_probability=1.0, bone_scale=(1.0, 1.0), mirror_probability=0.0, camera=cameras,
                        jitter=jitter)
    sampler = Sampler(library, cfg, seed=seed)
    parts = []
    for i, clip in enumerate(library.clips):
        parts.append(clip_world_metrics(sampler.sample_clip(clip, clean=clean), predictor, foot_ik, oracle_gravity,
                                        motion_contacts, keep_planted, view_contacts, ik_options, given_tilt,
                                        scene=scene, scene_seed=seed + i, torso_offsets=torso_offsets,
                                        floor_levels=floor_levels))
        if per_clip is not None:
            per_clip.append(clip_summary(clip.name, parts[-1]))
        if progress:
            progress(i + 1, len(library.clips))
    return combine(parts)
