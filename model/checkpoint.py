"""Checkpoints: atomic saves that survive being killed, loads that treat a checkpoint as data
(`weights_only=True`: no pickled code runs), and the small inference-only weights we ship.

A training checkpoint holds the network and discriminator weights (the feature statistics are
buffers inside the network), both optimisers, the step/epoch counters, every RNG state and the
full configuration, so `--resume` continues exactly.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from .atomic import atomic_path, ctrl_c_deferred
from .errors import InputError
from .network import MotioNet, NetworkConfig

FORMAT = "motionet-checkpoint"
WEIGHTS_FORMAT = "motionet-weights"
VERSION = 1


def save_atomic(obj: dict, path: Path) -> None:
    """torch.save to a temp file in the same folder, fsync, then rename over `path`
    (`atomic.atomic_path`); a Ctrl-C meanwhile is raised once the file is in place
    (`atomic.ctrl_c_deferred`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with ctrl_c_deferred(), atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())


def load_dict(path: Path, expected: tuple[str, ...] = (FORMAT, WEIGHTS_FORMAT)) -> dict:
    """Load a checkpoint or weights file as plain data; any problem is an InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError("checkpoint file not found", path)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds for corrupt or foreign files
        first = (str(exc).splitlines() or [""])[0][:120]  # some carry no message (an empty file)
        raise InputError(f"not a readable motionet checkpoint ({type(exc).__name__}: {first})", path) from None
    if not isinstance(obj, dict) or obj.get("format") not in expected:
        raise InputError("not a motionet checkpoint (missing or wrong 'format' field)", path)
    version = obj.get("version", -1)
    if not isinstance(version, int) or isinstance(version, bool):
        raise InputError(f"not a motionet checkpoint (version {version!r} is not a number)", path)
    if version > VERSION:
        raise InputError(f"checkpoint version {obj.get('version')} is newer than this motionet understands", path)
    return obj


def network_from_dict(obj: dict, path: Path | None = None) -> MotioNet:
    """Build the network described by a checkpoint/weights dict and load its weights."""
    try:
        # Checkpoints written before the preprocessing had versions used version 1.
        cfg = NetworkConfig(**{"features": 1, **obj["network_config"]})
        net = MotioNet(cfg)
        state = {k: v.float() if v.is_floating_point() else v for k, v in obj["model"].items()}
        net.load_state_dict(state)
    except (KeyError, TypeError, RuntimeError, ValueError, AttributeError) as exc:  # Attribute: non-tensors
        first = (str(exc).splitlines() or [""])[0][:120]
        raise InputError(f"checkpoint does not match the motionet network ({type(exc).__name__}: {first})", path) from None
    bad = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:  # would only surface later as NaN motion, far from the file at fault
        raise InputError(f"checkpoint weights contain NaN or Inf ({bad[0]})", path)
    net.eval()
    return net


def export_weights(checkpoint: dict, path: Path, half: bool = True, metadata: dict | None = None) -> None:
    """Write the inference-only weights (network + config + metadata), fp16 by default."""
    state = {k: (v.half() if half and v.is_floating_point() and not k.startswith("norm.") else v)
             for k, v in checkpoint["model"].items()}
    save_atomic(
        {
            "format": WEIGHTS_FORMAT,
            "version": VERSION,
            "network_config": checkpoint["network_config"],
            "train_config": checkpoint.get("train_config", {}),
            "model": state,
            "metadata": metadata or {},
        },
        path,
    )
