"""The one preprocessing function shared by training and inference: normalised 2D keypoints
and confidences -> network input features. Statistics for per-feature standardisation live
in the network (buffers saved in the checkpoint), never in a dataset file.

Features per frame, version 2 (the default; NUM_FEATURES[2] = 52):
- 16 x 2 root-relative coordinates of the non-root joints (zero where a joint is missing),
  divided by the clip's 2D body scale (median over frames of the RMS joint distance from the
  root), so the pose features do not change with the performer's distance to the camera,
- 2 global root velocity (frame-to-frame change of the root) in the same scale-free units,
- 1 log of that 2D scale, which is what tells the network how far away the performer is,
- 17 confidences.
Version 1 (51 features, no scale normalisation) is kept so older checkpoints still load.
Version 3 (55) adds, to every frame, the clip's world up in the camera frame `(3,)` (the
gravity estimate's, `model.gravity`, at inference): a body seen from high above looks, in 2D,
like one leaning toward a level camera, or like a farther body that does not lean at all, and
only the camera's pitch tells these apart (`bench/RESULTS.md` section 19d).
Version 4 (55) adds, to version 2, where the root is in the image `(2,)` (its normalised
coordinates, x `POSITION_SCALE`) and how large the body is in each frame against the clip's
scale (the log of their ratio, x `POSITION_SCALE`): a view network reading the keypoints of a
camera turned to the performer (`camera.rectify_to_subject`) then sees where the body stands
off that axis and how its size changes as it nears, the perspective that shows the camera's
pitch (a walker's feet move down the image as they come nearer).
"""

from __future__ import annotations

import numpy as np
import torch

from . import skeleton as S

NUM_FEATURES = {1: (S.NUM_JOINTS - 1) * 2 + 2 + S.NUM_JOINTS, 2: (S.NUM_JOINTS - 1) * 2 + 3 + S.NUM_JOINTS}
NUM_FEATURES[3] = NUM_FEATURES[2] + 3
NUM_FEATURES[4] = NUM_FEATURES[2] + 3
GRAVITY_VERSION = 3  # the version that reads the camera's up
POSITION_VERSION = 4  # the version that sees the root's place in the image and the body's size per frame
DEFAULT_VERSION = 2
# Velocity is tiny in normalised units; scale it to the size of the relative coordinates so
# the raw features are of similar magnitude before standardisation.
VELOCITY_SCALE = 10.0
# The root's place off the virtual camera's axis and the per-frame size change are about 0.1 in
# normalised units and in log ratio; scaled to about 1, as the velocity is.
POSITION_SCALE = 10.0


