"""Test-time fit of the network's motion to the 2D keypoints it came from.

The network's joints reproject ~4 % of stature away from its own input 2D on training subjects
(errors add up down the chains), and that in-image error is most of its 3D error. This fit
keeps the network's answer as the starting point and prior, and adjusts, for the whole clip at
once (window by window for long clips), per-frame joint rotations (a rotation-vector offset on each predicted quaternion),
per-frame root depth (a log offset, plus one for the clip) and the skeleton's bone proportions
(a log offset per bone with the stature's geometric mean held), so that the forward-kinematics
joints project onto the confidence-weighted 2D under a robust (Huber) loss. The proportions
matter most: with E_S's bones fixed, matching the 2D forces wrong foreshortening and the fit
makes 3D worse; letting them move is what turns the fit into a gain (decided on training
subjects CMU 02 and HDM05 bk, see weights/README.md).

Pure torch; the camera is the network's: focal length 1, camera looking down -Z.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from . import kinematics as K
from . import quaternion as Q
from .preprocess import body_scale, fill_missing_root


@dataclass(frozen=True)
class RefineConfig:
    """Weights of the fit. The reprojection residual is measured in units of the clip's 2D
    body scale (RMS joint distance from the root), so the weights do not depend on distance."""

    iterations: int = 100
    learning_rate: float = 0.03  # Adam, on radians and log-scales
    huber: float = 0.05  # residual (body-scale units) where the loss turns from quadratic to linear
    rotation_prior: float = 0.003  # per rotated joint, on the squared offset angle (rad^2)
    bone_prior: float = 0.0003  # on the squared log change of each bone's length
    depth_prior: float = 0.01  # on the squared per-frame log change of root depth
    # On frame-to-frame changes of the rotation offsets (rad^2). 0.5 since 2026-12-24 (1.0
    # before, chosen for a network 35 mm worse), chosen for the stage 10 network on training
    # subjects only (bench/fit_settings.py, bench/RESULTS.md section 15): the fit then follows
    # the 2D more closely from frame to frame. Lower values fit better still and jitter more.
    smoothness: float = 0.5
    # On frame-to-frame changes of the log depth offset. Depth changes are ~10x smaller than
    # angle changes per frame, so this weight is ~10x larger; kept apart from `smoothness`
    # because depth jitter moves the whole body (and the feet) along the ray.
    depth_smoothness: float = 10.0
    # The reprojection term is a mean over frames, so a 36-frame clip pulls the bone proportions
    # as hard as a long one although its few poses say much less about them. Below this many
    # frames the bone prior grows as short_clip_frames / T (the prior against the *sum* over
    # frames, as a posterior would weigh it); 0: off, the default, because on 36-frame pieces of
    # the training subjects it made the fit worse on average (MPJPE 59.2 mm off, 63.4 at 120,
    # 72.0 at 360; bench/short_clip_fit.py): even a short clip's 2D says more about the
    # proportions than E_S does.
    short_clip_frames: int = 0


@dataclass(frozen=True)
class RefinedMotion:
    """The fitted network outputs, in the network's units (mean bone length 1)."""

    bones: np.ndarray  # (10,)
    quats: np.ndarray  # (T, 12, 4) unit, rotated joints, root in the camera frame
    depth: np.ndarray  # (T,) root depth
    reprojection_before: float  # confidence-weighted mean residual, body-scale units
    reprojection_after: float


def quat_from_rotation_vector(v: torch.Tensor) -> torch.Tensor:
    """Unit quaternions `(..., 4)` from rotation vectors `(..., 3)` radians. Written here (not
    scipy) because the fit needs it differentiable, including at zero, where it starts."""
    angle = v.norm(dim=-1, keepdim=True)
    # sin(a/2)/a, with its Taylor series near 0 so the gradient at v = 0 is finite.
    small = angle < 1e-4
    safe = torch.where(small, torch.ones_like(angle), angle)
    k = torch.where(small, 0.5 - angle**2 / 48.0, torch.sin(0.5 * safe) / safe)
    return torch.cat([torch.cos(0.5 * angle), v * k], dim=-1)


def _joints_on_ray(bones: torch.Tensor, quats: torch.Tensor, depth: torch.Tensor, root_uv: torch.Tensor) -> torch.Tensor:
    """Camera-frame FK joints `(T, 17, 3)`, the root on its observed 2D ray `root_uv (T, 2)` at
    `depth (T,)`: where the fit places the body."""
    root = torch.cat([root_uv * depth[:, None], -depth[:, None]], dim=-1)
    return K.forward_kinematics(bones, K.expand_rotations(quats), root)


def _project(bones: torch.Tensor, quats: torch.Tensor, depth: torch.Tensor, root_uv: torch.Tensor) -> torch.Tensor:
    """Normalised image coordinates `(T, 17, 2)` of the FK joints (`_joints_on_ray`)."""
    joints = _joints_on_ray(bones, quats, depth, root_uv)
    return joints[..., :2] / (-joints[..., 2:]).clamp_min(1e-3)


