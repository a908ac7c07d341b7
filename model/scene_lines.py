"""World up from the scene's straight vertical edges: walls, door frames, posts, buildings.

Why: the gravity network (`model.gravity`) reads up from the performer's body alone, and a body
that leans or balances can look like a tilted camera (bench/RESULTS.md 21e: 4-34 degrees of up
error on a held one-leg pose). Man-made scenes carry a cue that does not depend on the pose at
all: their vertical edges meet in one vanishing point, the image of world up (Caprile & Torre,
"Using vanishing points for camera calibration", IJCV 1990; Hartley & Zisserman, "Multiple View
Geometry", 2nd ed., section 8.6).

The geometry here works with rays, so a vanishing point at infinity (a level camera, where the
verticals stay parallel in the image) needs no special case. An edge found in a frame and the
camera centre span a plane; a vertical edge's plane contains world up, so up is the direction
most nearly inside the planes of all vertical edges: the least-squares null vector of their
normals. Which edges are the vertical ones is decided near the gravity network's estimate (the
*prior*): RANSAC over pairs of edges whose planes pass within `WINDOW_DEG` of it, then a
refit on the inliers. Each frame is solved on its own, and a clip's answer is kept only when
enough frames agree (a fixed camera) and each is well determined.

Roll comes out free of the focal length: scaling the image about its centre, which is all a
wrong focal length does to normalised coordinates, keeps the vanishing point's direction from
the centre. Pitch does not: tan(pitch) scales with the focal length's error, and with the default
focal (the image diagonal) a phone's lens of 0.6 diagonals reads tan(pitch) 1.6x too large. So
without a known focal length the edges only bound the pitch (`SceneVertical.pitch_range_deg`,
`gravity.with_scene_vertical`).

Pure numpy: the edges come from `detectors.scene_lines` (OpenCV's line segment detector).
Written here: no dependency of the project solves for a vanishing point, and what is needed (one
direction near a given one, refused when random edges would explain it as well) is about a
hundred lines of numpy on top of OpenCV's detector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import special  # bdtrc, the binomial tail: scipy.stats would add 0.3 s to every run's start

from . import camera as C

# Edges whose plane passes farther than this from the prior up are not candidates for the vertical
# family. Wide enough for the gravity network's bad cases (up errors of 20-30 degrees on held
# one-leg poses, RESULTS 21e), narrow enough that horizontal edges (90 degrees away) never enter.
WINDOW_DEG = 30.0
MIN_SEGMENTS = 4  # distinct inlier lines a frame needs, at the least (`distinct_lines`)
# A frame's answer must be unlikely to come from edges at random angles: the expected number of
# pairs of candidate edges whose meeting point gathers that many inliers by chance (an
# a-contrario count, after Desolneux, Moisan & Morel, "Gestalt Theory and Computer Vision", 2008).
MAX_FALSE_ALARMS = 1e-2
MAX_FRAME_UNCERTAINTY_DEG = 1.0  # a frame's standard error of up, from its inliers' scatter
MIN_PLANE_SPREAD_DEG = 3.0  # the inliers' planes must fan out by this much (not one edge twice)
MAX_FRAME_SPREAD_DEG = 1.5  # RMS angle of the frames' answers to the clip's: a fixed camera
MIN_FRAME_SHARE = 1.0 / 3.0  # of the frames read, this share (and at least 2) must be answered
ENDPOINT_NOISE_PX = 2.0  # how far an edge's ends may be off, setting its inlier tolerance
MIN_TOLERANCE_DEG = 0.75
SAME_LINE_DEG = 0.5  # edges whose planes are this close are one line of the image (`distinct_lines`)
BENT_PIECE_DEG = 3.0  # pieces of one bent edge turn by at most this from each other (`distinct_lines`)
BENT_OFFSET_PX = 3.0  # and each lies this close to the other's line (bench/RESULTS.md 24)
RANSAC_PAIRS = 400
# The true focal length over the assumed one, where nobody gave it: from a phone's wide lens read
# with the default image diagonal (about 0.6) to a 1.5x zoom. The pitch the edges allow
# is the range these ratios give (`SceneVertical.pitch_range_deg`).
FOCAL_RATIO_RANGE = (0.5, 1.5)
PITCH_MARGIN_DEG = 0.5  # the range widened by the edges' own error (0.06 median, 0.31 at most: RESULTS 22)


@dataclass(frozen=True)
class LineSegments:
    """Straight edges found in some frames of one video.

    endpoints: `(N, 2, 2)` pixels of the upright frame (x right, y down): each edge's two ends.
    frames: `(N,)` the video frame index each edge was found in.
    image_size: (width, height) in pixels.
    frames_read: how many frames were searched (some may have given no edge).
    """

    endpoints: np.ndarray
    frames: np.ndarray
    image_size: tuple[int, int]
    frames_read: int

    def __post_init__(self) -> None:
        ends = np.asarray(self.endpoints, dtype=np.float64).reshape(-1, 2, 2)
        frames = np.asarray(self.frames, dtype=np.int64).reshape(-1)
        if ends.shape[0] != frames.shape[0]:
            raise ValueError(f"LineSegments: {ends.shape[0]} edges but {frames.shape[0]} frame indices")
        if not np.all(np.isfinite(ends)):
            raise ValueError("LineSegments.endpoints must be finite")
        object.__setattr__(self, "endpoints", ends)
        object.__setattr__(self, "frames", frames)

    @property
    def count(self) -> int:
        return int(self.endpoints.shape[0])

    def lengths_px(self) -> np.ndarray:
        """`(N,)` each edge's length in pixels."""
        return np.linalg.norm(self.endpoints[:, 1] - self.endpoints[:, 0], axis=-1)


