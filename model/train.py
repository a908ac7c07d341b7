"""Training loop: on-the-fly samples from a motion library, E_S + E_Q against all MotioNet
losses, the rotation-velocity discriminator, atomic checkpoints, exact resume, and optional
DistributedDataParallel under torchrun (gloo on CPU, nccl on GPU)."""

from __future__ import annotations

import contextlib
import math
import os
import random
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from torch import nn

from . import checkpoint as CK
from . import losses as L
from . import skeleton as S
from .errors import InputError
from .library import MotionLibrary, build_library
from .mocap.rig_mapper import read_joint_map
from .network import MotioNet, NetworkConfig, RotationDiscriminator, with_appended_features
from .preprocess import reads_gravity
from .sampler import Batch, Sampler, SamplerConfig


PRECISIONS = ("fp32", "bf16")  # TrainConfig.precision


@dataclass(frozen=True)
class TrainConfig:
    data: tuple[str, ...]
    out: str
    val: tuple[str, ...] = ()
    epochs: int = 200
    steps_per_epoch: int = 0  # 0: one pass over the library's frames
    batch_size: int = 16
    lr: float = 1e-3
    lr_final: float = 5e-5  # cosine decay to this
    disc_lr: float = 2e-4
    channels: int = 128  # best accuracy per CPU-minute here (weights/README.md)
    stages: int = 2
    dilation_growth: int = 1  # see NetworkConfig
    dilations: tuple[int, ...] | None = None  # see NetworkConfig
    # Start from this checkpoint's or weights file's network (fine-tuning, or growing it by more
    # E_Q stages) instead of from scratch; the optimiser and schedule start fresh.
    init_from: str | None = None
    dropout: float = 0.1
    # Decay of an exponential moving average of the network's weights (0: off). With it, the
    # checkpoints' "model" (what inference, validation, --export and --init-from use) is the
    # average, and the raw weights are kept beside it to resume from.
    ema: float = 0.0
    # "bf16": run the network's and the discriminator's forward passes under CPU autocast to
    # bfloat16 (convolutions in bf16 with fp32 accumulation; weights, optimiser state, forward
    # kinematics, losses and the output heads stay fp32). Faster on CPUs with AMX or
    # AVX512-BF16 (bench/RESULTS.md, section 4); possibly slower where bf16 is emulated (not measured).
    precision: str = "fp32"
    features: int = 2  # preprocessing version (3: the network also reads the camera's up)
    # Feature version 3 reads the clip's world up in the camera frame; training hands it the
    # true up turned by a random error whose median is this many degrees, the size of the
    # gravity network's error (`model.gravity`: median 4.2 degrees on validation), so the
    # network learns to trust the estimate only as far as it deserves.
    gravity_input_error_deg: float = 4.0
    seed: int = 0
    checkpoint_every: int = 50  # steps
    # Every this many steps (0: never), also keep the inference network as
    # OUT/snapshots/step_NNNNNNNN.pt, for averaging the run's weights afterwards
    # (`model.weight_average`: the mean over hours of one training, at no cost at inference).
    snapshot_every: int = 0
    val_every: int = 5  # epochs
    fps: float | None = None  # for AMC without a manifest
    max_minutes: float | None = None  # stop cleanly (with a checkpoint) after this wall time
    # Anneal the cosine over this much training wall time (summed over resumes) instead of over
    # the epochs, and stop at the first epoch end after it: one command that ends its schedule
    # on time on any machine. `epochs` is then an upper bound.
    minutes: float | None = None
    cache_dir: str | None = None
    # Random training cameras: "default" (elevation -10..30 degrees, roll ~4, performer on the
    # optical axis), "wide" (`camera.WIDE_CAMERAS`: what people film with, issue 18), or
    # "mixed" (each sample draws one of the two, half and half), or "high"
    # (`camera.HIGH_CAMERAS`: looking down 20-60 degrees, for a high-view network).
    cameras: str = "default"
    # Share of training windows whose upper body comes from another window
    # (`SamplerConfig.upper_body_swap_probability`); 0 keeps older sample streams.
    upper_body_swap: float = 0.0
    # A real detector's frame-to-frame jitter on the noisy windows, this many times the measured
    # level (`SamplerConfig.jitter`, `detector_jitter`); 0: the paper's noise only.
    jitter: float = 0.0
    # Every window's 2D smoothed over this many frames as inference smooths it
    # (`SamplerConfig.smooth_window`), validation's too; 0: as drawn (networks trained before
    # 2026-12-25).
    smooth_window: int = 0
    joint_map: str | None = None  # a TOML/JSON joint map for every training and validation file
    strict: bool = False  # refuse on the first unusable mocap file instead of skipping it
    weights: L.LossWeights = field(default_factory=L.LossWeights)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["data"], d["val"] = list(self.data), list(self.val)
        return d

    @staticmethod
    def from_dict(d: dict) -> "TrainConfig":
        known = {f.name for f in fields(TrainConfig)}
        d = {k: v for k, v in d.items() if k in known}
        d["weights"] = L.LossWeights(**d.get("weights", {}))
        d["data"], d["val"] = tuple(d["data"]), tuple(d.get("val", ()))
        if d.get("dilations") is not None:
            d["dilations"] = tuple(d["dilations"])
        return TrainConfig(**d)

    def network_config(self) -> NetworkConfig:
        return NetworkConfig(channels=self.channels, stages=self.stages, dilation_growth=self.dilation_growth,
                             dilations=self.dilations, dropout=self.dropout, features=self.features)


