"""One network from several points of one training: the mean of their weights.

Checkpoints taken along a training run (or along runs continued from one another) lie in one
basin of the loss. Their mean usually sits nearer its floor than any one of them: stochastic
weight averaging (Izmailov et al., "Averaging Weights Leads to Wider Optima and Better
Generalization", UAI 2018) and "model soups" (Wortsman et al., ICML 2022). The EMA that
`model.train` keeps (`--ema`) already averages over about a thousand steps; this averages over
hours, at no cost at inference (the result is one network of the same size).

BatchNorm's running statistics are averaged like the weights. The averaged network's own
statistics can differ from that mean, so `refresh_batch_norm` re-estimates them from training
samples (torch's `swa_utils.update_bn`, the reference implementation, does the pass).

    python -m model.weight_average --out weights/motionet_default.pt A.pt B.pt ... \
        [--refresh-bn --data ../shared/data/mocap/train --cache cache/mocap]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import torch
from torch import nn
from torch.optim.swa_utils import update_bn

from . import checkpoint as CK
from .errors import InputError
from .library import SHARED_MOCAP, build_library
from .network import MotioNet
from .sampler import Sampler, SamplerConfig
from .train import SNAPSHOT_FOLDER, sample_training_batch


def average_weights(paths: Sequence[Path]) -> dict:
    """The weights dict (`checkpoint.WEIGHTS_FORMAT`, fp32) whose every floating tensor is the
    mean of the files' (`model`, the EMA network where a checkpoint has one). Integer tensors
    (BatchNorm's batch counters) are taken from the first file. Every file must describe the
    same network (configuration, tensor names and shapes); otherwise an `InputError` names the
    file that differs."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("average_weights needs at least one file")
    first = CK.load_dict(paths[0])
    states = [{k: v.float() if v.is_floating_point() else v for k, v in first["model"].items()}]
    for path in paths[1:]:
        obj = CK.load_dict(path)
        if obj["network_config"] != first["network_config"]:
            raise InputError("cannot average: another network configuration than "
                             f"{paths[0].name}'s ({obj['network_config']} against {first['network_config']})", path)
        state = obj["model"]
        wrong = sorted(set(state) ^ set(states[0])) or [k for k in state if state[k].shape != states[0][k].shape]
        if wrong:
            raise InputError(f"cannot average: tensor {wrong[0]} differs from {paths[0].name}'s", path)
        states.append({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
    mean = {k: (torch.stack([s[k] for s in states]).mean(0) if v.is_floating_point() else v.clone())
            for k, v in states[0].items()}
    return {
        "format": CK.WEIGHTS_FORMAT,
        "version": CK.VERSION,
        "network_config": first["network_config"],
        "train_config": first.get("train_config", {}),
        "model": mean,
        "metadata": {"averaged_from": [str(p) for p in paths]},
    }


class _OnInputs(nn.Module):
    """`update_bn` calls `model(input)` with one argument (and would unpack a tuple); this
    calls the network on a dict of its two inputs."""

    def __init__(self, net: MotioNet):
        super().__init__()
        self.net = net

    def forward(self, inputs: dict):
        return self.net(inputs["uv"], inputs["confidence"], inputs.get("up"))


def refresh_batch_norm(net: MotioNet, inputs: Sequence[tuple[torch.Tensor, ...]]) -> MotioNet:
    """Re-estimate every BatchNorm's running mean and variance of `net` from `inputs`, pairs of
    (uv `(B, T, 17, 2)`, confidence `(B, T, 17)`), or triples with the camera's up `(B, 3)` for
    a network that reads it, as a cumulative average over all of them, and
    return `net` in eval mode. Weights are not touched. The inputs must be what training fed
    the network (`model.train.sample_training_batch`: motion and T-pose samples in one pass);
    statistics of motion alone differ by up to 40 % in a layer's variance, and a network given
    them is far worse (132 mm MPJPE against 42 on validation)."""
    with torch.no_grad():
        update_bn([{"uv": item[0], "confidence": item[1], "up": item[2] if len(item) > 2 else None}
                   for item in inputs], _OnInputs(net))
    return net.eval()


def training_inputs(sampler: Sampler, batches: int, batch_size: int = 16) -> list[tuple[torch.Tensor, ...]]:
    """`batches` network inputs (uv, confidence, the true camera up) drawn as training draws
    them (`sample_training_batch`)."""
    out = []
    for _ in range(batches):
        batch, tpose = sample_training_batch(sampler, batch_size)
        out.append((torch.cat([batch.uv, tpose.uv]), torch.cat([batch.confidence, tpose.confidence]),
                    torch.cat([batch.up, tpose.up])))
    return out


def averaged_network(paths: Sequence[Path], sampler: Sampler, batches: int = 64, batch_size: int = 16) -> dict:
    """`average_weights(paths)` with its BatchNorm statistics refreshed on `batches` training
    inputs of `batch_size` clips from `sampler` (`model.sampler.Sampler` over the training
    library): the weights dict to export."""
    obj = average_weights(paths)
    net = CK.network_from_dict(obj)
    refresh_batch_norm(net, training_inputs(sampler, batches, batch_size))
    obj["model"] = net.state_dict()
    obj["metadata"]["batch_norm_refreshed_on"] = {"batches": batches, "clips_per_batch": batch_size}
    return obj


def run_snapshots(run: Path) -> list[Path]:
    """A run's snapshots (`TrainConfig.snapshot_every`), oldest first."""
    return sorted((Path(run) / SNAPSHOT_FOLDER).glob("step_*.pt"))


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Average the weights of checkpoints of one training into one weights file.")
    ap.add_argument("inputs", type=Path, nargs="+", help="checkpoints or weights files of one network configuration")
    ap.add_argument("--out", type=Path, required=True, help="weights file to write (fp16, as motionet train --export)")
    ap.add_argument("--refresh-bn", action="store_true", help="re-estimate BatchNorm statistics on training samples")
    ap.add_argument("--data", type=Path, action="append", default=None, help="training mocap for --refresh-bn (repeatable)")
    ap.add_argument("--cache", type=Path, default=None, help="cache of parsed clips")
    ap.add_argument("--batches", type=int, default=64, help="training batches of 16 clips for --refresh-bn")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    try:
        _average_to_file(a)
    except InputError as exc:
        raise SystemExit(f"motionet: {exc}") from None


def _average_to_file(a: argparse.Namespace) -> None:
    if a.refresh_bn:
        # the training samples' defaults (the default cameras, detector noise, short clips)
        sampler = Sampler(build_library(a.data or [SHARED_MOCAP / "train"], cache_dir=a.cache), SamplerConfig(), seed=a.seed)
        obj = averaged_network(a.inputs, sampler, a.batches)
        obj["metadata"]["batch_norm_refreshed_on"]["sampler"] = f"default, seed {a.seed}"
    else:
        obj = average_weights(a.inputs)
    CK.export_weights(obj, a.out, metadata=obj["metadata"])
    print(f"wrote {a.out}: the mean of {len(a.inputs)} networks")


if __name__ == "__main__":
    main()
