"""Held-out evaluation: project mocap clips with fixed seeded cameras, run the network and
report errors in millimetres, with clean 2D and with simulated detector noise.

Metrics (frame-weighted over clips):
- mpjpe_mm: root-aligned mean joint error, predicted skeleton rescaled to the true stature;
- pmpjpe_mm: the same after per-frame Procrustes alignment (rotation, scale, translation);
- bone_error_mm: mean absolute bone-length error after that rescale;
- contact_accuracy: predicted foot contact (p > 0.5) against the mocap labels;
- contact_f1_right / contact_f1_left: F1 of the same (accuracy flatters a head that predicts
  the majority class; F1 does not);
- foot_skating_mm: predicted ankle motion per frame (camera frame, at 30 fps) while the mocap
  foot is in contact; `true_foot_skating_mm` is the same for the mocap itself;
- rotation_velocity_w1_deg: 1-D Wasserstein distance between predicted and mocap per-joint
  angular speeds (degrees/frame), averaged over the 11 rotated non-root joints;
- acceleration_error_mm: mean distance between predicted and mocap joint accelerations
  (second differences of the root-relative joints after the stature rescale, mm/frame^2 at
  30 fps; Kanazawa et al. 2019): jitter that a per-frame error does not show.

With `world=True` the report also has the world-frame metrics of `model.world_eval` (torso
lean, gravity-aligned MPJPE, camera pitch/roll, contact F1, floor error, foot skating and the
root's path and acceleration errors after the whole `motionet video` path), on the widened
cameras.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Callable, Protocol

import numpy as np
import torch
from scipy.stats import wasserstein_distance

from . import kinematics as K
from . import skeleton as S
from .detector_jitter import DetectorJitter
from .inference import Predictor
from .keypoint_smoothing import smooth_if_shaky
from .view_experts import HIGH_VIEW_NETWORK
from .library import MotionLibrary
from .sampler import Batch, Sampler, SamplerConfig
from .world_eval import WorldMetrics, evaluate_world, f1

_FEET = list(S.FEET)


@dataclass(frozen=True)
class Metrics:
    mpjpe_mm: float
    pmpjpe_mm: float
    bone_error_mm: float
    contact_accuracy: float
    contact_f1_right: float
    contact_f1_left: float
    foot_skating_mm: float
    true_foot_skating_mm: float
    rotation_velocity_w1_deg: float
    acceleration_error_mm: float


@dataclass(frozen=True)
class ClipScore:
    """One clip's frame-mean P-MPJPE in mm, with clean 2D and with detector noise."""

    name: str
    frames: int
    pmpjpe_clean_mm: float
    pmpjpe_noisy_mm: float


