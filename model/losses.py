"""MotioNet training losses (paper, section 3.4) and the weights that combine them.

All position-like terms are in skeleton units (mean bone length 1), so they do not depend on
the performer's size.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch.nn import functional as F

from . import kinematics as K
from . import skeleton as S
from .sampler import Batch

_END_EFFECTORS = list(S.END_EFFECTORS)
_FEET = list(S.FEET)


@dataclass(frozen=True)
class LossWeights:
    """lambda_S, lambda_Q, lambda_R, lambda_F, lambda_FC as in the paper; the T-pose term is part
    of lambda_Q's rotation prior. `rotation` is a direct rotation loss against the mocap
    rotations (possible here because targets live on the same 17-joint skeleton; the paper
    had no such targets); it pins the bone twists that positions alone leave free."""

    end_effector: float = 1.0  # extra weight of wrists, ankles and head in the position loss
    skeleton: float = 0.1  # lambda_S
    adversarial: float = 1.0  # lambda_Q
    tpose: float = 1.0
    root: float = 1.3  # lambda_R
    foot_velocity: float = 0.5  # lambda_F
    contact: float = 0.5  # lambda_FC
    rotation: float = 0.5

    def to_dict(self) -> dict:
        return asdict(self)


def root_relative_positions(bones: torch.Tensor, quats: torch.Tensor) -> torch.Tensor:
    """FK of bones `(B, 10)` and rotated-joint quaternions `(B, T, 12, 4)`: `(B, T, 17, 3)`
    skeleton units, root at the origin. Computed once per step and shared by the position
    and foot-velocity losses (FK is a large share of a CPU step's small ops)."""
    return K.forward_kinematics(bones, K.expand_rotations(quats))


def position_loss(pred: torch.Tensor, target: torch.Tensor, end_effector: float) -> torch.Tensor:
    """Mean per-joint distance of root-relative positions `(B, T, 17, 3)` to the targets,
    with end effectors counted `1 + end_effector` times."""
    dist = (pred - target).norm(dim=-1)
    weights = torch.ones(S.NUM_JOINTS, device=dist.device)
    weights[_END_EFFECTORS] += end_effector
    return (dist * weights).sum(-1).mean() / weights.sum()


def rotation_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """1 - |<q_pred, q_true>| averaged: zero iff the rotations agree (sign-invariant)."""
    return (1.0 - (pred * target).sum(-1).abs()).mean()


def tpose_loss(quats: torch.Tensor) -> torch.Tensor:
    """Non-root rotations predicted for a T-pose input must be the identity."""
    return (1.0 - quats[:, :, 1:, 0].abs()).mean()


def depth_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """|log d_pred - log d_true|: relative depth error, fair to near and far subjects."""
    return (pred.log() - target.log()).abs().mean()


def predicted_root(batch: Batch, depth: torch.Tensor) -> torch.Tensor:
    """Root `(B, T, 3)` from the true 2D root and a depth `(B, T)`: X, Y = (u, v) * d, Z = -d
    (focal length 1, paper section 3.2)."""
    uv_root = batch.root[..., :2] / batch.depth[..., None]
    return torch.cat([uv_root * depth[..., None], -depth[..., None]], dim=-1)


def foot_velocity_loss(batch: Batch, pred: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    """Speed of the predicted ankles (camera frame, per frame) where the mocap foot is in
    contact, from root-relative positions `(B, T, 17, 3)` and the predicted root depth."""
    feet = pred[:, :, _FEET] + predicted_root(batch, depth)[:, :, None]
    speed = (feet[:, 1:] - feet[:, :-1]).norm(dim=-1)  # (B, T-1, 2)
    mask = batch.contacts[:, 1:] * batch.contacts[:, :-1]
    return (speed * mask).sum() / mask.sum().clamp_min(1.0)


def contact_loss(logits: torch.Tensor, contacts: torch.Tensor) -> torch.Tensor:
    return F.binary_cross_entropy_with_logits(logits, contacts)


def lsgan_generator(fake_scores: torch.Tensor) -> torch.Tensor:
    return ((fake_scores - 1.0) ** 2).mean()


def lsgan_discriminator(real_scores: torch.Tensor, fake_scores: torch.Tensor) -> torch.Tensor:
    return 0.5 * (((real_scores - 1.0) ** 2).mean() + (fake_scores**2).mean())
