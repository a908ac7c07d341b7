"""MotioNet networks (Shi et al. 2020, section 3): E_S (one skeleton per clip), E_Q (per-frame
rotations, root depth, foot contacts) and D (per-joint discriminators on rotation velocities).

Shapes: features `(B, F, T)` from `preprocess.make_features`; bones `(B, 10)` in skeleton
units (mean bone length 1); quaternions `(B, T, 12, 4)` for `skeleton.ROTATED_JOINTS`;
depth `(B, T)` skeleton units; contact logits `(B, T, 2)` for (right, left) ankle.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from . import quaternion as Q
from . import skeleton as S
from .preprocess import NUM_FEATURES, feature_missing_mask, make_features, reads_gravity

DEPTH_PRIOR = 25.0  # typical root depth in skeleton units; the depth head predicts log(d / prior)


@dataclass(frozen=True)
class NetworkConfig:
    """Architecture hyper-parameters (saved in every checkpoint)."""

    channels: int = 128
    stages: int = 2  # E_Q: each stage = parallel k=5,3,1 branches, summed, residual
    # Stage i dilates its kernels by dilation_growth**i (VideoPose3D-style): the receptive field
    # grows geometrically at no extra cost, which gives E_Q the longer context that resolves
    # depth ambiguities. 1 = the paper's undilated blocks.
    dilation_growth: int = 1
    # Explicit per-stage dilations; overrides dilation_growth when given (a grown network keeps
    # its trained stages undilated and adds a dilated one: `model.train` --init-from).
    dilations: tuple[int, ...] | None = None
    skeleton_layers: int = 3
    dropout: float = 0.1
    disc_channels: int = 32
    features: int = 2  # preprocessing version (preprocess.NUM_FEATURES)

    def __post_init__(self):
        if self.dilations is not None:  # checkpoints store lists
            object.__setattr__(self, "dilations", tuple(int(d) for d in self.dilations))
            if len(self.dilations) != self.stages or min(self.dilations) < 1:
                raise ValueError(f"dilations {self.dilations} do not give one dilation >= 1 per stage ({self.stages})")

    def stage_dilations(self) -> tuple[int, ...]:
        """Dilation of each E_Q stage's k > 1 kernels."""
        if self.dilations is not None:
            return self.dilations
        return tuple(self.dilation_growth**i for i in range(self.stages))

    def to_dict(self) -> dict:
        d = asdict(self)
        if d["dilations"] is None:
            del d["dilations"]  # files from before per-stage dilations compare equal
        else:
            d["dilations"] = list(d["dilations"])
        return d