@dataclass(frozen=True)
class SceneVertical:
    """What the scene's edges say about world up for one clip.

    up: `(3,)` unit world up in the camera frame (X right, Y up, Z toward the viewer), or None
        when the edges did not settle it (then `why_not` says why, for the summary).
    pitch_deg, roll_deg: `camera.pitch_roll_deg` of `up` (NaN without one); the pitch is only as
        good as the focal length the edges were read with.
    edges: inlier edges over the frames used; frames_used / frames_read: frames that answered
        and frames searched; spread_deg: RMS angle of the frames' answers to `up`.
    """

    up: np.ndarray | None
    pitch_deg: float = float("nan")
    roll_deg: float = float("nan")
    edges: int = 0
    frames_used: int = 0
    frames_read: int = 0
    spread_deg: float = float("nan")
    why_not: str = ""

    @property
    def found(self) -> bool:
        return self.up is not None

    def pitch_range_deg(self, focal_ratio: tuple[float, float] = FOCAL_RATIO_RANGE) -> tuple[float, float]:
        """The camera pitches (low, high), degrees, that the edges allow if the true focal length
        is `focal_ratio` times the one they were read with. A vanishing point stays where it is in
        pixels; another focal length f' turns its ray (x, y, z) into (x, y, z f' / f), which keeps
        the roll and scales tan(pitch) by f' / f. Widened by `PITCH_MARGIN_DEG` on each side: near
        a level view the range itself is narrower than the edges' own error."""
        ends = C.pitch_roll_deg(up_at_focal_ratio(self.up, np.asarray(focal_ratio, dtype=np.float64)))[0]
        return float(ends.min()) - PITCH_MARGIN_DEG, float(ends.max()) + PITCH_MARGIN_DEG

    def read_with_focal_ratio(self, ratio: float) -> "SceneVertical":
        """The same answer for a true focal length `ratio` times the one it was read with (found
        from the scene's horizontal edges, `model.scene_focal`): the same vanishing point, a new
        pitch."""
        up = up_at_focal_ratio(self.up, ratio)
        pitch, roll = C.pitch_roll_deg(up)
        return replace(self, up=up, pitch_deg=float(pitch), roll_deg=float(roll))

    def summary(self) -> str:
        if self.found:
            return (f"{self.edges} vertical edges in {self.frames_used} of {self.frames_read} frames "
                    f"(agreeing within {self.spread_deg:.1f}°)")
        return f"not used: {self.why_not}"


def up_at_focal_ratio(up_read: np.ndarray, ratio: np.ndarray | float) -> np.ndarray:
    """Unit directions `(..., 3)`: a direction `up_read (3,)` found with one focal length, seen
    by a camera whose true focal length is `ratio (...)` times it. Both put the same pixel at
    f (x, y) / (-z), so (x, y, z) read with f0 is (x, y, z r) at r f0; the roll stays, tan(pitch)
    scales by r."""
    r = np.asarray(ratio, dtype=np.float64)[..., None]
    u = np.asarray(up_read, dtype=np.float64) * np.concatenate([np.ones_like(r), np.ones_like(r), r], axis=-1)
    return u / np.linalg.norm(u, axis=-1, keepdims=True)


