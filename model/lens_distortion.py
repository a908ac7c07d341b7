"""Radial lens distortion, and its estimate from the scene's own straight edges.

Why: the scene's edges give world up and the focal length (`model.scene_lines`,
`model.scene_focal`) only if straight lines stay straight. A wide-angle or action camera bends
them (barrel distortion), and with a corner moved 10 % of the half-diagonal inward the vertical
edges gave up 2.2 degrees off at the median and 7 at worst (bench/RESULTS.md 24). The same
edges show the distortion: the detector breaks a bent edge into a chain of pieces
(`scene_lines.distinct_lines`), and only the right correction makes the pieces of every chain
point one way again (the plumb-line idea of Brown, "Close-range camera calibration",
Photogrammetric Engineering 1971; Devernay & Faugeras, "Straight lines have to be straight",
Machine Vision and Applications 2001).

The model is one radial term about the image centre, r_d = r (1 + k1 r^2) with r in
half-diagonals: k1 < 0 barrel, k1 > 0 pincushion. The estimate searches k1 on a grid for the
value under which the chains' pieces agree best in direction, and keeps it only when it explains
clearly more than k1 = 0. Pure numpy.

Status: in the shipped path since 2026-12-25. `Predictor.predict` takes the distortion out of
the scene's edges before it reads world up and the focal length from them, and out of the
person's keypoints before any network reads them.
`distort` draws the benchmark's scenes (`synthetic_scene.draw_scene`). Scored on cameras that
had not been seen before the rule was written (bench/RESULTS.md 25): at k1 = 0 nothing changed;
answers more than 2 degrees off fell from 32 to 5 over four distorted lenses, and the median up
error at 10 % barrel distortion from 2.1 to 0.10 degrees. An earlier rule, on the cameras the
estimate was built on, had asked for a larger cut and failed (bench/RESULTS.md 24).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scene_lines import LineSegments, distinct_lines

K1_GRID = np.round(np.arange(-0.15, 0.10001, 0.005), 4)  # a fish-eye is out of range, and out of the model
MIN_CHAINS = 3  # bent edges (chains of two or more pieces) needed before anything is estimated
MIN_CHAIN_SPAN = 0.15  # a chain must reach this far, in half-diagonals, to show a bend
MAX_CHAIN_COST = 1e-3  # one chain's cost is capped there: an arch or a cable cannot decide alone
MAX_COST_SHARE = 0.5  # the best k1 must leave at most this share of k1 = 0's cost
MIN_AGREEING = 2.0 / 3.0  # the share of chains the k1 must leave no less straight than k1 = 0 does
MAX_RADIUS = 1.2  # half-diagonals: how far out `undistort` follows the model (a corner is at 1)


@dataclass(frozen=True)
class LensDistortion:
    """The radial distortion the scene's edges show: k1 (0 when none was found, or none is
    clear), chains: the bent edges it was read from, cost_share: the chains' misalignment at k1
    over that at k1 = 0 (NaN without chains)."""

    k1: float = 0.0
    chains: int = 0
    cost_share: float = float("nan")

    @property
    def found(self) -> bool:
        return self.k1 != 0.0

    def summary(self) -> str:
        """One line for the run's summary (only meaningful when `found`)."""
        kind = "barrel" if self.k1 < 0 else "pincushion"
        return (f"{kind} distortion k1 {self.k1:+.3f} (corners moved {100 * abs(self.k1):.1f}% of the half-diagonal), "
                f"read from {self.chains} bent edges of the scene and taken out of them and of the keypoints")


def _centred(px: np.ndarray, image_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, float]:
    w, h = image_size
    centre = np.array([w / 2.0, h / 2.0])
    half = math.hypot(w, h) / 2.0
    return (np.asarray(px, dtype=np.float64) - centre) / half, centre, half


def distort(px: np.ndarray, image_size: tuple[int, int], k1: float) -> np.ndarray:
    """Pixels `(..., 2)` of a straight (pinhole) image as a lens with radial distortion `k1`
    shows them: r_d = r (1 + k1 r^2), r in half-diagonals from the centre."""
    d, centre, half = _centred(px, image_size)
    return centre + d * (1.0 + k1 * np.sum(d * d, axis=-1, keepdims=True)) * half


def undistort(px: np.ndarray, image_size: tuple[int, int], k1: float, iterations: int = 12) -> np.ndarray:
    """The inverse of `distort`: pixels `(..., 2)` of the distorted image back in the pinhole
    image. The radius solves r + k1 r^3 = r_d by Newton's method from r = r_d; the iterates
    approach the root from one side (f is concave for k1 < 0, convex for k1 > 0), so they
    converge wherever the root lies where f still rises.

    A barrel lens folds the image beyond r_d = 2 / (3 sqrt(-3 k1)) (0.99 half-diagonals at
    k1 = -0.15), and the one-term model says nothing far outside the frame. So beyond 90 % of
    that fold, or beyond `MAX_RADIUS`, a point (a keypoint a detector placed far outside the
    frame) moves by the factor a point at that radius moves by: finite and continuous."""
    d, centre, half = _centred(px, image_size)
    r = np.linalg.norm(d, axis=-1, keepdims=True)
    cap = MAX_RADIUS if k1 >= 0 else min(MAX_RADIUS, 0.9 * 2.0 / (3.0 * math.sqrt(-3.0 * k1)))
    r_in = np.minimum(r, cap)
    u = r_in.copy()
    for _ in range(iterations):
        u = u - (u + k1 * u**3 - r_in) / (1.0 + 3.0 * k1 * u * u)
    factor = np.divide(u, r_in, out=np.ones_like(u), where=r_in > 0)
    return centre + d * factor * half