@dataclass(frozen=True)
class StepLosses:
    """One step's loss terms (skeleton units) and the discriminator's loss."""

    total: float
    position: float
    skeleton: float
    adversarial: float
    tpose: float
    root: float
    foot_velocity: float
    contact: float
    rotation: float
    discriminator: float


@dataclass(frozen=True)
class EpochReport:
    epoch: int
    step: int
    seconds: float
    frames_per_second: float
    mean_losses: StepLosses
    val_mpjpe_mm: float | None
    best_val_mpjpe_mm: float | None


@dataclass(frozen=True)
class TrainResult:
    steps: int
    epochs_done: int
    seconds: float
    best_val_mpjpe_mm: float | None
    last_checkpoint: Path
    best_checkpoint: Path | None
    interrupted: bool
    skipped: tuple = ()  # model.library.SkippedFile of the training and validation folders


class Reporter(Protocol):
    def start(self, total_steps: int, first_step: int, info: str) -> None: ...
    def step(self, step: int, losses: StepLosses, frames_per_second: float) -> None: ...
    def epoch(self, report: EpochReport) -> None: ...
    def message(self, text: str) -> None: ...


class SilentReporter:
    def start(self, total_steps, first_step, info): pass
    def step(self, step, losses, frames_per_second): pass
    def epoch(self, report): pass
    def message(self, text): pass


def _distributed() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    return rank, world


def _native_bf16() -> bool:
    """Whether oneDNN runs bf16 natively here (AVX512-BF16 or AMX) rather than emulating it."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a build without oneDNN
        return False


def steps_per_epoch(library_frames: int, batch_size: int, processes: int = 1) -> int:
    """Steps in one epoch: about one pass over the library's frames with `batch_size` clips of
    the sampler's mean length per step on each of `processes`."""
    mean_frames = sum(SamplerConfig().clip_frames) / 2
    return max(1, math.ceil(library_frames / (batch_size * mean_frames * processes)))


SNAPSHOT_FOLDER = "snapshots"  # under the run's folder (`TrainConfig.snapshot_every`)


def sample_training_batch(sampler: Sampler, batch_size: int) -> tuple[Batch, Batch]:
    """One training step's samples: `batch_size` motion windows and, of the same length, the
    T-pose samples of the T-pose term (one per 8 clips, at least 2). The network sees both in
    one forward pass, so its BatchNorm statistics are those of the mixture
    (`model.weight_average.refresh_batch_norm` re-estimates them from the same mixture)."""
    batch = sampler.sample(batch_size)
    return batch, sampler.sample_tpose(max(2, batch_size // 8), frames=batch.uv.shape[1])


# The median of |N(0, 1)| in two dimensions (Rayleigh): the error angle of `estimated_up` is
# sigma times this at the median.
_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))


