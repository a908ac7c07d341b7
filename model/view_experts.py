"""A second MotioNet for clips filmed from high above, chosen by the clip's gravity estimate.

MotioNet's default network was trained on cameras from 10 degrees below to 30 degrees above the
performer (`camera.CameraRanges`). Filmed from higher up, a standing person is foreshortened in
a way those cameras never showed, and the network reads part of it as a forward or backward
lean: on the validation subjects with the widened cameras, the torso lean with the true gravity
is 2.3-3.4 degrees between pitch 0 and 30 and 5.4-7.9 above it (bench/RESULTS.md 16a). A
network trained on the widened cameras does better there but worse on the default ones (16d,
17e), and the default network has no capacity to spare. So a clip whose estimated camera pitch
(`gravity.GravityEstimate.pitch_deg`, the whole clip's) lies above the default cameras' top is
run by a network trained for those views, whole: skeleton, rotations, depth and contacts. Both
networks share the 17-joint skeleton, so everything after them is unchanged.

The choice is per clip, not per frame, because the camera and the skeleton are per clip and a
switch inside a clip would jump. The threshold is the default cameras' top and not a tuned value;
the high-view network is trained from 20 degrees up (`camera.HIGH_CAMERAS`) so that a clip the
gravity estimate places just above 30 degrees (its median pitch error is ~3 degrees) still lies
inside what that network has seen.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import InputError

if TYPE_CHECKING:  # torch is imported by the loader only: the summary reads this module's names
    from .network import MotioNet

DEFAULT_HIGH_VIEW_WEIGHTS = Path(__file__).resolve().parents[1] / "weights" / "motionet_high_view.pt"
# The top of the default training cameras' pitch (`camera.CameraRanges().elevation[1]`).
HIGH_VIEW_MIN_PITCH_DEG = 30.0
DEFAULT_NETWORK, HIGH_VIEW_NETWORK = "default", "high-view"


@dataclass
class HighViewNetwork:
    """A MotioNet for cameras looking down more than `min_pitch_deg` degrees; `source`: its file."""

    net: MotioNet
    min_pitch_deg: float = HIGH_VIEW_MIN_PITCH_DEG
    source: str = ""


def network_for_pitch(pitch_deg: float | None, high_view: HighViewNetwork | None) -> str:
    """Which network runs a clip: HIGH_VIEW_NETWORK when there is one and the clip's estimated
    pitch (degrees, > 0 looking down; None = no estimate) lies above its threshold, else
    DEFAULT_NETWORK. No estimate keeps the default network: it is the one trained on the usual
    cameras, and a missing estimate gives no reason to leave it."""
    if high_view is None or pitch_deg is None or not pitch_deg > high_view.min_pitch_deg:
        return DEFAULT_NETWORK
    return HIGH_VIEW_NETWORK


def load_high_view(path: Path, default_net: MotioNet) -> HighViewNetwork:
    """Load a high-view network from a motionet checkpoint or weights file. Every MotioNet
    outputs the one skeleton of `model.skeleton`; the two must also read the same input
    features (`NetworkConfig.features`) to stand in for each other, so one that does not is
    refused."""
    from . import checkpoint as CK
    from .network import fold_batch_norm

    obj = CK.load_dict(path)
    net = fold_batch_norm(CK.network_from_dict(obj, path).eval())
    if net.config.features != default_net.config.features:
        raise InputError(f"the high-view network reads input features version {net.config.features}, the main "
                         f"network version {default_net.config.features}: they cannot stand in for each other", path)
    return HighViewNetwork(net=net, source=str(path))
