"""`motionet train` under torchrun: two CPU processes (gloo) on a tiny BVH set written here."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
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


def train_with_processes(tmp_path: Path, data: Path, *options: str, **popen) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "motionet_cli.app", "train", "--processes", "2", "--data", str(data),
           "--val", str(data), "--out", str(tmp_path / "run"), "--channels", "8", "--stages", "1",
           "--batch-size", "2", "--steps-per-epoch", "2", *options]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)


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


def test_processes_option_relaunches_the_same_options_under_the_launcher(tmp_path, monkeypatch, capsys):
    """`--processes 2` reruns this very call as the workers of a distributed run, one thread per
    process: every option the user gave is passed on, --processes itself is not."""
    from motionet_cli.app import main
    from motionet_cli.commands import train as train_command

    launched = []
    monkeypatch.setattr(train_command, "run_relaunched", lambda cmd, n: launched.append((cmd, n)))
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    data = tmp_path / "mocap"
    data.mkdir()
    code = main(["train", "--data", str(data), "--data", str(tmp_path / "more"), "--out", str(tmp_path / "run"),
                 "--processes", "2", "--epochs", "3", "--lr", "0.0003", "--dilations", "1,3", "--resume",
                 "--threads", "2", "--quiet"])
    assert code == 0, capsys.readouterr().err
    ((cmd, processes),) = launched
    assert processes == 2 and cmd[:3] == [sys.executable, "-m", "motionet_cli.app"]
    args = cmd[3:]
    assert args[0] == "train" and "--processes" not in args
    pairs = {(a, b) for a, b in zip(args, args[1:])}
    assert {("--data", str(data)), ("--data", str(tmp_path / "more")), ("--out", str(tmp_path / "run")),
            ("--epochs", "3"), ("--lr", "0.0003"), ("--dilations", "1,3")} <= pairs
    assert "--resume" in args and "--quiet" in args and "--init-from" not in args
    assert args.count("--threads") == 1 and args[args.index("--threads") + 1] == "1"


@pytest.mark.slow
def test_processes_option_trains_with_two_cpu_processes(tmp_path):
    data = tmp_path / "mocap"
    write_tiny_mocap(data)
    proc = train_with_processes(tmp_path, data, "--epochs", "2", "--quiet")
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err[-3000:]
    ckpt = CK.load_dict(tmp_path / "run" / "last.pt")
    assert ckpt["world_size"] == 2 and ckpt["step"] == 4
    assert ckpt["train_config"]["epochs"] == 2


@pytest.mark.slow
def test_processes_option_bad_mocap_is_one_error_line_not_one_per_process(tmp_path):
    data = tmp_path / "mocap"
    data.mkdir()
    (data / "broken.bvh").write_text("this is not a BVH file\n")
    proc = train_with_processes(tmp_path, data, "--epochs", "1")
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("motionet: error: ") and "broken.bvh" in lines[0], err
    assert not (tmp_path / "run" / "last.pt").exists()


@pytest.mark.slow
def test_processes_option_ctrl_c_saves_a_checkpoint_and_exits_130(tmp_path):
    """Ctrl-C in a terminal reaches the whole process group: the launcher and both workers."""
    import signal

    from test_reliability_support import default_sigint

    data = tmp_path / "mocap"
    write_tiny_mocap(data)
    proc = train_with_processes(tmp_path, data, "--epochs", "100000", "--checkpoint-every", "1", "--val-every", "1000",
                                "--quiet", start_new_session=True, preexec_fn=default_sigint)
    last = tmp_path / "run" / "last.pt"
    deadline = time.monotonic() + 180
    while not last.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert last.exists(), proc.communicate(timeout=60)[1]
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.count("interrupted; checkpoint saved") == 1, err
    ckpt = CK.load_dict(last)
    assert ckpt["world_size"] == 2 and ckpt["step"] >= 1
