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
  angular speeds (degrees/frame), averaged over the 11 rotated non-root joints.

With `world=True` the report also has the world-frame metrics of `model.world_eval` (torso
lean, gravity-aligned MPJPE, camera pitch/roll, contact F1 and floor error after the whole
`motionet video` path), on the widened cameras.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np
import torch
from scipy.stats import wasserstein_distance

from . import kinematics as K
from . import skeleton as S
from .inference import Predictor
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


def _clip_metrics(batch: Batch, predictor: Predictor) -> dict[str, np.ndarray | float]:
    uv = batch.uv[0].numpy().astype(np.float64)
    conf = batch.confidence[0].numpy().astype(np.float64)
    bones, quats, depth, contacts = predictor.predict_normalised(uv, conf)
    true_bones = batch.bones[0].numpy().astype(np.float64)
    ratio = S.stature(true_bones) / S.stature(bones)
    mm = float(batch.metres_per_unit[0]) * 1000.0
    full = K.expand_rotations(torch.tensor(quats)).numpy()
    pred_rel = K.np_forward_kinematics(bones * ratio, full)
    true_rel = batch.positions[0].numpy().astype(np.float64)
    err = np.linalg.norm(pred_rel - true_rel, axis=-1).mean(axis=1) * mm  # (T,)
    perr = np.linalg.norm(procrustes_align(pred_rel, true_rel) - true_rel, axis=-1).mean(axis=1) * mm
    bone_err = np.abs(S.per_joint_lengths(bones * ratio)[1:] - S.per_joint_lengths(true_bones)[1:]).mean() * mm
    # Absolute camera-frame ankles: predicted root from the observed 2D root and predicted depth.
    uv_root = batch.root[0, :, :2].numpy() / batch.depth[0, :, None].numpy()
    root = np.concatenate([uv_root * depth[:, None], -depth[:, None]], axis=-1)
    pred_feet = (K.np_forward_kinematics(bones, full, root)[:, _FEET]) * ratio * mm
    true_feet = (true_rel[:, _FEET] + batch.root[0, :, None].numpy()) * mm
    truth = batch.contacts[0].numpy() > 0.5
    stance = truth[1:] & truth[:-1]
    skate = np.linalg.norm(np.diff(pred_feet, axis=0), axis=-1)[stance]
    true_skate = np.linalg.norm(np.diff(true_feet, axis=0), axis=-1)[stance]
    rot_idx = [i for i, j in enumerate(S.ROTATED_JOINTS) if j != 0]
    pred_speed = angular_speed_deg(quats[:, rot_idx])
    true_speed = angular_speed_deg(batch.quats[0].numpy().astype(np.float64)[:, rot_idx])
    return {
        "mpjpe": err, "pmpjpe": perr, "bone": bone_err,
        "contact": ((contacts > 0.5) == truth).mean(axis=1), "said": contacts > 0.5, "truth": truth,
        "skate": skate, "true_skate": true_skate, "pred_speed": pred_speed, "true_speed": true_speed,
    }


def _combine(parts: list[dict]) -> Metrics:
    cat = lambda k: np.concatenate([p[k] for p in parts])  # noqa: E731
    frames = np.array([len(p["mpjpe"]) for p in parts], dtype=np.float64)
    pred_speed, true_speed = cat("pred_speed"), cat("true_speed")
    w1 = np.mean([wasserstein_distance(pred_speed[:, j], true_speed[:, j]) for j in range(pred_speed.shape[1])])
    skate, true_skate = cat("skate"), cat("true_skate")
    said, truth = cat("said"), cat("truth")
    return Metrics(
        mpjpe_mm=float(cat("mpjpe").mean()),
        pmpjpe_mm=float(cat("pmpjpe").mean()),
        bone_error_mm=float(np.average([p["bone"] for p in parts], weights=frames)),
        contact_accuracy=float(cat("contact").mean()),
        contact_f1_right=f1(said[:, 0], truth[:, 0]),
        contact_f1_left=f1(said[:, 1], truth[:, 1]),
        foot_skating_mm=float(skate.mean()) if skate.size else float("nan"),
        true_foot_skating_mm=float(true_skate.mean()) if true_skate.size else float("nan"),
        rotation_velocity_w1_deg=float(w1),
    )


def evaluate(library: MotionLibrary, predictor: Predictor, seed: int = 2020,
             progress: Callable[[int, int], None] | None = None, world: bool = False) -> EvaluationReport:
    """Evaluate `predictor` on every clip of `library`, clean and with simulated detector noise.
    The cameras (and the noise) are fixed by `seed`, so runs are comparable. world: also the
    world-frame metrics (`model.world_eval`, about as long again)."""
    cfg = SamplerConfig(own_skeleton_probability=1.0, bone_scale=(1.0, 1.0), mirror_probability=0.0)
    results = {}
    scores: dict[bool, list[float]] = {}
    total = (4 if world else 2) * len(library.clips)
    done = 0
    for clean in (True, False):
        sampler = Sampler(library, cfg, seed=seed)  # same cameras for clean and noisy
        parts = []
        for clip in library.clips:
            parts.append(_clip_metrics(sampler.sample_clip(clip, clean=clean), predictor))
            done += 1
            if progress:
                progress(done, total)
        results[clean] = _combine(parts)
        scores[clean] = [float(p["pmpjpe"].mean()) for p in parts]
    per_clip = tuple(ClipScore(c.name, c.num_frames, a, b)
                     for c, a, b in zip(library.clips, scores[True], scores[False]))
    worlds: dict[bool, WorldMetrics] = {}
    if world:
        for clean in (True, False):
            offset = done
            worlds[clean] = evaluate_world(library, predictor, clean=clean, seed=seed,
                                           progress=(lambda d, _t: progress(offset + d, total)) if progress else None)
            done += len(library.clips)
    return EvaluationReport(
        clips=len(library.clips), frames=library.num_frames, weights=predictor.source,
        refined=predictor.refine is not None,
        clean=results[True], noisy=results[False], per_clip=per_clip,
        skipped=tuple((str(s.path), s.reason) for s in library.skipped),
        world_clean=worlds.get(True), world_noisy=worlds.get(False),
    )

