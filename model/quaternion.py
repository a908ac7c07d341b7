"""Unit-quaternion utilities, scalar first `(w, x, y, z)`, Hamilton product, active rotations.

Torch versions are written here because the network and FK need them differentiable and
batched over any leading shape; the numpy side delegates to scipy's Rotation (scalar last),
so the two are independent implementations that the tests compare.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

# ---------------------------------------------------------------- torch (differentiable)


def qnormalize(q: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Unit quaternions `(..., 4)`; a zero input maps to the identity instead of NaN."""
    norm = q.norm(dim=-1, keepdim=True)
    identity = torch.zeros_like(q)
    identity[..., 0] = 1.0
    return torch.where(norm > eps, q / norm.clamp_min(eps), identity)


def qmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product `a * b` `(..., 4)`: rotate by `b`, then by `a`."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        dim=-1,
    )


def qconj(q: torch.Tensor) -> torch.Tensor:
    """Conjugate (inverse of a unit quaternion) `(..., 4)`."""
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def qrotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors `v (..., 3)` by unit quaternions `q (..., 4)` (broadcasting)."""
    # linalg.cross broadcasts the leading axes itself (torch.broadcast_shapes would cost a
    # 0.4 s lazy import on its first call: a visible share of a short clip's 2D fit).
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * torch.linalg.cross(u, v)
    return v + w * t + torch.linalg.cross(u, t)


def qto_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices `(..., 3, 3)` from unit quaternions `(..., 4)`."""
    w, x, y, z = q.unbind(-1)
    rows = (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )
    return torch.stack(rows, dim=-1).reshape(q.shape[:-1] + (3, 3))


def qidentity(shape: tuple[int, ...], like: torch.Tensor | None = None) -> torch.Tensor:
    """Identity quaternions of `shape + (4,)`."""
    q = torch.zeros(shape + (4,), dtype=like.dtype if like is not None else torch.float32,
                    device=like.device if like is not None else None)
    q[..., 0] = 1.0
    return q


def qangle(q: torch.Tensor) -> torch.Tensor:
    """Rotation angle in radians `(...)` of unit quaternions `(..., 4)`, sign-invariant."""
    w = q[..., 0].abs().clamp(max=1.0)
    vec = q[..., 1:].norm(dim=-1)
    return 2.0 * torch.atan2(vec, w)


# ---------------------------------------------------------------- numpy (via scipy)


def to_scipy(q: np.ndarray) -> Rotation:
    """scipy Rotation from `(..., 4)` scalar-first quaternions (flattened to 2-D)."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    return Rotation.from_quat(q[:, [1, 2, 3, 0]])


def from_scipy(rot: Rotation, shape: tuple[int, ...]) -> np.ndarray:
    """Scalar-first quaternions of `shape + (4,)` from a scipy Rotation."""
    return rot.as_quat()[:, [3, 0, 1, 2]].reshape(shape + (4,))


def np_qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product `(..., 4)` of broadcastable scalar-first arrays."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    return from_scipy(to_scipy(a) * to_scipy(b), a.shape[:-1])


def np_qrotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate `v (..., 3)` by `q (..., 4)` (broadcastable)."""
    q = np.asarray(q, float)
    v = np.asarray(v, float)
    shape = np.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    q = np.array(np.broadcast_to(q, shape + (4,)), dtype=np.float64)
    v = np.array(np.broadcast_to(v, shape + (3,)), dtype=np.float64)
    return to_scipy(q).apply(v.reshape(-1, 3)).reshape(shape + (3,))


def np_qnormalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions with a non-negative scalar part (canonical sign); zero maps to identity."""
    q = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    identity = np.zeros_like(q)
    identity[..., 0] = 1.0
    out = np.where(norm > 1e-12, q / np.maximum(norm, 1e-12), identity)
    return np.where(out[..., :1] < 0, -out, out)


def np_qidentity(shape: tuple[int, ...]) -> np.ndarray:
    """Identity quaternions of `shape + (4,)`."""
    q = np.zeros(shape + (4,))
    q[..., 0] = 1.0
    return q


def np_qcontinuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along `axis` (time) so consecutive quaternions lie in one hemisphere.

    The sequential rule flips q[t] when its dot product with the already-fixed q[t-1] is
    negative. Fixing q[t-1] multiplied it by s[t-1] = +-1, so s[t] = -s[t-1] where the raw dot
    is negative, s[t] = s[t-1] where it is positive, and s[t] = +1 where it is exactly 0 (nothing
    is flipped then): s[t] = (-1) ** (negative dots since the last exact zero), a cumulative sum
    instead of a per-frame loop (14x faster on 10 minutes of video, bench/RESULTS.md)."""
    q = np.moveaxis(np.array(q, dtype=np.float64, copy=True), axis, 0)
    if q.shape[0] < 2:
        return np.moveaxis(q, 0, axis)
    dots = np.sum(q[1:] * q[:-1], axis=-1)  # (T-1, ...)
    neg = np.concatenate([np.zeros((1,) + dots.shape[1:], np.int64), np.cumsum(dots < 0, axis=0)])
    frames = np.arange(q.shape[0]).reshape((-1,) + (1,) * (dots.ndim - 1))
    reset_at = np.where(np.concatenate([np.ones((1,) + dots.shape[1:], bool), dots == 0]), frames, 0)
    last_reset = np.maximum.accumulate(reset_at, axis=0)  # latest frame with s = +1 forced
    negatives = neg - np.take_along_axis(neg, last_reset, axis=0)
    q = q * np.where(negatives % 2 == 1, -1.0, 1.0)[..., None]
    return np.moveaxis(q, 0, axis)