def undistorted(segments: LineSegments, k1: float) -> LineSegments:
    """`segments` with their ends moved back into the pinhole image (`undistort`)."""
    if k1 == 0.0:
        return segments
    return LineSegments(undistort(segments.endpoints, segments.image_size, k1), segments.frames,
                        segments.image_size, segments.frames_read)


def bent_chains(segments: LineSegments) -> list[np.ndarray]:
    """Index arrays into `segments`, one per edge that the detector broke into two or more
    pieces of one line (`scene_lines.distinct_lines`, per frame) reaching at least
    `MIN_CHAIN_SPAN` half-diagonals."""
    chains = []
    lengths = segments.lengths_px()
    for f in np.unique(segments.frames):
        sel = np.flatnonzero(segments.frames == f)
        uv, _, half = _centred(segments.endpoints[sel], segments.image_size)  # any normalisation will do
        groups = distinct_lines(uv, lengths[sel])
        for g in np.unique(groups):
            members = sel[groups == g]
            if members.size < 2:
                continue
            pts = segments.endpoints[members].reshape(-1, 2)
            axis = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][0]
            if np.ptp(pts @ axis) >= MIN_CHAIN_SPAN * half:
                chains.append(members)
    return chains


def chain_costs(segments: LineSegments, chains: list[np.ndarray], k1s: np.ndarray) -> np.ndarray:
    """`(chains, K)`: how far the pieces of each chain point different ways once each of `k1s`
    is taken out: 1 - |length-weighted mean of exp(2 i angle)| (0 when all its pieces are
    parallel; doubled angles because an edge has no direction), capped at `MAX_CHAIN_COST`. The
    pieces' directions, not their ends, because the two sides of one painted stroke are one line
    (`distinct_lines`) yet lie pixels apart."""
    members = np.concatenate(chains)
    owner = np.repeat(np.arange(len(chains)), [c.size for c in chains])
    out = np.empty((len(chains), len(k1s)))
    for j, k1 in enumerate(np.asarray(k1s, dtype=np.float64)):
        ends = undistort(segments.endpoints[members], segments.image_size, float(k1))
        along = ends[:, 1] - ends[:, 0]
        weight = np.linalg.norm(along, axis=-1)
        turn = weight * np.exp(2j * np.arctan2(along[:, 1], along[:, 0]))
        mean = (np.bincount(owner, turn.real, len(chains)) + 1j * np.bincount(owner, turn.imag, len(chains)))
        out[:, j] = 1.0 - np.abs(mean) / np.bincount(owner, weight, len(chains))
    return np.minimum(out, MAX_CHAIN_COST)


def estimate_distortion(segments: LineSegments) -> LensDistortion:
    """The radial distortion k1 that straightens the scene's bent edges best (`K1_GRID`), kept
    only when:
    - some frame has at least `MIN_CHAINS` chains (a still camera shows the same chains in every
      frame, so they are counted within a frame, not summed over frames);
    - it leaves at most `MAX_COST_SHARE` of k1 = 0's cost;
    - at least `MIN_AGREEING` of the chains are no less straight with it than without: two
      different straight edges that happen to meet end to end at a small angle are a chain too,
      and some k1 makes them parallel while it bends every truly straight chain; a lens bends
      every chain alike, so its k1 straightens them all."""
    chains = bent_chains(segments) if segments.count else []
    per_frame = np.bincount([int(segments.frames[c[0]]) for c in chains]) if chains else np.zeros(1, int)
    if per_frame.max() < MIN_CHAINS:
        return LensDistortion(chains=len(chains))
    each = chain_costs(segments, chains, np.append(K1_GRID, 0.0))  # (chains, K + 1)
    costs, at_zero = each[:, :-1].sum(axis=0), float(each[:, -1].sum())
    best = int(np.argmin(costs))
    share = float(costs[best] / at_zero) if at_zero > 0 else 1.0
    agree = float(np.mean(each[:, best] <= each[:, -1] + 1e-12))  # chains no less straight than at k1 = 0
    if share > MAX_COST_SHARE or agree < MIN_AGREEING:
        return LensDistortion(chains=len(chains), cost_share=share)
    return LensDistortion(k1=float(K1_GRID[best]), chains=len(chains), cost_share=share)


def straightened(segments: LineSegments) -> tuple[LineSegments, LensDistortion]:
    """`segments` with the distortion they show taken out (`estimate_distortion`,
    `undistorted`), and that distortion: what `motionet video` reads the scene from."""
    lens = estimate_distortion(segments)
    return undistorted(segments, lens.k1), lens