def conv_block(c_in: int, c_out: int, kernel: int, dropout: float, dilation: int = 1) -> nn.Sequential:
    """Conv1d ('same' length, edge padding) + BatchNorm + LeakyReLU + Dropout."""
    return nn.Sequential(
        nn.Conv1d(c_in, c_out, kernel, padding=(kernel // 2) * dilation, dilation=dilation,
                  padding_mode="replicate" if kernel > 1 else "zeros"),
        nn.BatchNorm1d(c_out),
        nn.LeakyReLU(0.2),
        nn.Dropout(dropout),
    )


def in_fp32(layer: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """`layer(x)` in fp32 even under autocast (bf16 training, `model.train`): the heads'
    outputs (quaternions, log depth, bone lengths) would keep only 8 bits of mantissa in bf16,
    about 0.4 % of a unit quaternion's components. A no-op outside autocast."""
    with torch.autocast(x.device.type, enabled=False):
        return layer(x.float())


class FeatureNorm(nn.Module):
    """Per-feature standardisation with statistics stored as buffers (so they live in the
    checkpoint); missing-joint features are set to 0 afterwards."""

    def __init__(self, num_features: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(num_features, 1))
        self.register_buffer("std", torch.ones(num_features, 1))

    def forward(self, feats: torch.Tensor, missing: torch.Tensor) -> torch.Tensor:
        return ((feats - self.mean) / self.std).masked_fill(missing, 0.0)


class SkeletonEncoder(nn.Module):
    """E_S: temporal convolutions, max pooling over all frames, a head for the 10 bone lengths
    normalised to mean bone length 1 (the clip's scale is unobservable from 2D)."""

    def __init__(self, cfg: NetworkConfig):
        super().__init__()
        layers = [conv_block(NUM_FEATURES[cfg.features], cfg.channels, 3, cfg.dropout)]
        layers += [conv_block(cfg.channels, cfg.channels, 3, cfg.dropout) for _ in range(cfg.skeleton_layers - 1)]
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(cfg.channels, S.NUM_BONES)
        weights = torch.tensor([1.0 if b >= 0 else 0.0 for b in S.JOINT_BONE])
        counts = torch.zeros(S.NUM_BONES).index_add_(0, torch.tensor([max(b, 0) for b in S.JOINT_BONE]), weights)
        self.register_buffer("bone_counts", counts)  # how many skeleton bones share each entry

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.bones_from_pooled(self.body(x).amax(dim=2))  # = AdaptiveMaxPool1d(1), ONNX-safe

    def bones_from_pooled(self, h: torch.Tensor) -> torch.Tensor:
        """Bone vector `(B, 10)` from time-pooled features `(B, C)` (lets inference pool over windows)."""
        raw = nn.functional.softplus(in_fp32(self.head, h)) + 1e-3
        mean_bone = (raw * self.bone_counts).sum(-1, keepdim=True) / self.bone_counts.sum()
        return raw / mean_bone


class RotationEncoder(nn.Module):
    """E_Q: channel expansion (k=1), stages of parallel temporal blocks (k=5, 3, 1) summed,
    then a k=1 head giving quaternions, log root depth and two contact logits per frame."""

    def __init__(self, cfg: NetworkConfig):
        super().__init__()
        c = cfg.channels
        self.expand = conv_block(NUM_FEATURES[cfg.features] + S.NUM_BONES, c, 1, cfg.dropout)
        self.stages = nn.ModuleList(
            nn.ModuleList(conv_block(c, c, k, cfg.dropout, dilation if k > 1 else 1) for k in (5, 3, 1))
            for dilation in cfg.stage_dilations()
        )
        self.head = nn.Conv1d(c, S.NUM_ROTATED * 4 + 1 + 2, 1)
        with torch.no_grad():  # start near identity rotations
            self.head.weight.mul_(0.1)
            bias = torch.zeros(S.NUM_ROTATED * 4 + 3)
            bias[0 : S.NUM_ROTATED * 4 : 4] = 1.0
            self.head.bias.copy_(bias)

    def forward(self, x: torch.Tensor, bones: torch.Tensor):
        T = x.shape[2]
        h = self.expand(torch.cat([x, bones[:, :, None].expand(-1, -1, T)], dim=1))
        for branches in self.stages:
            h = h + sum(branch(h) for branch in branches)
        # (B, T, C), made contiguous: the quaternion norm over the last axis of the transposed
        # view is ~20x slower on CPU (1.5 ms against 0.08 for a 300-frame batch of two clips).
        out = in_fp32(self.head, h).transpose(1, 2).contiguous()
        B = out.shape[0]
        quats = Q.qnormalize(out[..., : S.NUM_ROTATED * 4].reshape(B, T, S.NUM_ROTATED, 4))
        depth = DEPTH_PRIOR * torch.exp(out[..., S.NUM_ROTATED * 4].clamp(-5.0, 5.0))
        contact_logits = out[..., S.NUM_ROTATED * 4 + 1 :]
        return quats, depth, contact_logits


class MotioNet(nn.Module):
    """E_S + E_Q behind the shared preprocessing. `forward(uv, confidence)` takes normalised
    2D `(B, T, 17, 2)` and confidences `(B, T, 17)` and returns `(bones, quats, depth, logits)`."""

    def __init__(self, cfg: NetworkConfig = NetworkConfig()):
        super().__init__()
        self.config = cfg
        self.norm = FeatureNorm(NUM_FEATURES[cfg.features])
        self.skeleton = SkeletonEncoder(cfg)
        self.rotation = RotationEncoder(cfg)

    @property
    def reads_gravity(self) -> bool:
        """Whether the network also reads the camera's up (feature version 3): then `encode`
        and `forward` need `up`."""
        return reads_gravity(self.config.features)

    def encode(self, uv: torch.Tensor, confidence: torch.Tensor, up: torch.Tensor | None = None) -> torch.Tensor:
        v = self.config.features
        return self.norm(make_features(uv, confidence, v, up), feature_missing_mask(confidence, v))

    def forward(self, uv: torch.Tensor, confidence: torch.Tensor, up: torch.Tensor | None = None):
        """up `(B, 3)`: world up in each clip's camera frame, for a network that reads it
        (`reads_gravity`); ignored otherwise."""
        x = self.encode(uv, confidence, up)
        bones = self.skeleton(x)
        quats, depth, logits = self.rotation(x, bones)
        return bones, quats, depth, logits


def with_appended_features(state: dict, old_version: int, new_version: int) -> dict:
    """A MotioNet state dict of feature version `old_version` made to fit `new_version`, whose
    features are the old ones with more appended (2 -> 3 appends the camera's up,
    `preprocess.make_features`): the input weights of the new features are zero and their
    standardisation is the identity, so the network computes exactly what it did, whatever
    the new features hold, until training teaches it to use them."""
    if (old_version, new_version) != (2, 3):
        raise ValueError(f"cannot grow features {old_version} -> {new_version}")
    # (C, inputs, k) input weights; E_Q's inputs end with the bones, after the features
    return with_zero_inputs(state, ("skeleton.body.0.0.weight", "rotation.expand.0.weight"),
                            NUM_FEATURES[old_version], NUM_FEATURES[new_version] - NUM_FEATURES[old_version])


def with_zero_inputs(state: dict, weight_keys: tuple[str, ...], old_features: int, extra: int) -> dict:
    """`state` with `extra` input features inserted after the first `old_features`: identity
    standardisation in `norm` (mean 0, std 1) and zero weights in each `(C, inputs, k)` input
    layer named in `weight_keys`, so the network computes what it did whatever they hold."""
    out = dict(state)
    out["norm.mean"] = torch.cat([state["norm.mean"], torch.zeros(extra, 1, dtype=state["norm.mean"].dtype)])
    out["norm.std"] = torch.cat([state["norm.std"], torch.ones(extra, 1, dtype=state["norm.std"].dtype)])
    for key in weight_keys:
        w = state[key]
        pad = torch.zeros(w.shape[0], extra, w.shape[2], dtype=w.dtype)
        out[key] = torch.cat([w[:, :old_features], pad, w[:, old_features:]], dim=1)
    return out


class RotationDiscriminator(nn.Module):
    """D: one small temporal conv net per rotated non-root joint (grouped convolutions), scoring
    frame-to-frame quaternion differences `(B, T-1, 11, 4)` -> `(B, 11, T')` least-squares scores."""

    JOINTS = tuple(i for i, j in enumerate(S.ROTATED_JOINTS) if j != 0)

    def __init__(self, cfg: NetworkConfig = NetworkConfig()):
        super().__init__()
        n = len(self.JOINTS)
        c = cfg.disc_channels * n
        self.net = nn.Sequential(
            nn.Conv1d(4 * n, c, 5, groups=n),
            nn.LeakyReLU(0.2),
            nn.Conv1d(c, c, 3, groups=n),
            nn.LeakyReLU(0.2),
            nn.Conv1d(c, n, 1, groups=n),
        )

    @staticmethod
    def rotation_velocity(quats: torch.Tensor) -> torch.Tensor:
        """`(B, T, 12, 4)` -> sign-canonical frame differences of the non-root joints `(B, 11*4, T-1)`."""
        q = quats[:, :, list(RotationDiscriminator.JOINTS)]
        q = q * torch.where(q[..., :1] < 0, -1.0, 1.0)  # q and -q are the same rotation
        diff = (q[:, 1:] - q[:, :-1]) * 10.0
        B, T1 = diff.shape[:2]
        return diff.reshape(B, T1, -1).transpose(1, 2)

    def forward(self, quats: torch.Tensor) -> torch.Tensor:
        return self.net(self.rotation_velocity(quats))


def fold_batch_norm(net: nn.Module) -> nn.Module:
    """Fold every `conv_block`'s BatchNorm into its convolution, in place, for inference only:
    in eval mode BatchNorm is a per-channel affine map, so the folded convolution computes the
    same function (to float rounding, ~1e-5) with one fewer pass over each block's output
    (10-15 % faster on 2 CPU cores). `net` must be in eval mode and is not trainable afterwards
    (the BatchNorm layers become `nn.Identity`); training loads its own copy from the file.
    Uses torch's own `fuse_conv_bn_eval` rather than hand-written algebra."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    if net.training:
        raise ValueError("fold_batch_norm needs a network in eval mode")
    for module in net.modules():
        if isinstance(module, nn.Sequential) and len(module) >= 2 and isinstance(module[0], nn.Conv1d) \
                and isinstance(module[1], nn.BatchNorm1d):
            module[0] = fuse_conv_bn_eval(module[0], module[1])
            module[1] = nn.Identity()
    return net


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def receptive_field(cfg: NetworkConfig) -> int:
    """Frames of input that influence one output frame of E_Q."""
    return 1 + 4 * sum(cfg.stage_dilations())

