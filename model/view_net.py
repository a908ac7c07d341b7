"""Small temporal networks that read a clip's 2D keypoints as seen from a virtual camera looking
straight at the performer (`camera.rectify_to_subject`), and their weights files.

Two questions about a clip are answered this way, each by a network of its own beside MotioNet:
where world up points (`model.gravity`) and when each foot is planted (`model.contact_net`).
Both see the shared preprocessing's features (`model.preprocess.make_features`) through the
same trunk: a k=1 expansion, then k=3 blocks dilated by `dilations` (receptive field
1 + 2 x sum(dilations) frames, 31 by default: a second at 30 fps), then a k=1 head. Separate
small networks, not heads on E_Q, because each trains in minutes on its own and MotioNet's
shipped weights stay exactly as they are.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from .network import FeatureNorm, conv_block, with_zero_inputs
from .preprocess import DEFAULT_VERSION, NUM_FEATURES, feature_missing_mask, make_features


@dataclass(frozen=True)
class ViewNetConfig:
    channels: int = 128
    dilations: tuple[int, ...] = (1, 2, 4, 8)
    features: int = DEFAULT_VERSION

    def to_dict(self) -> dict:
        return {"channels": self.channels, "dilations": list(self.dilations), "features": self.features}

    @staticmethod
    def from_dict(d: dict) -> "ViewNetConfig":
        return ViewNetConfig(channels=int(d["channels"]), dilations=tuple(int(x) for x in d["dilations"]),
                             features=int(d["features"]))


def receptive_field(cfg: ViewNetConfig) -> int:
    """Frames of input that influence one output frame."""
    return 1 + 2 * sum(cfg.dilations)


class ViewNet(nn.Module):
    """Features of uv `(B, T, 17, 2)` and confidence `(B, T, 17)` -> `(B, T, outputs)` raw
    per-frame outputs; subclasses say what they mean."""

    def __init__(self, cfg: ViewNetConfig, outputs: int):
        super().__init__()
        self.config = cfg
        n_in = NUM_FEATURES[cfg.features]
        self.norm = FeatureNorm(n_in)
        layers = [conv_block(n_in, cfg.channels, 1, 0.0)]
        layers += [conv_block(cfg.channels, cfg.channels, 3, 0.0, dilation=d) for d in cfg.dilations]
        self.body = nn.Sequential(*layers)
        self.head = nn.Conv1d(cfg.channels, outputs, 1)

    def raw(self, uv: torch.Tensor, confidence: torch.Tensor) -> torch.Tensor:
        v = self.config.features
        x = self.norm(make_features(uv, confidence, v), feature_missing_mask(confidence, v))
        return self.head(self.body(x)).transpose(1, 2)


def save_view_net(net: ViewNet, path: Path, kind: str, metadata: dict | None = None) -> None:
    """Write `{kind, config, model, metadata}` atomically (torch.save of plain tensors and dicts)."""
    from .atomic import atomic_path

    with atomic_path(path) as tmp:
        torch.save({"kind": kind, "config": net.config.to_dict(), "model": net.state_dict(),
                    "metadata": metadata or {}}, tmp)


def load_view_net(path: Path, kind: str, cls: type[ViewNet], what: str) -> ViewNet:
    """Load a network of `cls` written by `save_view_net` with this `kind` (weights only: no code
    is unpickled). `what` names the file in errors, e.g. "gravity weights"."""
    from .errors import InputError

    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise InputError(f"no such {what} file", path) from None
    except Exception as exc:  # noqa: BLE001  a corrupt or foreign file
        raise InputError(f"not a motionet {what} file ({type(exc).__name__})", path) from None
    if not isinstance(obj, dict) or obj.get("kind") != kind:
        raise InputError(f"not a motionet {what} file", path)
    net = cls(ViewNetConfig.from_dict(obj["config"]))
    net.load_state_dict(obj["model"])
    return net.eval()


def with_appended_inputs(state: dict, old_version: int, new_version: int) -> dict:
    """A view network's state dict of feature version `old_version` made to fit `new_version`,
    whose features are the old ones with more appended (2 -> 4: the root's place and the body's
    size per frame, `preprocess.make_features`): the first layer's weights for the new features
    are zero and their standardisation is the identity, so the network computes exactly what it
    did until training teaches it to use them (as `network.with_appended_features` for MotioNet)."""
    if (old_version, new_version) != (2, 4):
        raise ValueError(f"cannot grow a view network's features {old_version} -> {new_version}")
    return with_zero_inputs(state, ("body.0.0.weight",), NUM_FEATURES[old_version],
                            NUM_FEATURES[new_version] - NUM_FEATURES[old_version])