@dataclass(frozen=True)
class EvaluationReport:
    clips: int
    frames: int
    weights: str
    refined: bool  # the predictor fitted its output to the 2D (model.refine)
    clean: Metrics
    noisy: Metrics
    world_clean: WorldMetrics | None = None
    world_noisy: WorldMetrics | None = None
    per_clip: tuple[ClipScore, ...] = ()
    skipped: tuple[tuple[str, str], ...] = ()  # (file, reason) left out of the library
    # Short clips, long clips, non-upright and upright frames apart (`subsets`), so that a
    # regression on squats or lying down is not averaged away by the long dances.
    subsets_clean: dict[str, "SubsetMetrics"] = field(default_factory=dict)
    subsets_noisy: dict[str, "SubsetMetrics"] = field(default_factory=dict)
    # The high-view network (`model.view_experts`) beside `weights`, if any, and how many clips
    # it ran, {"clean": n, "noisy": n}: the cameras here are the default training ones, so few.
    high_view_weights: str = ""
    high_view_clips: dict[str, int] = field(default_factory=dict)
    # The real detector's jitter added to the noisy 2D ("" none; `DetectorJitter.source`), and
    # the frames the predictor smoothed its inputs over (`Predictor.keypoint_window`, 0 off)
    # where they shook more than `smooth_above` (a fraction of body height a frame).
    noisy_jitter: str = ""
    keypoint_window: int = 0
    smooth_above: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def procrustes_align(pred: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Similarity-align `pred (N, J, 3)` to `target (N, J, 3)` frame by frame (Umeyama)."""
    mu_p = pred.mean(axis=1, keepdims=True)
    mu_t = target.mean(axis=1, keepdims=True)
    p, t = pred - mu_p, target - mu_t
    cov = np.einsum("nji,njk->nik", t, p)
    u, s, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt))
    u[:, :, -1] *= d[:, None]
    s[:, -1] *= d
    rot = u @ vt
    scale = s.sum(axis=1) / np.maximum((p**2).sum(axis=(1, 2)), 1e-12)
    return scale[:, None, None] * np.einsum("nik,njk->nji", rot, p) + mu_t


def angular_speed_deg(quats: np.ndarray) -> np.ndarray:
    """Per-frame rotation angle between consecutive quaternions `(T, J, 4)` -> `(T-1, J)` degrees."""
    dots = np.abs(np.sum(quats[1:] * quats[:-1], axis=-1)).clip(0.0, 1.0)
    return np.degrees(2.0 * np.arccos(dots))


@dataclass(frozen=True)
class ClipPrediction:
    """What a predictor says about one clip, in skeleton units (mean bone length 1) before the
    rescale to the true stature. A position-only predictor leaves the rotation, depth and
    contact fields None, and the metrics that need them come out NaN."""

    positions: np.ndarray  # (T, 17, 3) root-relative joints, camera frame
    bones: np.ndarray  # (10,) skeleton the positions are built on (or measured from)
    quats: np.ndarray | None = None  # (T, 12, 4)
    depth: np.ndarray | None = None  # (T,) root depth
    contacts: np.ndarray | None = None  # (T, 2) contact probabilities


class PositionPredictor(Protocol):
    """A predictor of joint positions only (e.g. the position-lifter baseline in bench/), scored
    by the same code as MotioNet: `predict_positions(uv (T, 17, 2), confidence (T, 17))` gives
    root-relative joints `(T, 17, 3)` in skeleton units."""

    source: str

    def predict_positions(self, uv: np.ndarray, confidence: np.ndarray) -> np.ndarray: ...


def predict_clip(batch: Batch, predictor: "Predictor | PositionPredictor") -> ClipPrediction:
    """Run `predictor` on a one-clip batch's 2D."""
    uv = batch.uv[0].numpy().astype(np.float64)
    conf = batch.confidence[0].numpy().astype(np.float64)
    if isinstance(predictor, Predictor):
        # As `Predictor.predict` reads its inputs.
        uv, _, _ = smooth_if_shaky(uv, conf, predictor.keypoint_window, predictor.smooth_above)
        bones, quats, depth, contacts = predictor.predict_normalised(uv, conf)
        full = K.expand_rotations(torch.tensor(quats)).numpy()
        return ClipPrediction(K.np_forward_kinematics(bones, full), bones, quats, depth, contacts)
    positions = np.asarray(predictor.predict_positions(uv, conf), dtype=np.float64)
    return ClipPrediction(positions - positions[:, :1], S.bone_lengths_from_positions(positions))


def non_upright_frames(batch: Batch) -> np.ndarray:
    """`(T,)` True where the mocap pose is not standing upright: the trunk (root to thorax) more
    than 45 degrees from world up (lying, crawling, bending over), or the root lower than 60 %
    of the leg length above the lower ankle (squatting, crouching, kneeling). Computed from the
    ground truth in the camera frame and the world up of that camera (`Batch.up`)."""
    positions = batch.positions[0].numpy().astype(np.float64)
    up = batch.up[0].numpy().astype(np.float64)
    trunk = positions[:, S.JOINT_INDEX["thorax"]] - positions[:, 0]
    cos_lean = trunk @ up / np.maximum(np.linalg.norm(trunk, axis=-1), 1e-9)
    lengths = S.per_joint_lengths(batch.bones[0].numpy().astype(np.float64))
    leg = lengths[S.JOINT_INDEX["right_knee"]] + lengths[S.JOINT_INDEX["right_ankle"]]
    root_height = -(positions[:, list(S.FEET)] @ up).min(axis=1)  # root is the origin
    return (cos_lean < np.cos(np.radians(45.0))) | (root_height < 0.6 * leg)


def _clip_metrics(batch: Batch, predictor: "Predictor | PositionPredictor") -> dict[str, np.ndarray | float]:
    pred = predict_clip(batch, predictor)
    true_bones = batch.bones[0].numpy().astype(np.float64)
    ratio = S.stature(true_bones) / S.stature(pred.bones)
    mm = float(batch.metres_per_unit[0]) * 1000.0
    pred_rel = pred.positions * ratio
    true_rel = batch.positions[0].numpy().astype(np.float64)
    T = true_rel.shape[0]
    err = np.linalg.norm(pred_rel - true_rel, axis=-1).mean(axis=1) * mm  # (T,)
    perr = np.linalg.norm(procrustes_align(pred_rel, true_rel) - true_rel, axis=-1).mean(axis=1) * mm
    bone_err = np.abs(S.per_joint_lengths(pred.bones * ratio)[1:] - S.per_joint_lengths(true_bones)[1:]).mean() * mm
    truth = batch.contacts[0].numpy() > 0.5
    stance = truth[1:] & truth[:-1]
    rot_idx = [i for i, j in enumerate(S.ROTATED_JOINTS) if j != 0]
    true_speed = angular_speed_deg(batch.quats[0].numpy().astype(np.float64)[:, rot_idx])
    accel = np.linalg.norm(np.diff(pred_rel, n=2, axis=0) - np.diff(true_rel, n=2, axis=0), axis=-1).mean(axis=1) * mm
    out = {"mpjpe": err, "pmpjpe": perr, "bone": bone_err, "truth": truth, "true_speed": true_speed, "accel": accel,
           "non_upright": non_upright_frames(batch) if batch.up is not None else np.zeros(T, dtype=bool)}
    # Absolute camera-frame ankles: predicted root from the observed 2D root and predicted depth.
    true_feet = (true_rel[:, _FEET] + batch.root[0, :, None].numpy()) * mm
    out["true_skate"] = np.linalg.norm(np.diff(true_feet, axis=0), axis=-1)[stance]
    if pred.depth is not None:
        uv_root = batch.root[0, :, :2].numpy() / batch.depth[0, :, None].numpy()
        root = np.concatenate([uv_root * pred.depth[:, None], -pred.depth[:, None]], axis=-1)
        pred_feet = (pred.positions[:, _FEET] + root[:, None]) * ratio * mm
        out["skate"] = np.linalg.norm(np.diff(pred_feet, axis=0), axis=-1)[stance]
    if pred.contacts is not None:
        out["said"] = pred.contacts > 0.5
        out["contact"] = (out["said"] == truth).mean(axis=1)
    if pred.quats is not None:
        out["pred_speed"] = angular_speed_deg(pred.quats[:, rot_idx])
    return out


def _combine(parts: list[dict]) -> Metrics:
    nan = float("nan")
    cat = lambda k: np.concatenate([p[k] for p in parts])  # noqa: E731
    has = lambda k: all(k in p for p in parts)  # noqa: E731
    frames = np.array([len(p["mpjpe"]) for p in parts], dtype=np.float64)
    w1 = nan
    if has("pred_speed"):
        pred_speed, true_speed = cat("pred_speed"), cat("true_speed")
        w1 = float(np.mean([wasserstein_distance(pred_speed[:, j], true_speed[:, j])
                            for j in range(pred_speed.shape[1])]))
    skate = cat("skate") if has("skate") else np.zeros(0)
    true_skate = cat("true_skate")
    accuracy, f1_right, f1_left = nan, nan, nan
    if has("said"):
        said, truth = cat("said"), cat("truth")
        accuracy = float(cat("contact").mean())
        f1_right, f1_left = f1(said[:, 0], truth[:, 0]), f1(said[:, 1], truth[:, 1])
    return Metrics(
        mpjpe_mm=float(cat("mpjpe").mean()),
        pmpjpe_mm=float(cat("pmpjpe").mean()),
        bone_error_mm=float(np.average([p["bone"] for p in parts], weights=frames)),
        contact_accuracy=accuracy,
        contact_f1_right=f1_right,
        contact_f1_left=f1_left,
        foot_skating_mm=float(skate.mean()) if skate.size else nan,
        true_foot_skating_mm=float(true_skate.mean()) if true_skate.size else nan,
        rotation_velocity_w1_deg=w1,
        acceleration_error_mm=float(cat("accel").mean()),
    )


# Each clip whole, on its own skeleton, unmirrored: only the camera and the detector noise are random.
EVALUATION_SAMPLES = SamplerConfig(own_skeleton_probability=1.0, bone_scale=(1.0, 1.0), mirror_probability=0.0)

# Clips this short (frames at the model's 30 fps) are everyday actions (a squat, sitting down,
# a few steps) where E_S sees little of the performer: issue 20 asks for them apart.
SHORT_CLIP_FRAMES = 180


@dataclass(frozen=True)
class SubsetMetrics:
    """Root-aligned and Procrustes-aligned errors (mm) over a subset of the frames (None when
    the subset is empty)."""

    clips: int
    frames: int
    mpjpe_mm: float | None
    pmpjpe_mm: float | None


def _subset(parts: list[dict], frame_masks: list[np.ndarray]) -> SubsetMetrics:
    """Frame-weighted errors over the frames selected by one boolean mask per clip."""
    err = np.concatenate([p["mpjpe"][m] for p, m in zip(parts, frame_masks)])
    perr = np.concatenate([p["pmpjpe"][m] for p, m in zip(parts, frame_masks)])
    return SubsetMetrics(clips=sum(bool(m.any()) for m in frame_masks), frames=int(err.size),
                         mpjpe_mm=float(err.mean()) if err.size else None,
                         pmpjpe_mm=float(perr.mean()) if perr.size else None)


def subsets(parts: list[dict], clip_frames: list[int]) -> dict[str, SubsetMetrics]:
    """The frames of short clips (<= SHORT_CLIP_FRAMES), of the other clips, and the
    non-upright frames (`non_upright_frames`) and upright ones, each scored on its own."""
    short = [np.full(len(p["mpjpe"]), n <= SHORT_CLIP_FRAMES) for p, n in zip(parts, clip_frames)]
    bent = [p["non_upright"] for p in parts]
    return {"short_clips": _subset(parts, short), "long_clips": _subset(parts, [~m for m in short]),
            "non_upright": _subset(parts, bent), "upright": _subset(parts, [~m for m in bent])}


def evaluate(library: MotionLibrary, predictor: "Predictor | PositionPredictor", seed: int = 2020,
             progress: Callable[[int, int], None] | None = None, world: bool = False,
             jitter: DetectorJitter | None = None) -> EvaluationReport:
    """Evaluate `predictor` on every clip of `library`, clean and with simulated detector noise.
    The cameras (and the noise) are fixed by `seed`, so runs are comparable. world: also the
    world-frame metrics (`model.world_eval`, about as long again; MotioNet predictors only).
    jitter: a real detector's frame-to-frame shake added to the noisy 2D (`detector_jitter`;
    the cameras stay the same), for numbers nearer what real footage gives.
    A `PositionPredictor` gets the same position metrics; those it cannot have are NaN."""
    if world and not isinstance(predictor, Predictor):
        raise ValueError("world-frame metrics need a MotioNet Predictor (rotations, depth and contacts)")
    cfg = EVALUATION_SAMPLES
    results = {}
    scores: dict[bool, list[float]] = {}
    groups: dict[bool, dict[str, SubsetMetrics]] = {}
    total = (4 if world else 2) * len(library.clips)
    done = 0
    high_view_clips = {"clean": 0, "noisy": 0}
    for clean in (True, False):
        sampler = Sampler(library, cfg if clean else replace(cfg, jitter=jitter), seed=seed)  # same cameras
        parts = []
        for clip in library.clips:
            parts.append(_clip_metrics(sampler.sample_clip(clip, clean=clean), predictor))
            high_view_clips["clean" if clean else "noisy"] += getattr(predictor, "last_network", "") == HIGH_VIEW_NETWORK
            done += 1
            if progress:
                progress(done, total)
        results[clean] = _combine(parts)
        groups[clean] = subsets(parts, [c.num_frames for c in library.clips])
        scores[clean] = [float(p["pmpjpe"].mean()) for p in parts]
    per_clip = tuple(ClipScore(c.name, c.num_frames, a, b)
                     for c, a, b in zip(library.clips, scores[True], scores[False]))
    worlds: dict[bool, WorldMetrics] = {}
    if world:
        for clean in (True, False):
            offset = done
            worlds[clean] = evaluate_world(library, predictor, clean=clean, seed=seed, jitter=None if clean else jitter,
                                           progress=(lambda d, _t: progress(offset + d, total)) if progress else None)
            done += len(library.clips)
    return EvaluationReport(
        clips=len(library.clips), frames=library.num_frames, weights=predictor.source,
        refined=getattr(predictor, "refine", None) is not None,
        clean=results[True], noisy=results[False], per_clip=per_clip,
        skipped=tuple((str(s.path), s.reason) for s in library.skipped),
        world_clean=worlds.get(True), world_noisy=worlds.get(False),
        subsets_clean=groups[True], subsets_noisy=groups[False],
        high_view_weights=getattr(getattr(predictor, "high_view", None), "source", ""),
        high_view_clips=high_view_clips,
        noisy_jitter=jitter.source if jitter is not None else "",
        keypoint_window=int(getattr(predictor, "keypoint_window", 0)),
        smooth_above=float(getattr(predictor, "smooth_above", 0.0)),
    )

