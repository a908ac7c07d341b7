"""Foot contacts from the view: when each foot is planted, read from a second of 2D keypoints.

MotioNet's E_Q has a contact head, but it sees 9 frames (0.3 s at 30 fps) and shares its
features with the rotations. A planted foot is a slow event whose evidence is temporal (the
ankle's image stops moving while the other leg swings, the body's weight sits over it), so this
small network (`view_net.ViewNet`, receptive field 31 frames) reads the rectified keypoints the
gravity network reads and gives each frame two contact probabilities, (right, left). It is
trained on the mocap labels (`model.mocap.features.foot_contacts`) with the widened cameras and
detector noise (`python -m model.view_train --task contacts`). When its weights are installed,
`model.inference.Predictor` uses its probabilities in place of E_Q's; the rule that adds a
still foot at floor level (`model.postprocess.contacts`) still runs after it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from . import camera as C
from .preprocess import with_mirror_image
from .view_net import ViewNet, ViewNetConfig, load_view_net, save_view_net

DEFAULT_CONTACT_WEIGHTS = Path(__file__).resolve().parent.parent / "weights" / "contacts_default.pt"
CONTACT_KIND = "motionet-contacts"


class ContactNet(ViewNet):
    """uv `(B, T, 17, 2)` of the virtual camera, confidence `(B, T, 17)` -> contact logits
    `(B, T, 2)` for (right, left) foot."""

    def __init__(self, cfg: ViewNetConfig = ViewNetConfig()):
        super().__init__(cfg, outputs=2)

    def forward(self, uv: torch.Tensor, confidence: torch.Tensor) -> torch.Tensor:
        return self.raw(uv, confidence)


@torch.no_grad()
def estimate_contacts(net: ContactNet, uv: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """Contact probabilities `(T, 2)` (right, left) for one clip: uv `(T, 17, 2)` normalised
    image coordinates of the real camera at 30 fps (`inference.MODEL_FPS`), confidence `(T, 17)`,
    0 = missing. Averaged with the mirrored clip's (feet swapped back), as MotioNet's are."""
    uv_v, _ = C.rectify_to_subject(uv, confidence)
    net.eval()
    both_uv, both_conf = with_mirror_image(uv_v, confidence)
    p = torch.sigmoid(net(torch.tensor(both_uv, dtype=torch.float32),
                          torch.tensor(both_conf, dtype=torch.float32))).numpy().astype(np.float64)
    return 0.5 * (p[0] + p[1][:, ::-1])


def save_contacts(net: ContactNet, path: Path, metadata: dict | None = None) -> None:
    """Write the contact network atomically (`view_net.save_view_net`)."""
    save_view_net(net, path, CONTACT_KIND, metadata)


def load_contacts(path: Path = DEFAULT_CONTACT_WEIGHTS) -> ContactNet:
    """Load a contact network written by `save_contacts` (weights only; no code is unpickled)."""
    return load_view_net(path, CONTACT_KIND, ContactNet, "contact weights")