def plane_normals(ends_uv: np.ndarray) -> np.ndarray:
    """Unit normals `(N, 3)` of the planes through the camera centre and each edge, for edge ends
    `ends_uv (N, 2, 2)` in normalised image coordinates (the ray of (u, v) is (u, v, -1))."""
    ends_uv = np.asarray(ends_uv, dtype=np.float64)
    rays = np.concatenate([ends_uv, -np.ones(ends_uv.shape[:-1] + (1,))], axis=-1)  # (N, 2, 3)
    n = np.cross(rays[:, 0], rays[:, 1])
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)


def plane_angle_deg(normals: np.ndarray, up: np.ndarray) -> np.ndarray:
    """`(N,)` angle in degrees between direction `up (3,)` and each edge's plane."""
    return np.degrees(np.arcsin(np.clip(np.abs(normals @ np.asarray(up, dtype=np.float64)), 0.0, 1.0)))


def image_angle_deg(ends_uv: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """`(N,)` angle in degrees, in the image, between each edge (`ends_uv (N, 2, 2)`, normalised)
    and the line from its midpoint to the vanishing point of `direction (3,)` (camera frame; the
    point (x, y) / -z, at infinity along (x, y) when z = 0); for directions `(H, 3)`, `(N, H)`.

    This, not the angle to the edge's plane, is what says whether an edge points at a vanishing
    point: a vanishing point inside the image lies within a degree of the plane of every edge
    that passes near it, whatever the edge's direction, and such a point would gather edges
    from every family."""
    d = np.asarray(direction, dtype=np.float64)
    along, to_vp = toward_vanishing_points(ends_uv, d.reshape(-1, 3))
    along = along[:, None, :]
    cos = np.abs(np.sum(along * to_vp, axis=-1)) / np.maximum(
        np.linalg.norm(along, axis=-1) * np.linalg.norm(to_vp, axis=-1), 1e-300)
    angle = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
    return angle[:, 0] if d.ndim == 1 else angle


def to_vanishing_point(mid_uv: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """The image vector from points `mid_uv (..., 2)` (normalised) to the vanishing points of
    camera-frame `directions (..., 3)`, broadcast together: (x, y) / -z written homogeneously
    (scaled by -z), so a point at infinity (z = 0) needs no special case."""
    h = np.stack([directions[..., 0], directions[..., 1], -directions[..., 2]], axis=-1)  # homogeneous image points
    return h[..., :2] - h[..., 2:3] * mid_uv


def toward_vanishing_points(ends_uv: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each edge's direction `(N, 2)` (`ends_uv (N, 2, 2)`, normalised) and, for each of
    `directions (H, 3)` (camera frame), the line from its midpoint to that direction's vanishing
    point `(N, H, 2)` (`to_vanishing_point`). What `image_angle_deg` and `scene_focal` compare."""
    mid = ends_uv.mean(axis=1)  # (N, 2)
    return ends_uv[:, 1] - ends_uv[:, 0], to_vanishing_point(mid[:, None, :], directions[None])


def edge_tolerance_deg(lengths_px: np.ndarray) -> np.ndarray:
    """`(N,)` how far an edge may turn from pointing at the vanishing point and still count: the
    turn that moving an end by `ENDPOINT_NOISE_PX` makes (short edges are vaguer), at least
    `MIN_TOLERANCE_DEG`."""
    return np.maximum(np.degrees(np.arctan(ENDPOINT_NOISE_PX / np.maximum(lengths_px, 1e-6))), MIN_TOLERANCE_DEG)


@dataclass(frozen=True)
class _LeastSquaresUp:
    up: np.ndarray  # (3,) unit
    uncertainty_deg: float  # standard error of `up` across the worst-determined direction
    plane_spread_deg: float  # how far the inlier planes fan out about `up`


def least_squares_up(normals: np.ndarray, weights: np.ndarray, near: np.ndarray) -> _LeastSquaresUp:
    """The unit direction closest to lying in every plane (weighted least squares on |n . up|,
    the smallest eigenvector of sum w n n^T), signed to agree with `near (3,)`, with its standard
    error: sqrt(lambda_1 / (N_eff lambda_2)) radians, lambda_1 the mean squared residual, lambda_2
    how widely the planes fan out, N_eff the weights' effective count."""
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    m = (normals * w[:, None]).T @ normals
    lam, vec = np.linalg.eigh(m)  # ascending
    up = vec[:, 0]
    if up @ near < 0:
        up = -up
    n_eff = 1.0 / np.sum(w ** 2)
    lam1, lam2 = max(float(lam[0]), 0.0), max(float(lam[1]), 1e-18)
    return _LeastSquaresUp(up=up, uncertainty_deg=math.degrees(math.sqrt(lam1 / (n_eff * lam2))),
                           plane_spread_deg=math.degrees(math.sqrt(lam2)))


def chance_in_plane(ends_uv: np.ndarray, direction: np.ndarray, tolerance_deg: np.ndarray,
                    angles: int = 90) -> np.ndarray:
    """`(N,)` the chance that edge i, turned to a random angle about its midpoint (same length),
    would have its plane within `tolerance_deg[i]` of `direction (3,)`: the share of `angles`
    evenly spaced turns that do (the candidates' window is a plane angle)."""
    mid = ends_uv.mean(axis=1)  # (N, 2)
    half = 0.5 * np.linalg.norm(ends_uv[:, 1] - ends_uv[:, 0], axis=-1)  # (N,)
    phi = np.linspace(0.0, np.pi, angles, endpoint=False)
    d = np.stack([np.cos(phi), np.sin(phi)], axis=-1)  # (A, 2)
    ends = mid[:, None, None, :] + np.stack([-d, d], axis=1)[None] * half[:, None, None, None]  # (N, A, 2, 2)
    res = plane_angle_deg(plane_normals(ends.reshape(-1, 2, 2)), direction).reshape(mid.shape[0], angles)
    return np.mean(res <= np.asarray(tolerance_deg)[:, None], axis=1)


def distinct_lines(ends_uv: np.ndarray, lengths_px: np.ndarray, same_deg: float = SAME_LINE_DEG,
                   bend_deg: float = BENT_PIECE_DEG) -> np.ndarray:
    """`(N,)` a group index per edge (`ends_uv (N, 2, 2)` normalised, `lengths_px (N,)`), one
    group per line of the scene. The chance count needs independent lines: one pole counted twice
    would look twice as unlikely to be chance. Two kinds of edges are one line:
    - edges whose planes lie within `same_deg` of each other (the two sides of a thin pole, the
      pieces of one edge broken where something crosses it); greedy, longest first;
    - pieces that continue each other in the image, turned by at most `bend_deg`, each midpoint
      within `BENT_OFFSET_PX` of the other's line: a long edge that a lens bends (barrel
      distortion) comes out of the detector as a chain of such pieces, and counted one by one they
      gather at a false vanishing point on their own (bench/RESULTS.md 24)."""
    normals = plane_normals(ends_uv)
    order = np.argsort(-np.asarray(lengths_px))
    group = np.full(normals.shape[0], -1)
    reps: list[np.ndarray] = []
    cos = np.cos(np.radians(same_deg))
    for i in order:
        if reps:
            near = np.flatnonzero(np.abs(np.array(reps) @ normals[i]) >= cos)
            if near.size:
                group[i] = int(near[0])
                continue
        group[i] = len(reps)
        reps.append(normals[i])
    if normals.shape[0] < 2:
        return group
    along = ends_uv[:, 1] - ends_uv[:, 0]
    size = np.linalg.norm(along, axis=-1)
    px = float(np.mean(np.asarray(lengths_px) / np.maximum(size, 1e-12)))  # pixels per normalised unit
    along = along / np.maximum(size[:, None], 1e-12)
    mid = ends_uv.mean(axis=1)
    gap = (mid[None, :, :] - mid[:, None, :]) * px  # (N, N, 2) pixels: midpoint i -> midpoint j
    cross = lambda u, v: np.abs(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])  # noqa: E731
    turned = cross(along[:, None], along[None, :])  # |sin| of the angle between the pieces
    # Each midpoint within `BENT_OFFSET_PX` of the other piece's line: a bent edge's next piece
    # is, and a neighbouring parallel line (another post, a family converging far away) is not.
    off_i = cross(along[:, None], gap)
    off_j = cross(along[None, :], gap)
    chained = (turned <= np.sin(np.radians(bend_deg))) & (off_i <= BENT_OFFSET_PX) & (off_j <= BENT_OFFSET_PX)
    # Merge the groups that chained pieces belong to (union-find over groups).
    parent = list(range(len(reps)))

    def root(g: int) -> int:
        while parent[g] != g:
            parent[g] = parent[parent[g]]
            g = parent[g]
        return g

    for i, j in zip(*np.nonzero(np.triu(chained, 1))):
        a, b = root(int(group[i])), root(int(group[j]))
        if a != b:
            parent[max(a, b)] = min(a, b)
    roots = np.array([root(int(g)) for g in group])
    return np.unique(roots, return_inverse=True)[1]


def false_alarms(ends_uv: np.ndarray, tolerance_deg: np.ndarray, prior: np.ndarray, inliers: int,
                 window_deg: float = WINDOW_DEG) -> float:
    """Expected number of pairs among the `N` candidate edges (`ends_uv (N, 2, 2)`, normalised)
    whose vanishing point would gather `inliers` edges (the pair included) if the edges lay at
    random angles about their midpoints: C(N, 2) P[Binomial(N - 2, p) >= inliers - 2]. An edge
    at a random angle points within `tolerance_deg` of a given vanishing point with chance
    2 tol / 180; p is that chance given that it is a candidate (its plane within `window_deg`
    of `prior`, `chance_in_plane`), averaged over the candidates."""
    n = int(ends_uv.shape[0])
    if n < 2 or inliers < 2:
        return float("inf")
    hit = 2.0 * np.asarray(tolerance_deg) / 180.0
    candidate = chance_in_plane(ends_uv, prior, np.full(n, window_deg))
    p = float(np.clip(np.mean(np.minimum(1.0, hit / np.maximum(candidate, 1e-3))), 1e-9, 1.0))
    return float(n * (n - 1) / 2 * special.bdtrc(inliers - 3, n - 2, p))  # P[Binomial(n - 2, p) > inliers - 3]


def vertical_in_frame(ends_uv: np.ndarray, lengths_px: np.ndarray, prior_up: np.ndarray,
                      rng: np.random.Generator, window_deg: float = WINDOW_DEG) -> tuple[_LeastSquaresUp, np.ndarray] | None:
    """World up from one frame's edges (ends `ends_uv (N, 2, 2)` in normalised image
    coordinates, `lengths_px (N,)`), searched
    within `window_deg` of `prior_up (3,)`: RANSAC over pairs of candidate edges (drawn in
    proportion to their length; each pair's planes meet in one direction), scored by the total
    length of the edges pointing at its vanishing point (`image_angle_deg` within
    `edge_tolerance_deg`), then refitted on those edges three times. Returns the fit
    and the inlier mask `(N,)`, or None when fewer than `MIN_SEGMENTS` edges agree or so few
    that random edges would agree as often (`false_alarms` above `MAX_FALSE_ALARMS`)."""
    prior = np.asarray(prior_up, dtype=np.float64)
    prior = prior / np.linalg.norm(prior)
    normals = plane_normals(ends_uv)
    window = np.sin(np.radians(window_deg))
    candidate = np.abs(normals @ prior) <= window
    idx = np.flatnonzero(candidate)
    if idx.size < MIN_SEGMENTS:
        return None
    tol = edge_tolerance_deg(lengths_px)
    groups = np.full(normals.shape[0], -1)
    groups[idx] = distinct_lines(ends_uv[idx], lengths_px[idx])
    p = lengths_px[idx] / lengths_px[idx].sum()
    first = rng.choice(idx, size=RANSAC_PAIRS, p=p)
    second = rng.choice(idx, size=RANSAC_PAIRS, p=p)
    ups = np.cross(normals[first], normals[second])
    norm = np.linalg.norm(ups, axis=-1)
    # Two lines, not two pieces of one, whose planes meet in a clear line.
    keep = (groups[first] != groups[second]) & (norm > np.sin(np.radians(1.0)))
    if not keep.any():
        return None
    ups = ups[keep] / norm[keep, None]
    ups *= np.sign(ups @ prior)[:, None]
    ups = ups[ups @ prior >= np.cos(np.radians(window_deg))]
    if ups.shape[0] == 0:
        return None
    residual = image_angle_deg(ends_uv[idx], ups)  # (n_candidates, H)
    scores = (lengths_px[idx, None] * (residual <= tol[idx, None])).sum(axis=0)
    up = ups[int(np.argmax(scores))]
    inliers = np.zeros(normals.shape[0], dtype=bool)
    fit = None
    for _ in range(3):
        inliers = candidate & (image_angle_deg(ends_uv, up) <= tol)
        if inliers.sum() < MIN_SEGMENTS:
            return None
        fit = least_squares_up(normals[inliers], lengths_px[inliers], prior)
        up = fit.up
    inliers = candidate & (image_angle_deg(ends_uv, up) <= tol)
    if float(np.degrees(np.arccos(np.clip(up @ prior, -1, 1)))) > window_deg:
        return None
    # Chance is judged on distinct lines: the candidates' (one edge each, the longest) and the
    # inliers' (groups among them).
    groups = groups[idx]
    lines_in = np.unique(groups[inliers[idx]]).size
    first_of = np.unique(groups, return_index=True)[1]
    if lines_in < MIN_SEGMENTS or false_alarms(ends_uv[idx][first_of], tol[idx][first_of], prior, lines_in,
                                                window_deg) > MAX_FALSE_ALARMS:
        return None
    return fit, inliers


def scene_vertical(segments: LineSegments, focal_px: float, prior_up: np.ndarray,
                   window_deg: float = WINDOW_DEG, seed: int = 0) -> SceneVertical:
    """World up for a clip from its `segments`, read with `focal_px`, near `prior_up (3,)` (the
    gravity network's estimate, or the camera's up when there is none).

    Each frame is solved on its own (`vertical_in_frame`) and answers when at least
    `MIN_SEGMENTS` edges agree, its standard error is at most `MAX_FRAME_UNCERTAINTY_DEG` and its
    edges' planes fan out by at least `MIN_PLANE_SPREAD_DEG`. The clip's up is the least-squares
    fit to every answering frame's inliers; it is kept when at least `MIN_FRAME_SHARE` of the
    frames read (and 2) answered and their answers lie within `MAX_FRAME_SPREAD_DEG` (RMS) of it,
    as they do for a fixed camera. The RANSAC draws are seeded, so a clip always gives the same
    answer."""
    read = int(segments.frames_read)
    if segments.count == 0:
        return SceneVertical(None, frames_read=read, why_not="no straight edges found")
    rng = np.random.default_rng(seed)
    uv = C.pixels_to_normalised(segments.endpoints, segments.image_size, float(focal_px))
    normals = plane_normals(uv)
    lengths = segments.lengths_px()
    prior = np.asarray(prior_up, dtype=np.float64) / np.linalg.norm(prior_up)
    answers, inlier_sets = [], []
    for f in np.unique(segments.frames):
        sel = np.flatnonzero(segments.frames == f)
        solved = vertical_in_frame(uv[sel], lengths[sel], prior, rng, window_deg)
        if solved is None:
            continue
        fit, inliers = solved
        if fit.uncertainty_deg > MAX_FRAME_UNCERTAINTY_DEG or fit.plane_spread_deg < MIN_PLANE_SPREAD_DEG:
            continue
        answers.append(fit.up)
        inlier_sets.append(sel[inliers])
    need = max(2, math.ceil(MIN_FRAME_SHARE * read))
    if len(answers) < need:
        why = ("too few vertical edges" if not answers else
               f"vertical edges settled only {len(answers)} of {read} frames")
        return SceneVertical(None, frames_used=len(answers), frames_read=read, why_not=why)
    used = np.concatenate(inlier_sets)
    up = least_squares_up(normals[used], lengths[used], prior).up
    per_frame = np.array(answers)
    spread = float(np.sqrt(np.mean(np.degrees(np.arccos(np.clip(per_frame @ up, -1.0, 1.0))) ** 2)))
    if spread > MAX_FRAME_SPREAD_DEG:
        return SceneVertical(None, frames_used=len(answers), frames_read=read, spread_deg=spread,
                             why_not=f"frames disagree by {spread:.1f}° (a moving camera?)")
    pitch, roll = C.pitch_roll_deg(up)
    return SceneVertical(up=up, pitch_deg=float(pitch), roll_deg=float(roll), edges=int(used.size),
                         frames_used=len(answers), frames_read=read, spread_deg=spread)