def estimated_up(up: torch.Tensor, median_error_deg: float, generator: torch.Generator) -> torch.Tensor:
    """Unit vectors `(B, 3)`: each true up `(B, 3)` turned by a random error about a random
    axis perpendicular to it, the angle Rayleigh-distributed with median `median_error_deg`
    (two independent Gaussian tilts, as pitch and roll errors are): what a gravity estimate
    would hand the network at inference."""
    up = nn.functional.normalize(up.float(), dim=-1)
    if median_error_deg <= 0:
        return up
    sigma = math.radians(median_error_deg) / _RAYLEIGH_MEDIAN
    tilt = torch.randn(up.shape, generator=generator) * sigma
    tilt = tilt - (tilt * up).sum(-1, keepdim=True) * up  # in the plane perpendicular to up
    angle = tilt.norm(dim=-1, keepdim=True)
    axis_dir = tilt / angle.clamp_min(1e-12)
    return nn.functional.normalize(up * torch.cos(angle) + axis_dir * torch.sin(angle), dim=-1)


def compute_feature_stats(net: MotioNet, sampler: Sampler, batches: int = 24, batch_size: int = 32) -> None:
    """Standardisation statistics of the input features over simulated detector output."""
    from .preprocess import feature_missing_mask, make_features

    feats, masks = [], []
    version, width = net.config.features, net.norm.mean.shape[0]
    for _ in range(batches):
        b = sampler.sample(batch_size)
        feats.append(make_features(b.uv, b.confidence, version, b.up).transpose(1, 2).reshape(-1, width))
        masks.append(feature_missing_mask(b.confidence, version).transpose(1, 2).reshape(-1, width))
    x = torch.cat(feats)
    present = ~torch.cat(masks)
    n = present.sum(0).clamp_min(1)
    mean = (x * present).sum(0) / n
    var = (((x - mean) ** 2) * present).sum(0) / n
    net.norm.mean.copy_(mean[:, None])
    net.norm.std.copy_(var.sqrt().clamp_min(1e-3)[:, None])


# What best_val_mpjpe_mm measures: every validation clip whole (`Trainer._make_val_batches`).
# Checkpoints without it scored 64 windows of 120 frames, a different number.
VAL_METRIC = "whole clips"


def val_mpjpe_mm(net: nn.Module, batches: Batch | Sequence[Batch]) -> float:
    """Root-relative MPJPE in mm with the predicted skeleton rescaled to the true stature, over
    every frame of `batches` (one batch, or a list of them such as one per whole clip: the
    frames are pooled, so a long clip weighs by its length)."""
    batches = [batches] if isinstance(batches, Batch) else list(batches)
    net.eval()
    total, frames = 0.0, 0
    with torch.no_grad():
        for batch in batches:
            bones, quats, _, _ = net(batch.uv, batch.confidence, batch.up)  # the true up: no estimate here
            ratio = torch.tensor([S.stature(t.numpy()) / S.stature(p.numpy()) for t, p in zip(batch.bones, bones)])
            joints = L.root_relative_positions(bones * ratio[:, None], quats)
            err = (joints - batch.positions).norm(dim=-1).mean(dim=-1)  # (B, T) skeleton units
            total += float((err * batch.metres_per_unit[:, None]).sum()) * 1000.0
            frames += err.numel()
    net.train()
    return total / max(frames, 1)


