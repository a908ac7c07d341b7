"""`motionet train` under torchrun: two CPU processes (gloo) on a tiny BVH set written here."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from model import checkpoint as CK
from model.motion import Motion
from model.synthetic import walking_library
from motionet_cli.export import write_bvh


def write_tiny_mocap(folder: Path, clips: int = 2, frames: int = 90) -> None:
    """A few synthetic walking clips as BVH files (what a user's mocap folder would hold)."""
    folder.mkdir(parents=True, exist_ok=True)
    for clip in walking_library(clips, frames, seed=7).clips:
        motion = Motion(bones=clip.bones.astype(np.float64), rotations=clip.rotations.astype(np.float64),
                        root_positions=clip.root_positions.astype(np.float64),
                        contacts=clip.contacts.astype(np.float64), fps=30.0)
        write_bvh(motion, folder / f"{clip.name}.bvh")


def run_torchrun_train(tmp_path: Path, *options: str) -> tuple[subprocess.CompletedProcess, Path]:
    """`torchrun --nproc_per_node 2 motionet train` on tiny mocap with a tiny network."""
    torchrun = shutil.which("torchrun", path=os.path.dirname(sys.executable)) or shutil.which("torchrun")
    if torchrun is None:
        pytest.skip("torchrun is not installed")
    data = tmp_path / "mocap"
    write_tiny_mocap(data)
    out = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [torchrun, "--standalone", "--nproc_per_node", "2", "-m", "motionet_cli.app", "train",
           "--data", str(data), "--val", str(data), "--out", str(out), "--channels", "8", "--stages", "1",
           "--batch-size", "2", "--steps-per-epoch", "2", "--quiet", *options]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240), out


@pytest.mark.slow
def test_torchrun_two_cpu_processes(tmp_path):
    proc, out = run_torchrun_train(tmp_path, "--epochs", "2", "--checkpoint-every", "1", "--val-every", "1")
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = CK.load_dict(out / "last.pt")
    assert ckpt["world_size"] == 2
    assert ckpt["step"] == 4
    assert all(torch.isfinite(v).all() for v in ckpt["model"].values() if v.is_floating_point())
    net = CK.network_from_dict(ckpt)  # loads into a plain (non-DDP) network
    assert net is not None
    # --resume under torchrun continues from the step saved by rank 0
    proc, out = run_torchrun_train(tmp_path, "--epochs", "3", "--val-every", "1", "--resume")
    assert proc.returncode == 0, proc.stderr[-3000:]
    resumed = CK.load_dict(out / "last.pt")
    assert resumed["step"] == 6 and len(resumed["history"]) == 3


@pytest.mark.slow
def test_torchrun_time_budget_stops_every_rank_at_the_same_step(tmp_path):
    """--max-minutes under torchrun: rank 0's clock decides for all ranks (a rank that stopped
    one step earlier would leave the other waiting in an all-reduce until the timeout)."""
    proc, out = run_torchrun_train(tmp_path, "--epochs", "1000", "--val-every", "1000", "--max-minutes", "0.05")
    assert proc.returncode == 0, proc.stderr[-3000:]
    ckpt = CK.load_dict(out / "last.pt")
    assert 1 <= ckpt["step"] < 2000  # stopped by the budget, not by the epoch count
