"""Frame-to-frame jitter of a real 2D detector, measured and simulated (issue #18).

The paper's detector model (`detector_noise`) moves each joint by at most beta (1 - c) = 6 (1 - c)
crop pixels, independently per frame. With the confidences real detectors give (c ~ 0.85) that
is under a pixel of a 256-pixel crop. Real keypoints shake far more than that from frame to
frame: on the two real clips of the shared data the median second difference of a joint is
6-8 per mille of the body's height, 9-14 for the ankles, against 3.6 for the simulated
noisy 2D (`bench/RESULTS.md` section 42). A benchmark with the paper's noise therefore cannot
show what real footage does to the still-foot cues, the contacts and the 2D fit.

This module measures that jitter the same way on real and simulated keypoints
(`second_difference_median`), fits a per-joint white-noise level that reproduces it
(`fit_jitter`, written by `bench/fit_detector_jitter.py` to `detector_jitter.json`), and adds it
to simulated keypoints (`add_jitter`, used by `sampler.Sampler` when `SamplerConfig.jitter` is
set). White noise is the simplest model that matches the measured statistic; real detector
error is also correlated over longer spans, which the second difference does not see.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import skeleton as S
from .atomic import write_text_atomic

DEFAULT_PATH = Path(__file__).with_name("detector_jitter.json")
# `clip_jitter` of the 2D the networks are trained on (the paper's detector model on mocap at
# 30 fps, the training subjects seen by the widened cameras; bench/fit_detector_jitter.py,
# bench/results/detector_jitter.json), and of the two real clips of the shared data: the
# summary's yardstick for a clip's keypoints.
TRAINING_JITTER = 0.00355
REAL_JITTER = (0.00634, 0.00878)  # OpenPose example, BlazePose on the Sports2D demo

# Median length of the second difference x_t - (x_{t-1} + x_{t+1}) / 2 of white 2D Gaussian
# noise with standard deviation 1 per axis: each axis of the difference has variance
# 1 + 1/4 + 1/4 = 1.5, and the length of a 2D Gaussian of deviation s is Rayleigh with median
# s sqrt(2 ln 2). Checked by simulation in tests/test_detector_jitter.py.
MEDIAN_PER_SIGMA = float(np.sqrt(1.5) * np.sqrt(2.0 * np.log(2.0)))


@dataclass(frozen=True, eq=False)
class DetectorJitter:
    """White 2D jitter per joint: sigma `(17,)`, standard deviation per image axis as a
    fraction of the person's height in the image (0.005 = 5 per mille). Compared and hashed by
    value, so a `SamplerConfig` holding one still compares and hashes."""

    sigma: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        sigma = np.asarray(self.sigma, dtype=np.float64)
        if sigma.shape != (S.NUM_JOINTS,) or not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
            raise ValueError(f"DetectorJitter.sigma must be 17 finite numbers >= 0, got {self.sigma}")
        object.__setattr__(self, "sigma", sigma)

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, DetectorJitter) and np.array_equal(self.sigma, other.sigma)
                and self.source == other.source)

    def __hash__(self) -> int:
        return hash((self.sigma.tobytes(), self.source))

    def scaled(self, factor: float) -> "DetectorJitter":
        """The same jitter `factor` times as strong (for a sweep of detector quality)."""
        return DetectorJitter(self.sigma * float(factor), f"{self.source} x {factor:g}")

    def to_dict(self) -> dict:
        return {"joints": list(S.JOINT_NAMES), "sigma": [round(float(v), 6) for v in self.sigma],
                "source": self.source}


def body_height(xy: np.ndarray, confidence: np.ndarray) -> float:
    """The person's height in the image, in the units of `xy (T, 17, 2)`: the median over
    frames of the vertical extent of the joints seen (`confidence (T, 17)` > 0)."""
    ys = np.where(confidence > 0, xy[..., 1], np.nan)
    seen = np.isfinite(ys).sum(axis=1) >= 2
    if not np.any(seen):
        raise ValueError("no frame with two joints seen")
    extent = np.nanmax(ys[seen], axis=1) - np.nanmin(ys[seen], axis=1)
    return float(np.median(extent))


def second_difference_median(xy: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """`(17,)` median over frames of |x_t - (x_{t-1} + x_{t+1}) / 2| per joint, as a fraction of
    `body_height`, over the frames where the joint is seen in all three; NaN for a joint seen
    in no such frame, and for every joint of a body with no height (all its joints on one
    image row). xy `(T, 17, 2)` in any image units, confidence `(T, 17)`."""
    xy = np.asarray(xy, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    if xy.ndim != 3 or xy.shape[1:] != (S.NUM_JOINTS, 2) or confidence.shape != xy.shape[:2]:
        raise ValueError(f"xy must be (T, 17, 2) and confidence (T, 17), got {xy.shape}, {confidence.shape}")
    if xy.shape[0] < 3:
        raise ValueError("a second difference needs at least 3 frames")
    height = body_height(xy, confidence)
    out = np.full(S.NUM_JOINTS, np.nan)
    if not (np.isfinite(height) and height > 0):
        return out
    seen = confidence > 0
    ok = seen[1:-1] & seen[:-2] & seen[2:]
    step = np.linalg.norm(xy[1:-1] - 0.5 * (xy[:-2] + xy[2:]), axis=-1)  # (T-2, 17)
    for j in range(S.NUM_JOINTS):
        if np.any(ok[:, j]):
            out[j] = np.median(step[ok[:, j], j]) / height
    return out


def clip_jitter(points: np.ndarray) -> float | None:
    """One number for how much a clip's keypoints `(T, 17, 3)` (x, y, confidence) shake: the
    median over joints of `second_difference_median`, a fraction of the body's image height;
    None for fewer than 3 frames or a clip where no joint is seen three frames running."""
    points = np.asarray(points, dtype=np.float64)
    if points.shape[0] < 3 or not np.any(points[..., 2] > 0):
        return None
    try:
        per_joint = second_difference_median(points[..., :2], points[..., 2])
    except ValueError:  # no frame with two joints seen
        return None
    return float(np.nanmedian(per_joint)) if np.any(np.isfinite(per_joint)) else None


def fit_jitter(real: list[np.ndarray], baseline: np.ndarray, source: str = "") -> DetectorJitter:
    """The white jitter that, added to simulated keypoints, gives them the real ones' second
    differences.

    real: per real source, its `second_difference_median (17,)`; the sources are pooled with
        equal weight (their mean), as `detector_noise` pools its fit.
    baseline: `(17,)` the same statistic of the simulated keypoints the jitter will be added to
        (the paper's noisy 2D: the motion's own second difference and the paper's noise); it is
        taken out in quadrature. A median is not additive, so this is an approximation, good
        while the jitter dominates, as it does on the shared clips.
    """
    pooled = np.nanmean(np.stack([np.asarray(r, dtype=np.float64) for r in real]), axis=0)
    excess = np.sqrt(np.clip(pooled ** 2 - np.asarray(baseline, dtype=np.float64) ** 2, 0.0, None))
    return DetectorJitter(np.nan_to_num(excess / MEDIAN_PER_SIGMA), source)


def add_jitter(uv: np.ndarray, confidence: np.ndarray, jitter: DetectorJitter,
               rng: np.random.Generator) -> np.ndarray:
    """`uv (B, T, 17, 2)` plus white Gaussian jitter of `jitter.sigma` times each clip's
    `body_height`, per axis, on the joints seen (`confidence (B, T, 17)` > 0); missing joints
    are left as they are."""
    uv = np.asarray(uv, dtype=np.float64)
    out = uv.copy()
    for b in range(uv.shape[0]):
        seen = confidence[b] > 0
        if seen.sum() < 2:
            continue
        height = body_height(uv[b], confidence[b])
        noise = rng.standard_normal(uv[b].shape) * (jitter.sigma[None, :, None] * height)
        out[b] = np.where(seen[..., None], uv[b] + noise, uv[b])
    return out


def measured_jitter(scale: float, path: Path = DEFAULT_PATH) -> DetectorJitter | None:
    """The shipped fit `scale` times as strong (1: as measured), or None for a scale of 0: the
    option every trainer and benchmark reads (`--jitter X`)."""
    return load_jitter(path).scaled(scale) if scale > 0 else None


def save_jitter(jitter: DetectorJitter, path: Path = DEFAULT_PATH) -> None:
    """Write `jitter` as JSON, atomically."""
    write_text_atomic(Path(path), json.dumps(jitter.to_dict(), indent=1) + "\n")


def load_jitter(path: Path = DEFAULT_PATH) -> DetectorJitter:
    """Read a jitter written by `save_jitter` (the default: the shipped fit)."""
    d = json.loads(Path(path).read_text())
    if d.get("joints") != list(S.JOINT_NAMES):
        raise ValueError(f"{path}: joints {d.get('joints')} are not the 17 of model.skeleton")
    return DetectorJitter(np.array(d["sigma"], dtype=np.float64), d.get("source", ""))