def camera_joints(bones: np.ndarray, quats: np.ndarray, depth: np.ndarray, uv: np.ndarray,
                  confidence: np.ndarray) -> np.ndarray:
    """Camera-frame joints `(T, 17, 3)` (skeleton units) of network outputs or a fit, the root on
    its observed 2D ray as the fit places it: bones `(10,)`, quats `(T, 12, 4)`, depth `(T,)`,
    uv `(T, 17, 2)` normalised, confidence `(T, 17)`."""
    uv_t = torch.as_tensor(uv, dtype=torch.float32)
    valid = torch.as_tensor(confidence) > 0
    root_uv = fill_missing_root(uv_t[None, :, 0], valid[None, :, 0])[0]
    joints = _joints_on_ray(torch.as_tensor(bones, dtype=torch.float32),
                            Q.qnormalize(torch.as_tensor(quats, dtype=torch.float32)),
                            torch.as_tensor(depth, dtype=torch.float32).clamp_min(1e-3), root_uv)
    return joints.double().numpy()


def frame_residuals(joints: np.ndarray, uv: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """Per-frame confidence-weighted mean distance `(T,)` (normalised image units) between the
    projections of camera-frame `joints (T, 17, 3)` and the 2D keypoints `uv (T, 17, 2)`; NaN in
    frames with no keypoint."""
    image = joints[..., :2] / np.maximum(-joints[..., 2:], 1e-3)
    w = np.clip(np.asarray(confidence, dtype=np.float64), 0.0, 1.0)
    with np.errstate(invalid="ignore"):
        return (np.linalg.norm(image - uv, axis=-1) * w).sum(-1) / w.sum(-1)


# Clips longer than this are fitted window by window (memory stays flat: ~8 KB per frame and
# iteration graph): first the bone proportions on an evenly strided subsample of at most
# FIT_WINDOW frames, then rotations and depth per window with those bones, each window run
# with WINDOW_MARGIN extra frames either side so the smoothness term sees across the seams.
FIT_WINDOW = 4096
WINDOW_MARGIN = 32


@dataclass
class _Problem:
    """One fit's tensors: network outputs and the 2D they should match (one clip or window)."""

    bones: torch.Tensor  # (10,)
    quats: torch.Tensor  # (T, 12, 4)
    depth: torch.Tensor  # (T,)
    uv: torch.Tensor  # (T, 17, 2)
    root_uv: torch.Tensor  # (T, 2) observed root, gaps held
    weight: torch.Tensor  # (T, 17) confidence / its sum
    scale: torch.Tensor  # () 2D body scale


class _Adam:
    """Adam (Kingma & Ba 2015, the defaults of torch.optim.Adam) on a few tensors. Written here
    because constructing torch.optim.Adam imports torch._dynamo, 1.6 s on this machine: more
    than the whole fit of a short clip. Tested against torch.optim.Adam."""

    def __init__(self, params: list[torch.Tensor], lr: float, betas=(0.9, 0.999), eps: float = 1e-8):
        self.params, self.lr, self.betas, self.eps, self.steps = params, lr, betas, eps, 0
        self.m = [torch.zeros_like(x) for x in params]
        self.v = [torch.zeros_like(x) for x in params]

    @torch.no_grad()
    def step(self) -> None:
        b1, b2 = self.betas
        self.steps += 1
        step_size = self.lr / (1 - b1**self.steps)
        bias2 = (1 - b2**self.steps) ** 0.5
        for x, m, v in zip(self.params, self.m, self.v):
            if x.grad is None:
                continue
            m.mul_(b1).add_(x.grad, alpha=1 - b1)
            v.mul_(b2).addcmul_(x.grad, x.grad, value=1 - b2)
            x.addcdiv_(m, v.sqrt().div_(bias2).add_(self.eps), value=-step_size)
            x.grad = None


def _fit(p: _Problem, c: RefineConfig, fit_bones: bool, progress: Callable[[int], None] | None):
    """Adam on the offsets; returns fitted (bones, unit quats, depth) tensors."""
    T = p.quats.shape[0]
    rot_offset = torch.zeros(T, p.quats.shape[1], 3, requires_grad=True)
    log_depth = torch.zeros(T, requires_grad=True)
    log_depth_clip = torch.zeros(1, requires_grad=True)
    log_bones = torch.zeros(p.bones.shape[-1], requires_grad=fit_bones)
    params = [rot_offset, log_depth, log_depth_clip] + ([log_bones] if fit_bones else [])
    optimiser = _Adam(params, lr=c.learning_rate)
    bone_prior = c.bone_prior * max(1.0, c.short_clip_frames / max(T, 1))

    def current():
        proportions = log_bones - log_bones.mean()  # geometric mean fixed: stature's scale kept
        return (p.bones * torch.exp(proportions), Q.qmul(p.quats, quat_from_rotation_vector(rot_offset)),
                p.depth * torch.exp(log_depth + log_depth_clip), proportions)

    for _ in range(c.iterations):
        b, q, d, proportions = current()
        r = (_project(b, q, d, p.root_uv) - p.uv).norm(dim=-1) / p.scale
        huber = torch.where(r < c.huber, 0.5 * r**2, c.huber * (r - 0.5 * c.huber))
        loss = (p.weight * huber).sum()
        loss = loss + c.rotation_prior * (rot_offset**2).sum(-1).mean()
        loss = loss + bone_prior * (proportions**2).sum() + c.depth_prior * (log_depth**2).mean()
        if T > 1:
            loss = loss + c.smoothness * ((rot_offset[1:] - rot_offset[:-1]) ** 2).sum(-1).mean()
            loss = loss + c.depth_smoothness * ((log_depth[1:] - log_depth[:-1]) ** 2).mean()
        loss.backward()
        optimiser.step()
        if progress:
            progress(1)
    with torch.no_grad():
        b, q, d, _ = current()
        return b, Q.qnormalize(q), d


def refine_to_keypoints(
    bones: np.ndarray,
    quats: np.ndarray,
    depth: np.ndarray,
    uv: np.ndarray,
    confidence: np.ndarray,
    config: RefineConfig = RefineConfig(),
    progress: Callable[[int, int], None] | None = None,
) -> RefinedMotion:
    """Fit network outputs to 2D keypoints.

    bones `(10,)`, quats `(T, 12, 4)`, depth `(T,)`: the network's outputs (skeleton units);
    uv `(T, 17, 2)` normalised image coordinates and confidence `(T, 17)` in [0, 1], 0 = missing:
    its inputs. Missing joints do not pull. The stature's scale is kept (only proportions move),
    and a fit that fails to stay finite returns the inputs unchanged. progress(done, total)
    counts iterations.
    """
    b0 = torch.as_tensor(bones, dtype=torch.float32)
    q0 = Q.qnormalize(torch.as_tensor(quats, dtype=torch.float32))
    d0 = torch.as_tensor(depth, dtype=torch.float32).clamp_min(1e-3)
    uv_t = torch.as_tensor(uv, dtype=torch.float32)
    conf = torch.as_tensor(confidence, dtype=torch.float32).clamp(0.0, 1.0)
    valid = conf > 0
    T = q0.shape[0]
    root_uv = fill_missing_root(uv_t[None, :, 0], valid[None, :, 0])[0]
    rel = (uv_t[:, 1:] - root_uv[:, None]) * valid[:, 1:, None]
    scale = body_scale(rel[None], valid[None, :, 1:])[0]

    windows = [(s, min(T, s + FIT_WINDOW)) for s in range(0, T, FIT_WINDOW)] or [(0, T)]
    total = config.iterations * (len(windows) + (len(windows) > 1))
    done = 0

    def step(n: int) -> None:
        nonlocal done
        done += n
        if progress and (done % max(1, config.iterations // 10) == 0 or done == total):
            progress(done, total)

    def window_problem(sel, bones_t) -> _Problem:
        c = conf[sel]
        return _Problem(bones_t, q0[sel], d0[sel], uv_t[sel], root_uv[sel], c / c.sum().clamp_min(1e-6), scale)

    @torch.no_grad()
    def mean_residual(bones_t, quats_t, depth_t) -> float:
        """Confidence-weighted mean reprojection residual (body-scale units), window by window
        for memory."""
        weight = conf / conf.sum().clamp_min(1e-6)
        return sum(float(((_project(bones_t, quats_t[s:e], depth_t[s:e], root_uv[s:e]) - uv_t[s:e]).norm(dim=-1)
                          / scale * weight[s:e]).sum()) for s, e in windows)

    before = mean_residual(b0, q0, d0)
    unchanged = RefinedMotion(np.asarray(bones, np.float64), np.asarray(quats, np.float64),
                              np.asarray(depth, np.float64), before, before)
    if config.iterations <= 0 or not bool(valid.any()):
        return unchanged

    if len(windows) == 1:
        b, q, d = _fit(window_problem(slice(0, T), b0), config, True, step)
    else:
        # Proportions from frames spread over the whole clip, then each window with them fixed.
        stride = -(-T // FIT_WINDOW)
        b = _fit(window_problem(slice(0, T, stride), b0), config, True, step)[0]
        q, d = q0.clone(), d0.clone()
        for s, e in windows:
            lo, hi = max(0, s - WINDOW_MARGIN), min(T, e + WINDOW_MARGIN)
            _, qw, dw = _fit(window_problem(slice(lo, hi), b), config, False, step)
            q[s:e], d[s:e] = qw[s - lo : e - lo], dw[s - lo : e - lo]
    after = mean_residual(b, q, d)
    out = (b.double().numpy(), q.double().numpy(), d.double().numpy())
    if not all(np.all(np.isfinite(a)) for a in out) or not np.isfinite(after):
        return unchanged
    return RefinedMotion(*out, reprojection_before=before, reprojection_after=after)
