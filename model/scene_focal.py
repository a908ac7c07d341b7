"""The camera's focal length from the scene's horizontal edges, once world up is known.

Why: without a focal length the scene's vertical edges only bound the pitch
(`scene_lines.SceneVertical.pitch_range_deg`): a vanishing point fixed in pixels scales
tan(pitch) with the focal length, and the default focal (the image diagonal) can be 1.6x a
phone's wide lens. With it they set the pitch to a few hundredths of a degree (bench/RESULTS.md
22: the lean falls from 3.72 to 3.33 degrees when `--focal` is given), and the network's own
perspective improves too. Man-made scenes also carry horizontal edges along two perpendicular
directions (the walls of a room, the faces of a building). Two perpendicular directions d1, d2
have vanishing points whose rays satisfy r(d1) . r(d2) = 0, and each horizontal direction is
perpendicular to world up (Caprile & Torre, "Using vanishing points for camera calibration",
IJCV 1990; Hartley & Zisserman, "Multiple View Geometry", 2nd ed., 8.8). With up's vanishing
point already measured, only the focal length f and the walls' azimuth about up are unknown.

The search: for each ratio r = f / f0 on a log grid (f0 the focal the edges were read with) and
each azimuth on a grid, the two wall directions are fixed, and so are their vanishing points in
the image; an edge belongs to a family when it points at the family's vanishing point in the
image (`scene_lines.image_angle_deg`, within `scene_lines.edge_tolerance_deg`). The best cell,
with edges in *both* families, is refitted by least squares on (log r, azimuth), which also gives
the standard error of log r. Both families are required because one family alone always fits
some r (its vanishing point and up's give one equation in one unknown) and so cannot be told from
chance, nor from a sloping roof line; two perpendicular families on one horizon are
over-determined. A level camera's verticals stay parallel and its horizon passes through the image
centre whatever f is, so there f comes only from the two families' angle (and matters little: the
pitch is pinned near 0 anyway); the standard error says when it is not determined.

A direction d of the camera with focal r f0 is seen, read with f0, as (dx, dy, dz / r): both put
the same pixel at f (dx, dy) / (-dz). So world up found with f0 as u0 is (u0x, u0y, r u0z) at the
true focal, which is how the grid turns the up it was given.

Each frame is solved on its own and must beat chance (an a-contrario count as in
`scene_lines`); the clip's ratio is kept only when enough frames agree. Pure numpy and scipy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, special

from . import camera as C
from .scene_lines import (LineSegments, MAX_FALSE_ALARMS, MIN_FRAME_SHARE, distinct_lines, edge_tolerance_deg,
                          image_angle_deg, to_vanishing_point, toward_vanishing_points, up_at_focal_ratio)

# The true focal length over the one read with: from a fish-eye-free action camera (0.35 of the
# default image diagonal) to a 3x zoom. The grid's step is 3 %.
RATIO_SEARCH = (0.35, 3.0)
RATIO_STEPS = 73
GRID_EDGES = 60  # the longest edges of a frame that the grid search reads
AZIMUTH_STEP_DEG = 1.0  # the walls' azimuth about up, 0-90 degrees (the two families swap at 90)
MIN_LINES_PER_FAMILY = 4  # distinct lines each wall direction needs (two fix its vanishing point, two check it)
MAX_LOG_RATIO_ERROR = 0.03  # a frame's standard error of log r: 3 %, under a degree of pitch at 45 degrees
MAX_FAMILY_LOG_ERROR = 0.10  # each wall direction alone must fix log r this well
MAX_FRAME_SPREAD = 0.05  # RMS of the frames' log r about the clip's: 5 %


@dataclass(frozen=True)
class SceneFocal:
    """What the scene's horizontal edges say about the focal length of one clip.

    ratio: the true focal length over `focal_read_px`, or None when the edges did not settle it
        (then `why_not` says why); focal_px: ratio x focal_read_px.
    up: `(3,)` unit world up in the camera frame at that focal length (the vertical edges' up,
        turned as the module docstring says), None without a ratio.
    lines: distinct lines in the two wall directions, over the frames used; log_error: the
        clip's standard error of log(ratio); spread: RMS of the frames' log ratios about it.
    """

    ratio: float | None
    focal_read_px: float
    up: np.ndarray | None = None
    lines: int = 0
    frames_used: int = 0
    frames_read: int = 0
    log_error: float = float("nan")
    spread: float = float("nan")
    why_not: str = ""

    @property
    def found(self) -> bool:
        return self.ratio is not None

    @property
    def focal_px(self) -> float:
        return float("nan") if self.ratio is None else self.ratio * self.focal_read_px

    def summary(self) -> str:
        if self.found:
            return (f"{self.focal_px:.0f} px from {self.lines} horizontal edges in {self.frames_used} of "
                    f"{self.frames_read} frames (±{100 * self.log_error:.0f} %)")
        return f"none: {self.why_not}"


def wall_directions(up_read: np.ndarray, log_ratio: np.ndarray, azimuth_deg: np.ndarray) -> np.ndarray:
    """The two horizontal directions at right angles, `(R, A, 2, 3)`, for true focal ratios
    exp(`log_ratio (R,)`) and azimuths `azimuth_deg (A,)` about up, written as seen with the focal
    `up_read` was found with (z divided by the ratio), ready for `image_angle_deg`."""
    ratio = np.exp(np.asarray(log_ratio, dtype=np.float64))
    up = up_at_focal_ratio(up_read, ratio)  # (R, 3)
    e1 = np.cross(up, [0.0, 0.0, 1.0])  # horizontal, across the view (up is never along the view axis here)
    e1 /= np.maximum(np.linalg.norm(e1, axis=-1, keepdims=True), 1e-12)
    e2 = np.cross(up, e1)
    a = np.radians(np.asarray(azimuth_deg, dtype=np.float64))[None, :, None]
    d1 = np.cos(a) * e1[:, None] + np.sin(a) * e2[:, None]  # (R, A, 3)
    d2 = -np.sin(a) * e1[:, None] + np.cos(a) * e2[:, None]
    d = np.stack([d1, d2], axis=2)  # (R, A, 2, 3)
    return d * np.stack([np.ones_like(ratio), np.ones_like(ratio), 1.0 / ratio], axis=-1)[:, None, None, :]


def _signed_sine(ends_uv: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """`(N,)` the sine of the signed image angle between each edge and the line from its midpoint
    to the vanishing point of `direction (N, 3)` (one direction per edge): smooth, for the refit."""
    to_vp = to_vanishing_point(ends_uv.mean(axis=1), direction)
    along = ends_uv[:, 1] - ends_uv[:, 0]
    cross = along[:, 0] * to_vp[:, 1] - along[:, 1] * to_vp[:, 0]
    return cross / np.maximum(np.linalg.norm(along, axis=-1) * np.linalg.norm(to_vp, axis=-1), 1e-300)


@dataclass(frozen=True)
class _FrameFocal:
    log_ratio: float
    log_error: float
    lines: int


def _points_at(ends_uv: np.ndarray, directions: np.ndarray, tolerance_deg: np.ndarray) -> np.ndarray:
    """`(N, M)` whether each edge points, in the image, within `tolerance_deg (N,)` of the
    vanishing point of each of `directions (M, 3)`: `scene_lines.image_angle_deg` <= tolerance,
    written with squared sines (no arccos) because the grid asks it millions of times."""
    along, to_vp = toward_vanishing_points(ends_uv, directions)  # (N, 2), (N, M, 2)
    to_x, to_y = to_vp[..., 0], to_vp[..., 1]
    cross = along[:, :1] * to_y - along[:, 1:] * to_x
    limit = (np.sin(np.radians(tolerance_deg)) ** 2 * np.sum(along ** 2, axis=-1))[:, None]
    return cross ** 2 <= limit * (to_x ** 2 + to_y ** 2)


def _fit(ends_uv: np.ndarray, tol: np.ndarray, family: np.ndarray, up_read: np.ndarray, start: np.ndarray,
         families: tuple[int, ...]) -> tuple[np.ndarray, float] | None:
    """Least squares on (log r, azimuth) over the edges of `families` (`family (N,)` 0, 1 or -1),
    from `start (2,)`: the fit and the standard error of log r (inf where the edges leave r
    free, as a family whose vanishing point lies at infinity across up does)."""
    use = np.isin(family, families)
    dof = int(use.sum()) - 2
    if dof < 1:
        return None
    weight = 1.0 / np.sin(np.radians(tol[use]))
    which = family[use]

    def residual(p: np.ndarray) -> np.ndarray:
        d = wall_directions(up_read, p[:1], p[1:])[0, 0]  # (2, 3)
        return weight * _signed_sine(ends_uv[use], d[which])

    fit = optimize.least_squares(residual, start, method="lm", x_scale=[0.05, 1.0])
    jtj = fit.jac.T @ fit.jac
    rss = float(np.sum(fit.fun ** 2))
    if np.linalg.cond(jtj) > 1e12:
        return fit.x, math.inf
    err = math.sqrt(max(float(np.linalg.inv(jtj)[0, 0]) * rss / dof, 0.0))
    return fit.x, err if np.isfinite(err) else math.inf


def focal_in_frame(ends_uv: np.ndarray, lengths_px: np.ndarray, up_read: np.ndarray) -> _FrameFocal | None:
    """log(true focal / read focal) from one frame's non-vertical edges (`ends_uv (N, 2, 2)`
    normalised with the read focal, `lengths_px (N,)`) and the vertical edges' up `up_read (3,)`,
    or None when two wall directions do not show beyond chance or do not fix the ratio.

    Each wall direction must fix the ratio on its own, and the two must agree: a direction whose
    vanishing point lies at infinity across up (a wall square to the view) fits every ratio, and
    with it the pair would rest on the other direction alone, which any sloping family (a roof, a
    stair rail) also fits at some wrong ratio (bench/RESULTS.md 23)."""
    n = ends_uv.shape[0]
    if n < 2 * MIN_LINES_PER_FAMILY:
        return None
    tol = edge_tolerance_deg(lengths_px)
    log_grid = np.linspace(math.log(RATIO_SEARCH[0]), math.log(RATIO_SEARCH[1]), RATIO_STEPS)
    azimuths = np.arange(0.0, 90.0, AZIMUTH_STEP_DEG)
    dirs = wall_directions(up_read, log_grid, azimuths)  # (R, A, 2, 3)
    # The grid is searched with the longest edges (a cluttered frame has hundreds, and the grid
    # costs in proportion); the refit below takes its inliers from all of them.
    grid = np.argsort(-lengths_px)[:GRID_EDGES]
    hit = _points_at(ends_uv[grid], dirs.reshape(-1, 3), tol[grid]).reshape(grid.size, RATIO_STEPS, azimuths.size, 2)
    first = hit[..., 0]
    second = hit[..., 1] & ~first
    count1, count2 = first.sum(axis=0), second.sum(axis=0)  # (R, A)
    score = np.tensordot(lengths_px[grid], (first | second).astype(np.float64), axes=(0, 0))
    score = np.where((count1 >= MIN_LINES_PER_FAMILY) & (count2 >= MIN_LINES_PER_FAMILY), score, -1.0)
    best = np.unravel_index(int(np.argmax(score)), score.shape)
    if score[best] <= 0:
        return None
    x = np.array([log_grid[best[0]], azimuths[best[1]]])
    hits = _points_at(ends_uv, dirs[best[0], best[1]], tol)  # (N, 2), all edges
    family = np.where(hits[:, 0], 0, np.where(hits[:, 1], 1, -1))
    err = math.inf
    for _ in range(2):  # refit on the inliers, then take the inliers again at the refit
        if min(np.sum(family == 0), np.sum(family == 1)) < MIN_LINES_PER_FAMILY:
            return None
        fitted = _fit(ends_uv, tol, family, up_read, x, (0, 1))
        if fitted is None:
            return None
        x, err = fitted
        d = wall_directions(up_read, x[:1], x[1:])[0, 0]
        hits = _points_at(ends_uv, d, tol)  # (N, 2)
        refitted = np.where(hits[:, 0], 0, np.where(hits[:, 1], 1, -1))
        if np.array_equal(refitted, family):
            break
        family = refitted
    if not (err <= MAX_LOG_RATIO_ERROR and RATIO_SEARCH[0] <= math.exp(x[0]) <= RATIO_SEARCH[1]):
        return None
    groups = distinct_lines(ends_uv, lengths_px)
    per_family = [np.unique(groups[family == k]).size for k in (0, 1)]
    if min(per_family) < MIN_LINES_PER_FAMILY:
        return None
    lines_in = sum(per_family)
    lines_all = np.unique(groups).size
    first_of = np.unique(groups, return_index=True)[1]
    # Chance: an edge at a random angle points within tol of one of the two vanishing points with
    # chance 2 x 2 tol / 180; the grid's cells are the tests.
    p = float(np.clip(np.mean(4.0 * tol[first_of] / 180.0), 1e-9, 1.0))
    nfa = RATIO_STEPS * azimuths.size * special.bdtrc(lines_in - 1, lines_all, p)  # P[Binomial > lines_in - 1]
    if nfa > MAX_FALSE_ALARMS:
        return None
    # Each direction alone: it must fix the ratio, and agree with the other.
    alone = []
    for k in (0, 1):
        fitted = _fit(ends_uv, tol, family, up_read, x, (k,))
        if fitted is None or not fitted[1] <= MAX_FAMILY_LOG_ERROR:
            return None
        alone.append(fitted)
    (x1, e1), (x2, e2) = alone
    if abs(x1[0] - x2[0]) > max(3.0 * math.hypot(e1, e2), 2 * MAX_LOG_RATIO_ERROR):
        return None
    return _FrameFocal(log_ratio=float(x[0]), log_error=err, lines=lines_in)


def scene_focal(segments: LineSegments, focal_read_px: float, up_read: np.ndarray) -> SceneFocal:
    """The clip's focal length from its `segments`, read with `focal_read_px`, given world up
    `up_read (3,)` found from the vertical edges with that focal (`scene_lines.scene_vertical`).

    The vertical family (edges pointing at up's vanishing point) is set aside; each frame's
    other edges are searched for two wall directions (`focal_in_frame`). The clip's log ratio is
    the frames' mean weighted by their standard errors; it is kept when at least
    `MIN_FRAME_SHARE` of the frames read (and 2) answered and they lie within `MAX_FRAME_SPREAD`
    (RMS) of it."""
    read = int(segments.frames_read)
    uv = C.pixels_to_normalised(segments.endpoints, segments.image_size, float(focal_read_px))
    lengths = segments.lengths_px()
    up_read = np.asarray(up_read, dtype=np.float64) / np.linalg.norm(up_read)
    vertical = image_angle_deg(uv, up_read) <= edge_tolerance_deg(lengths) if segments.count else np.zeros(0, bool)
    answers: list[_FrameFocal] = []
    need = max(2, math.ceil(MIN_FRAME_SHARE * read))
    frames = np.unique(segments.frames)
    for k, f in enumerate(frames):
        if len(answers) + frames.size - k < need:
            break  # too few frames left to answer: the clip gives no focal length whatever they say
        sel = np.flatnonzero((segments.frames == f) & ~vertical)
        solved = focal_in_frame(uv[sel], lengths[sel], up_read)
        if solved is not None:
            answers.append(solved)
    if len(answers) < need:
        why = ("no two wall directions at right angles" if not answers else
               f"wall directions settled only {len(answers)} of {read} frames")
        return SceneFocal(None, float(focal_read_px), frames_used=len(answers), frames_read=read, why_not=why)
    logs = np.array([a.log_ratio for a in answers])
    w = 1.0 / np.array([a.log_error for a in answers]) ** 2
    mean = float(np.sum(w * logs) / np.sum(w))
    spread = float(np.sqrt(np.mean((logs - mean) ** 2)))
    if spread > MAX_FRAME_SPREAD:
        return SceneFocal(None, float(focal_read_px), frames_used=len(answers), frames_read=read, spread=spread,
                          why_not=f"frames disagree by {100 * spread:.0f} %")
    # The frames of a still camera see the same edges, so their errors are not independent: the
    # clip's error is the frames' typical one, not that over sqrt(frames).
    error = float(np.median([a.log_error for a in answers]))
    ratio = math.exp(mean)
    return SceneFocal(ratio=ratio, focal_read_px=float(focal_read_px), up=up_at_focal_ratio(up_read, ratio),
                      lines=int(sum(a.lines for a in answers)), frames_used=len(answers), frames_read=read,
                      log_error=error, spread=spread)