def fill_missing_root(root: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Hold the last valid root position over gaps (and the first valid one before it).

    root `(B, T, 2)`, valid `(B, T)` bool -> `(B, T, 2)`. A clip with no valid root keeps zeros.
    """
    B, T, _ = root.shape
    frames = torch.arange(T, device=root.device).expand(B, T)
    last_valid = torch.where(valid, frames, torch.full_like(frames, -1)).cummax(dim=1).values
    first_valid = torch.where(valid, frames, torch.full_like(frames, T)).min(dim=1, keepdim=True).values
    index = torch.where(last_valid >= 0, last_valid, first_valid.expand(B, T)).clamp(0, T - 1)
    filled = torch.gather(root, 1, index[..., None].expand(B, T, 2))
    return filled * valid.any(dim=1)[:, None, None]


def frame_scales(rel: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Per-frame 2D body scale `(B, T)`: the RMS distance of the present joints from the root;
    NaN where fewer than 4 joints are present. rel `(B, T, 16, 2)` (zero where missing), valid
    `(B, T, 16)`."""
    count = valid.sum(dim=2)
    rms = torch.sqrt((rel**2).sum(dim=(2, 3)) / count.clamp_min(1))
    return torch.where(count >= 4, rms, torch.full_like(rms, float("nan")))  # too few joints to tell


def body_scale(rel: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Per-clip 2D body scale `(B,)`: median over frames of `frame_scales`. rel `(B, T, 16, 2)`
    (zero where missing), valid `(B, T, 16)`."""
    return clip_scale(frame_scales(rel, valid))


def clip_scale(scales: torch.Tensor) -> torch.Tensor:
    """`(B,)` the median over frames of per-frame scales `(B, T)` (`frame_scales`, NaN ignored);
    1 for a clip with none."""
    scale = torch.nanmedian(scales, dim=1).values
    return torch.where(torch.isfinite(scale) & (scale > 1e-6), scale, torch.ones_like(scale))


def reads_gravity(version: int) -> bool:
    """Whether features of `version` include the camera's up (and so need one)."""
    return version == GRAVITY_VERSION


def make_features(uv: torch.Tensor, confidence: torch.Tensor, version: int = DEFAULT_VERSION,
                  up: torch.Tensor | None = None) -> torch.Tensor:
    """Network input `(B, NUM_FEATURES[version], T)` from normalised image coordinates
    `uv (B, T, 17, 2)` and confidences `(B, T, 17)` in [0, 1] (0 = missing); version 3 also
    needs `up (B, 3)`, world up in each clip's camera frame (unit vectors)."""
    valid = confidence > 0
    root = fill_missing_root(uv[:, :, 0], valid[:, :, 0])
    rel = (uv[:, :, 1:] - root[:, :, None]) * valid[:, :, 1:, None]
    velocity = torch.zeros_like(root)
    velocity[:, 1:] = (root[:, 1:] - root[:, :-1]) * VELOCITY_SCALE
    B, T = uv.shape[:2]
    parts = [rel.reshape(B, T, -1), velocity]
    if version >= 2:
        each = frame_scales(rel, valid[:, :, 1:])  # (B, T); NaN where the body is not seen
        scale = clip_scale(each)[:, None, None]
        parts = [parts[0] / scale, velocity / scale, torch.log(scale).expand(B, T, 1)]
    parts.append(confidence)
    if version == POSITION_VERSION:
        ratio = torch.where(torch.isfinite(each), each / scale[:, :, 0], torch.ones_like(each))
        parts += [root * POSITION_SCALE, torch.log(ratio.clamp_min(1e-6))[..., None] * POSITION_SCALE]
    if reads_gravity(version):
        if up is None:
            raise ValueError(f"features of version {version} need the camera's up")
        parts.append(up.to(uv.dtype)[:, None, :].expand(B, T, 3))
    feats = torch.cat(parts, dim=-1)
    return feats.transpose(1, 2).contiguous()


def feature_missing_mask(confidence: torch.Tensor, version: int = DEFAULT_VERSION) -> torch.Tensor:
    """`(B, NUM_FEATURES[version], T)` True where a feature belongs to a missing joint (set to 0
    after standardisation so 'missing' looks the same whatever the statistics)."""
    invalid = confidence[:, :, 1:] <= 0
    B, T = confidence.shape[:2]
    coords = invalid[..., None].expand(B, T, S.NUM_JOINTS - 1, 2).reshape(B, T, -1)
    extra = NUM_FEATURES[version] - coords.shape[-1]
    rest = torch.zeros(B, T, extra, dtype=torch.bool, device=confidence.device)
    return torch.cat([coords, rest], dim=-1).transpose(1, 2)


def mirror_up(up: np.ndarray) -> np.ndarray:
    """World up `(..., 3)` in the camera frame of the mirror image (`with_mirror_image`): X
    negated (a mirrored view has the same pitch and the opposite roll)."""
    return np.asarray(up) * np.array([-1.0, 1.0, 1.0])


def with_mirror_image(uv: np.ndarray, confidence: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A clip's 2D and its mirror image as a batch of two, for test-time flip averaging:
    uv `(T, 17, 2)`, confidence `(T, 17)` -> `(2, T, 17, 2)`, `(2, T, 17)`; the mirror has
    u -> -u and left and right joints swapped (`skeleton.MIRROR`)."""
    mirror = list(S.MIRROR)
    return (np.stack([uv, uv[:, mirror] * np.array([-1.0, 1.0])]),
            np.stack([confidence, confidence[:, mirror]]))