class Trainer:
    @staticmethod
    def sampler_config(config: TrainConfig) -> SamplerConfig:
        """The training samples' configuration: the default one, with the chosen cameras."""
        from . import camera as C

        cams = {"default": (C.CameraRanges(), None), "wide": (C.WIDE_CAMERAS, None),
                "mixed": (C.CameraRanges(), C.WIDE_CAMERAS), "high": (C.HIGH_CAMERAS, None)}
        if config.cameras not in cams:
            raise InputError(f"unknown training cameras {config.cameras!r} (use one of: {', '.join(cams)})")
        first, second = cams[config.cameras]
        from .detector_jitter import measured_jitter

        return SamplerConfig(camera=first, second_camera=second, upper_body_swap_probability=config.upper_body_swap,
                             jitter=measured_jitter(config.jitter),
                             smooth_window=config.smooth_window)

    def __init__(self, config: TrainConfig, reporter: Reporter | None = None,
                 library: MotionLibrary | None = None, val_library: MotionLibrary | None = None):
        if config.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {config.precision!r}")
        self.cfg = config
        self.out = Path(config.out)
        self.reporter = reporter or SilentReporter()
        self.rank, self.world = _distributed()
        if self.world > 1 and not torch.distributed.is_initialized():
            backend = "nccl" if torch.cuda.is_available() else "gloo"
            torch.distributed.init_process_group(backend)
        cache = Path(config.cache_dir) if config.cache_dir else None
        joint_map = read_joint_map(config.joint_map) if config.joint_map else None
        options = dict(fps=config.fps, cache_dir=cache, joint_map=joint_map, strict=config.strict)
        self.library = library or build_library([Path(p) for p in config.data], **options)
        self.val_library = val_library
        if self.val_library is None and config.val:
            self.val_library = build_library([Path(p) for p in config.val], **options)
        for lib in (self.library, self.val_library):
            for skip in (lib.skipped if lib is not None else ()):
                self.reporter.message(f"skipped {skip.path}: {skip.reason}")
        torch.manual_seed(config.seed + self.rank)
        random.seed(config.seed + self.rank)
        self.sampler = Sampler(self.library, self.sampler_config(config), seed=config.seed * 1000 + self.rank)
        self.net = MotioNet(config.network_config())
        self.disc = RotationDiscriminator(config.network_config())
        self.opt_g = torch.optim.Adam(self.net.parameters(), lr=config.lr, betas=(0.9, 0.999))
        # torch's AveragedModel keeps the average; use_buffers averages BatchNorm's running
        # statistics with the weights they belong to.
        self.ema = (torch.optim.swa_utils.AveragedModel(
            self.net, multi_avg_fn=torch.optim.swa_utils.get_ema_multi_avg_fn(config.ema), use_buffers=True)
            if config.ema > 0 else None)
        self.opt_d = torch.optim.Adam(self.disc.parameters(), lr=config.disc_lr, betas=(0.5, 0.999))
        self.steps_per_epoch = config.steps_per_epoch or steps_per_epoch(self.library.num_frames, config.batch_size,
                                                                         self.world)
        self.total_steps = self.steps_per_epoch * config.epochs
        self.step = 0
        self.clock = time.perf_counter  # replaceable, for tests of the time-driven schedule
        self.elapsed_before = 0.0  # training wall time of the segments before a resume, seconds
        self.elapsed = 0.0  # training wall time so far, updated after every step of a timed run
        self._segment_start: float | None = None
        self.best_val: float | None = None
        self.history: list[dict] = []
        self.val_batches = self._make_val_batches() if self.val_library is not None else None

    # ------------------------------------------------------------ state
    def _make_val_batches(self) -> list[Batch]:
        """Every validation clip whole, once: clean 2D, one seeded camera per clip, the
        performers' own skeletons. Whole clips, because a fixed-length window (it was 120
        frames) can only come from clips at least that long: on the shared validation split
        that left 4 of the 57 clips, none of the short squats and lie-downs that carry the
        error, to choose best.pt by."""
        cfg = SamplerConfig(own_skeleton_probability=1.0, bone_scale=(1.0, 1.0), mirror_probability=0.0,
                            smooth_window=self.cfg.smooth_window)
        sampler = Sampler(self.val_library, cfg, seed=12345)
        return [sampler.sample_clip(clip, clean=True) for clip in self.val_library.clips]

    def state(self) -> dict:
        return {
            "format": CK.FORMAT,
            "version": CK.VERSION,
            "network_config": self.cfg.network_config().to_dict(),
            "train_config": self.cfg.to_dict(),
            "model": self.inference_net().state_dict(),
            **({"model_train": self._module(self.net).state_dict(), "ema_updates": int(self.ema.n_averaged)}
               if self.ema is not None else {}),
            "disc": self._module(self.disc).state_dict(),
            "opt_g": self.opt_g.state_dict(),
            "opt_d": self.opt_d.state_dict(),
            "step": self.step,
            "elapsed_seconds": self._elapsed_now(),
            "world_size": self.world,
            "best_val_mpjpe_mm": self.best_val,
            "val_metric": VAL_METRIC,
            "history": self.history,
            "sampler": self.sampler.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "python_rng": list(random.getstate()[1]),
            "python_rng_pos": random.getstate()[2],
        }

    def load(self, obj: dict) -> None:
        self.net.load_state_dict(obj.get("model_train", obj["model"]))
        if self.ema is not None and "model_train" in obj:
            self.ema.module.load_state_dict(obj["model"])
            self.ema.n_averaged.fill_(int(obj["ema_updates"]))
        # (an average this run does not keep is dropped; one the file lacks starts from here)
        self.disc.load_state_dict(obj["disc"])
        self.opt_g.load_state_dict(obj["opt_g"])
        self.opt_d.load_state_dict(obj["opt_d"])
        self.step = int(obj["step"])
        # A best score from another validation measure cannot be compared with this one's.
        self.best_val = obj.get("best_val_mpjpe_mm") if obj.get("val_metric") == VAL_METRIC else None
        self.history = list(obj.get("history", []))
        # (files from before the time-driven schedule: the epochs' own wall times)
        self.elapsed_before = self.elapsed = float(obj.get("elapsed_seconds", sum(h["seconds"] for h in self.history)))
        self.sampler.load_state_dict(obj["sampler"])
        torch.set_rng_state(obj["torch_rng"])
        random.setstate((3, tuple(obj["python_rng"]), obj["python_rng_pos"]))
        if self.rank > 0:
            # Only rank 0's generators are saved. The other ranks must not continue from them
            # (they would draw the same samples as rank 0 and waste their compute), so they
            # reseed from (seed, rank, step): exact resume for rank 0, deterministic for the rest.
            derived = (self.cfg.seed * 1000 + self.rank) * 1_000_003 + self.step
            self.sampler = Sampler(self.library, self.sampler_config(self.cfg), seed=derived)
            torch.manual_seed(derived)
            random.seed(derived)

    @staticmethod
    def _module(m: nn.Module) -> nn.Module:
        return m.module if hasattr(m, "module") else m

    def inference_net(self) -> MotioNet:
        """The weights to evaluate and ship: the moving average once it has started, else the raw ones."""
        if self.ema is not None and int(self.ema.n_averaged) > 0:
            return self.ema.module
        return self._module(self.net)

    def save(self, name: str = "last.pt") -> Path:
        path = self.out / name
        if self.rank == 0:
            CK.save_atomic(self.state(), path)
        return path

    def save_snapshot(self) -> Path:
        """The inference network now (fp32, no optimiser or discriminator: ~4 % of a
        checkpoint) as OUT/snapshots/step_NNNNNNNN.pt."""
        path = self.out / SNAPSHOT_FOLDER / f"step_{self.step:08d}.pt"
        if self.rank == 0:
            CK.export_weights({"network_config": self.cfg.network_config().to_dict(), "train_config": self.cfg.to_dict(),
                               "model": self.inference_net().state_dict()}, path, half=False,
                              metadata={"step": self.step, "elapsed_seconds": self._elapsed_now()})
        return path

    def resume(self) -> bool:
        path = self.out / "last.pt"
        if not path.exists():
            return False
        obj = CK.load_dict(path, expected=(CK.FORMAT,))
        try:
            stored = NetworkConfig(**{"features": 1, **obj["network_config"]})  # older files lack newer fields
        except (TypeError, ValueError) as exc:  # a field this version does not know, or a bad value
            raise InputError(f"checkpoint has an unknown network configuration ({exc})", path) from exc
        if stored.to_dict() != self.cfg.network_config().to_dict():
            raise InputError("checkpoint was trained with a different network configuration", path)
        self.load(obj)
        return True

    def initialise_from(self, path: Path) -> None:
        """Warm start from another run's network: every tensor of the file must fit this
        network (same width, preprocessing and feature statistics), and this network may have
        more E_Q stages than the file. Those new stages start with BatchNorm scales of zero, so
        they add nothing at first and the grown network computes exactly what the file's did
        (a zero-initialised residual branch). A file of feature version 2 may start a network
        of version 3, which reads the camera's up too (`network.with_appended_features`: zero
        weights on it at first). A checkpoint's discriminator is taken too."""
        obj = CK.load_dict(path)
        source = {k: v.float() if v.is_floating_point() else v for k, v in obj["model"].items()}
        source_features = int({"features": 1, **obj.get("network_config", {})}["features"])
        if source_features == 2 and self.cfg.features == 3:  # the same network, now also reading the camera's up
            source = with_appended_features(source, 2, 3)
        own = self.net.state_dict()
        wrong = [k for k, v in source.items() if k not in own or own[k].shape != v.shape]
        if wrong:
            raise InputError(f"cannot start from this network: {len(wrong)} tensors do not fit, e.g. {wrong[0]} "
                             "(width, preprocessing or stage count differ)", path)
        new = [k for k in own if k not in source]
        if any(not k.startswith("rotation.stages.") for k in new):
            raise InputError(f"cannot start from this network: it lacks {new[0]}", path)
        self.net.load_state_dict({**own, **source})
        with torch.no_grad():
            for i, branches in enumerate(self.net.rotation.stages):
                if any(k.startswith(f"rotation.stages.{i}.") for k in new):
                    for block in branches:
                        block[1].weight.zero_()  # the block's BatchNorm
                        block[1].bias.zero_()
        disc = obj.get("disc")
        if disc is not None and all(k in self.disc.state_dict() and self.disc.state_dict()[k].shape == v.shape for k, v in disc.items()):
            self.disc.load_state_dict(disc)
        self.reporter.message(f"starting from {path} ({len(new)} new tensors)")

    # ------------------------------------------------------------ steps
    def _lr(self) -> float:
        progress = self.step / max(1, self.total_steps)
        if self.cfg.minutes is not None:
            progress = max(progress, self.elapsed / (60.0 * self.cfg.minutes))
        progress = min(1.0, progress)
        # Never above the starting rate: a fine-tune started below lr_final decays from there too.
        lo, hi = min(self.cfg.lr_final, self.cfg.lr), self.cfg.lr
        return lo + 0.5 * (hi - lo) * (1 + math.cos(math.pi * progress))

    def _autocast(self) -> contextlib.AbstractContextManager:
        if self.cfg.precision == "bf16":
            return torch.autocast("cpu", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _scores_for_generator(self, quats: torch.Tensor) -> torch.Tensor:
        """D's scores of the generated rotations, differentiable in `quats` only: D's step
        computes its own gradients, so taking them here too (and all-reducing them under
        DistributedDataParallel) would be thrown away. Saves about a third of D's backward."""
        disc = self._module(self.disc)
        frozen = {name: p.detach() for name, p in disc.named_parameters()}
        return torch.func.functional_call(disc, frozen, (quats,))

    def _gravity_input(self, up: torch.Tensor) -> torch.Tensor | None:
        """What a gravity-reading network (feature version 3) is handed for the batch's true
        up `(B, 3)`: `estimated_up`, drawn from the sampler's generator (so a resume repeats
        it); None for other networks."""
        if not reads_gravity(self.cfg.features):
            return None
        return estimated_up(up, self.cfg.gravity_input_error_deg, self.sampler.generator)

    def train_step(self) -> StepLosses:
        w = self.cfg.weights
        batch, tpose = sample_training_batch(self.sampler, self.cfg.batch_size)
        for group in self.opt_g.param_groups:
            group["lr"] = self._lr()

        # One forward pass over motion and T-pose samples together: DistributedDataParallel
        # expects exactly one forward per backward.
        n = self.cfg.batch_size
        with self._autocast():
            bones, quats, depth, logits = self.net(torch.cat([batch.uv, tpose.uv]), torch.cat([batch.confidence, tpose.confidence]),
                                                   self._gravity_input(torch.cat([batch.up, tpose.up])))
        # (fp32 even under bf16 autocast: the heads run in fp32, `network.in_fp32`)
        tq = quats[n:]
        bones, quats, depth, logits = bones[:n], quats[:n], depth[:n], logits[:n]
        with self._autocast():
            fake_scores = self._scores_for_generator(quats).float()
        # Positions from the true skeleton: the pose terms judge rotations, E_S has its own term.
        positions = L.root_relative_positions(batch.bones, quats)
        terms = {
            "position": L.position_loss(positions, batch.positions, w.end_effector),
            "skeleton": (bones - batch.bones).abs().mean(),
            "adversarial": L.lsgan_generator(fake_scores),
            "tpose": L.tpose_loss(tq),
            "root": L.depth_loss(depth, batch.depth),
            "foot_velocity": L.foot_velocity_loss(batch, positions, depth),
            "contact": L.contact_loss(logits, batch.contacts),
            "rotation": L.rotation_loss(quats, batch.quats),
        }
        total = (terms["position"] + w.skeleton * terms["skeleton"] + w.adversarial * terms["adversarial"]
                 + w.tpose * terms["tpose"] + w.root * terms["root"] + w.foot_velocity * terms["foot_velocity"]
                 + w.contact * terms["contact"] + w.rotation * terms["rotation"])
        self.opt_g.zero_grad(set_to_none=True)
        total.backward()
        nn.utils.clip_grad_norm_(self.net.parameters(), 5.0)
        self.opt_g.step()
        if self.ema is not None:
            self.ema.update_parameters(self._module(self.net))

        with self._autocast():
            scores = self.disc(torch.cat([batch.quats, quats.detach()])).float()
        d_loss = L.lsgan_discriminator(scores[:n], scores[n:])
        self.opt_d.zero_grad(set_to_none=True)
        d_loss.backward()
        self.opt_d.step()
        self.step += 1
        return StepLosses(total=float(total.detach()), discriminator=float(d_loss.detach()),
                          **{k: float(v.detach()) for k, v in terms.items()})

    def fit(self, resume: bool = False) -> TrainResult:
        torch.backends.cudnn.benchmark = False
        resumed = self.resume() if resume else False
        if not resumed and self.cfg.init_from:
            self.initialise_from(Path(self.cfg.init_from))
        elif not resumed:
            compute_feature_stats(self.net, self.sampler)
        if self.world > 1:
            self.net = nn.parallel.DistributedDataParallel(self.net)
            self.disc = nn.parallel.DistributedDataParallel(self.disc)
        self.net.train()
        info = (f"{len(self.library.clips)} clips, {self.library.num_frames} frames, "
                f"{len(self.library.skeleton_bank())} real skeletons; {self.steps_per_epoch} steps/epoch"
                + (f"; resumed at step {self.step}" if resumed else ""))
        if self.cfg.precision == "bf16" and not _native_bf16():
            self.reporter.message("warning: this CPU has no native bf16 arithmetic; --precision bf16 may be slower than fp32")
        if self.cfg.minutes is not None:
            self.reporter.message(f"learning rate anneals over {self.cfg.minutes:g} min of training "
                                  f"({self.elapsed / 60:.1f} done) or {self.cfg.epochs} epochs, whichever ends first")
        self.reporter.start(self.total_steps, self.step, info)
        start = time.perf_counter()
        self._segment_start = self.clock()
        timed = self.cfg.minutes is not None or self.cfg.max_minutes is not None
        interrupted = False
        epoch_losses: list[StepLosses] = []
        epoch_start, epoch_frames = time.perf_counter(), 0
        try:
            while self.step < self.total_steps:
                t0 = time.perf_counter()
                losses = self.train_step()
                dt = time.perf_counter() - t0
                frames = self.cfg.batch_size * self.sampler_last_frames() * self.world
                epoch_frames += frames
                epoch_losses.append(losses)
                self.reporter.step(self.step, losses, frames / max(dt, 1e-9))
                if timed:
                    self.elapsed = self._shared_elapsed()
                if self.step % self.cfg.checkpoint_every == 0:
                    self.save()
                if self.cfg.snapshot_every and self.step % self.cfg.snapshot_every == 0:
                    self.save_snapshot()
                if self.step % self.steps_per_epoch == 0:
                    schedule_done = self.step >= self.total_steps or self._minutes_spent()
                    self._end_epoch(epoch_losses, time.perf_counter() - epoch_start, epoch_frames, schedule_done)
                    epoch_losses, epoch_start, epoch_frames = [], time.perf_counter(), 0
                    if schedule_done:
                        if self.step < self.total_steps:
                            self.reporter.message(f"{self.cfg.minutes:g} min of training reached: the schedule has ended")
                        break
                if self.cfg.max_minutes is not None and self.elapsed - self.elapsed_before > 60 * self.cfg.max_minutes:
                    self.reporter.message(f"time budget of {self.cfg.max_minutes:g} min reached")
                    break
        except KeyboardInterrupt:
            interrupted = True
            self.save()
            raise
        finally:
            if not interrupted:
                self.save()
        best = self.out / "best.pt"
        skipped = self.library.skipped + (self.val_library.skipped if self.val_library is not None else ())
        return TrainResult(self.step, self.step // self.steps_per_epoch, time.perf_counter() - start,
                           self.best_val, self.out / "last.pt", best if best.exists() else None, False, skipped)

    def _elapsed_now(self) -> float:
        """Training wall time in seconds: earlier segments plus this one (this process's clock)."""
        if self._segment_start is None:
            return self.elapsed_before
        return self.elapsed_before + self.clock() - self._segment_start

    def _shared_elapsed(self) -> float:
        """`_elapsed_now` by rank 0's clock on every rank under torchrun: ranks that disagreed
        would use different learning rates, or stop a step apart and leave the others waiting
        in an all-reduce."""
        seconds = self._elapsed_now()
        if self.world == 1:
            return seconds
        device = "cuda" if torch.distributed.get_backend() == "nccl" else "cpu"  # nccl moves GPU tensors only
        shared = torch.tensor([seconds], dtype=torch.float64, device=device)
        torch.distributed.broadcast(shared, src=0)
        return float(shared.item())

    def _minutes_spent(self) -> bool:
        return self.cfg.minutes is not None and self.elapsed >= 60.0 * self.cfg.minutes

    def sampler_last_frames(self) -> int:
        return int(self.sampler.last_frames)

    def _end_epoch(self, losses: list[StepLosses], seconds: float, frames: int, final: bool) -> None:
        epoch = self.step // self.steps_per_epoch
        mean = StepLosses(**{f.name: float(np.mean([getattr(l, f.name) for l in losses])) for f in fields(StepLosses)})
        val = None
        if self.val_batches is not None and (epoch % self.cfg.val_every == 0 or final):
            val = val_mpjpe_mm(self.inference_net(), self.val_batches)
            if self.best_val is None or val < self.best_val:
                self.best_val = val
                self.save("best.pt")
        self.history.append({"epoch": epoch, "step": self.step, "seconds": seconds, "frames": frames,
                             "position": mean.position, "val_mpjpe_mm": val})
        self.reporter.epoch(EpochReport(epoch, self.step, seconds, frames / max(seconds, 1e-9), mean, val, self.best_val))
