"""Gravity from the view: where world up points in the camera frame, estimated for a whole clip
from its 2D keypoints, so that the world frame stands upright even when no floor can be fitted
to the feet (one-legged stance, a high camera, too few contacts).

A small temporal convolution network (`GravityNet`) reads the shared preprocessing's features
(`model.preprocess.make_features`) of the keypoints *as seen by a virtual camera looking
straight at the performer* (`camera.rectify_to_subject`), predicts world up for every frame
with a weight, and pools them into one unit vector for the clip. It is trained on the same
mocap and random cameras as MotioNet, widened to what people film with (`camera.WIDE_CAMERAS`:
pitch -20..60 degrees, roll +-15, the performer anywhere in the frame), see
`model.view_train`. The cues it can use are the ones a person uses: how upright bodies
usually stand and walk, foreshortening of the legs and torso, and the ellipses that the
shoulders, hips and feet trace as the performer turns and moves over the floor.

Why a separate network and not a head on E_Q: it trains in minutes on its own, its weights are
a small file of their own, and MotioNet's shipped weights stay exactly as they are.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import camera as C
from .camera_tilt import CameraTilt
from .preprocess import mirror_up, with_mirror_image
from .scene_lines import SceneVertical
from .view_net import ViewNet, ViewNetConfig, load_view_net, save_view_net

DEFAULT_GRAVITY_WEIGHTS = Path(__file__).resolve().parent.parent / "weights" / "gravity_default.pt"
GRAVITY_KIND = "motionet-gravity"


# The gravity network's shape; the same as every view network's (`model.view_net`).
GravityConfig = ViewNetConfig


@dataclass(frozen=True)
class GravityEstimate:
    """World up in the real camera frame for one clip.

    up: `(3,)` unit vector (camera X right, Y up, Z toward the viewer).
    pitch_deg, roll_deg: the camera's pitch (> 0 looking down) and roll, `camera.pitch_roll_deg`.
    spread_deg: the frame-weighted RMS angle between the per-frame estimates and the pooled
        one: a large spread means the frames disagree (a moving camera, or poses the network
        cannot read), so the estimate deserves less trust.
    given: the angles the user gave instead (`with_known_tilt`), () when all were estimated.
    from_lines: the angles read from the scene's vertical edges instead (`with_scene_vertical`).
    """

    up: np.ndarray
    pitch_deg: float
    roll_deg: float
    spread_deg: float
    given: tuple[str, ...] = ()  # which of "pitch", "roll" the user gave (`with_known_tilt`)
    from_lines: tuple[str, ...] = ()  # which of them the scene's edges gave (`with_scene_vertical`)

    @staticmethod
    def from_up(up: np.ndarray, spread_deg: float = 0.0) -> "GravityEstimate":
        up = np.asarray(up, dtype=np.float64)
        up = up / np.linalg.norm(up)
        pitch, roll = C.pitch_roll_deg(up)
        return GravityEstimate(up=up, pitch_deg=float(pitch), roll_deg=float(roll), spread_deg=float(spread_deg))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["up"] = [float(x) for x in self.up]
        d["given"] = list(self.given)
        d["from_lines"] = list(self.from_lines)
        return d


def with_known_tilt(estimate: GravityEstimate | None, tilt: CameraTilt) -> GravityEstimate | None:
    """World up from the angles the user gave, each missing one taken from `estimate` (or 0 when
    there is none): what the user knows replaces the network's guess, angle by angle. With
    nothing given, `estimate` unchanged. `given` records which angles came from the user, and
    `spread_deg` is 0 when both did (nothing was estimated); an angle the scene's edges gave and
    the user did not stays marked in `from_lines`."""
    if not tilt.given:
        return estimate
    pitch = tilt.pitch_deg if tilt.pitch_deg is not None else (estimate.pitch_deg if estimate else 0.0)
    roll = tilt.roll_deg if tilt.roll_deg is not None else (estimate.roll_deg if estimate else 0.0)
    spread = 0.0 if len(tilt.given) == 2 or estimate is None else estimate.spread_deg
    lines = tuple(a for a in (estimate.from_lines if estimate else ()) if a not in tilt.given)
    return GravityEstimate(up=C.up_from_pitch_roll(pitch, roll), pitch_deg=float(pitch), roll_deg=float(roll),
                           spread_deg=float(spread), given=tilt.given, from_lines=lines)


def with_scene_vertical(estimate: GravityEstimate | None, vertical: SceneVertical | None,
                        focal_known: bool) -> GravityEstimate | None:
    """The estimate corrected by what the scene's vertical edges say (`model.scene_lines`),
    when they settled it:
    - the roll is theirs: it needs no focal length;
    - the pitch is theirs when `focal_known` (the user gave `--focal`); otherwise the estimate's
      pitch is held inside the range the edges allow for any focal length in
      `scene_lines.FOCAL_RATIO_RANGE` of the assumed one (`SceneVertical.pitch_range_deg`): a
      level camera's parallel verticals pin the pitch near 0 whatever the lens, while a high
      camera's converging ones bound it only loosely.
    `from_lines` names the angles the edges set or moved. Unchanged without a `vertical` that
    was found."""
    if vertical is None or not vertical.found:
        return estimate
    if focal_known:
        pitch = vertical.pitch_deg
    else:
        lo, hi = vertical.pitch_range_deg()
        start = estimate.pitch_deg if estimate is not None else 0.0
        pitch = min(max(start, lo), hi)
    moved = focal_known or estimate is None or pitch != estimate.pitch_deg
    roll = vertical.roll_deg
    # The spread describes the estimate's frames; with the focal known nothing estimated is left.
    spread = 0.0 if focal_known or estimate is None else estimate.spread_deg
    return GravityEstimate(up=C.up_from_pitch_roll(pitch, roll), pitch_deg=float(pitch), roll_deg=float(roll),
                           spread_deg=float(spread), from_lines=("pitch", "roll") if moved else ("roll",))


class GravityNet(ViewNet):
    """uv `(B, T, 17, 2)` of the virtual camera, confidence `(B, T, 17)` -> per-frame up
    `(B, T, 3)` (unit) and pooling weights `(B, T)` (sum 1 over frames)."""

    def __init__(self, cfg: ViewNetConfig = ViewNetConfig()):
        super().__init__(cfg, outputs=4)

    def forward(self, uv: torch.Tensor, confidence: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """uv `(B, T, 17, 2)` normalised coordinates of the virtual camera, confidence `(B, T, 17)`."""
        out = self.raw(uv, confidence)  # (B, T, 4)
        up = nn.functional.normalize(out[..., :3], dim=-1)
        seen = (confidence > 0).float().mean(dim=-1)  # frames with no person get no say
        weight = torch.softmax(out[..., 3] + torch.log(seen.clamp_min(1e-6)), dim=1)
        return up, weight


def pool(up: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Clip-level unit up `(B, 3)` from per-frame `up (B, T, 3)` and weights `(B, T)` (sum 1)."""
    return nn.functional.normalize((up * weight[..., None]).sum(dim=1), dim=-1)


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in degrees between unit vectors `(..., 3)`."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@torch.no_grad()
def estimate_gravity(net: GravityNet, uv: np.ndarray, confidence: np.ndarray, flip: bool = True) -> GravityEstimate:
    """World up in the real camera frame for one clip: uv `(T, 17, 2)` normalised image
    coordinates (of the real camera, at any frame rate the net was trained near: 30 fps),
    confidence `(T, 17)`, 0 = missing.

    flip: also read the clip's mirror image (`preprocess.with_mirror_image`) and average the two
    estimates, the mirror's with its X turned back (a mirrored view has the same pitch and the
    opposite roll). The network was trained on mirrored clips too, so the two readings differ
    only by its own noise, which the average halves in part (as MotioNet's flip averaging)."""
    uv_v, turn = C.rectify_to_subject(uv, confidence)
    net.eval()
    views_uv, views_conf = with_mirror_image(uv_v, confidence) if flip else (uv_v[None], confidence[None])
    up_t, w_t = net(torch.tensor(views_uv, dtype=torch.float32), torch.tensor(views_conf, dtype=torch.float32))
    up_t, w_t = up_t.numpy().astype(np.float64), w_t.numpy().astype(np.float64)
    if flip:
        up_t[1] = mirror_up(up_t[1])
    weight = w_t.mean(axis=0)  # (T,), sums to 1
    per_frame = up_t.mean(axis=0)
    per_frame /= np.linalg.norm(per_frame, axis=-1, keepdims=True)
    pooled = np.sum(w_t[..., None] * up_t, axis=(0, 1))
    pooled /= np.linalg.norm(pooled)
    spread = float(np.sqrt(np.sum(weight * angle_deg(per_frame, pooled[None]) ** 2)))
    return GravityEstimate.from_up(turn @ pooled, spread)


def save_gravity(net: GravityNet, path: Path, metadata: dict | None = None) -> None:
    """Write the gravity network atomically (`view_net.save_view_net`)."""
    save_view_net(net, path, GRAVITY_KIND, metadata)


def load_gravity(path: Path = DEFAULT_GRAVITY_WEIGHTS) -> GravityNet:
    """Load a gravity network written by `save_gravity` (weights only; no code is unpickled)."""
    return load_view_net(path, GRAVITY_KIND, GravityNet, "gravity weights")
