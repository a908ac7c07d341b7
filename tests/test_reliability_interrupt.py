"""Interrupted runs and determinism, with real processes and real signals.

- `motionet keypoints` (real loader, a tiny random network, real post-processing and BVH
  export) is killed with SIGINT and SIGKILL at random moments: the requested output is never
  there half-written (absent, or byte-identical to an undisturbed run), SIGINT leaves no
  staging debris, and a re-run gives the same bytes.
- Kills aimed at the worst moment, while the outputs are being written, and during video
  decoding (`motionet video` on a real MP4, with a slow fake detector).
- Two undisturbed runs give byte-identical BVH files (determinism).
- `motionet train` on a tiny mocap folder is SIGKILLed repeatedly and resumed: every
  checkpoint on disk loads at every moment, each resume starts at the step of the last
  checkpoint, and the finished run equals an uninterrupted one weight for weight.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from test_reliability_support import default_sigint
import pytest
import torch
from test_cli_fakes import make_tiny_weights, write_openpose_folder

from model import checkpoint as CK

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
ENV = dict(os.environ, COLUMNS="250", PYTHONPATH=os.pathsep.join([str(REPO), str(TESTS)]))
CLI = [sys.executable, "-m", "motionet_cli.app"]


def keypoints_cmd(folder: Path, out: Path, weights: Path) -> list[str]:
    return CLI + ["keypoints", str(folder), "-o", str(out), "--fps", "30", "--weights", str(weights), "--threads", "1"]


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """Tiny weights, a 20-frame OpenPose folder and the reference BVH of an undisturbed run
    (with its wall time, to aim the random kills)."""
    d = tmp_path_factory.mktemp("interrupt")
    weights = make_tiny_weights(d / "tiny.pt")
    folder = write_openpose_folder(d / "walk_kp", 20)
    ref = d / "reference.bvh"
    t0 = time.perf_counter()
    proc = subprocess.run(keypoints_cmd(folder, ref, weights), check=False, capture_output=True, text=True, env=ENV, timeout=300)
    seconds = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr
    return {"dir": d, "weights": weights, "folder": folder, "reference": ref.read_bytes(), "seconds": seconds}


def test_two_runs_give_byte_identical_bvh(setup, tmp_path):
    out = tmp_path / "again.bvh"
    proc = subprocess.run(keypoints_cmd(setup["folder"], out, setup["weights"]), check=False, capture_output=True, text=True,
                          env=ENV, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes() == setup["reference"]
    assert b"nan" not in out.read_bytes().lower()


def _wait(proc: subprocess.Popen, timeout: float = 120) -> tuple[int, str]:
    _, err = proc.communicate(timeout=timeout)
    return proc.returncode, err


def _signal_when_ready(proc: subprocess.Popen, sig: int) -> tuple[int, str]:
    """Send `sig` once the child prints READY on stderr; its exit code and whole stderr."""
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if line.strip() == "READY":
            break
    proc.send_signal(sig)
    code, rest = _wait(proc)
    return code, "".join(lines) + rest


@pytest.mark.slow
def test_random_kills_leave_no_partial_output_and_rerun_is_identical(setup, tmp_path):
    rng = random.Random(1234)
    out = tmp_path / "walk.bvh"
    outcomes = []
    for k in range(8):
        sig = signal.SIGINT if k % 2 == 0 else signal.SIGKILL
        delay = rng.uniform(0.05, 1.1 * setup["seconds"])
        proc = subprocess.Popen(preexec_fn=default_sigint, args=keypoints_cmd(setup["folder"], out, setup["weights"]), stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True, env=ENV)
        time.sleep(delay)
        proc.send_signal(sig)
        code, err = _wait(proc)
        finished = out.exists()  # it finished before the signal, or the signal came after the rename
        if finished:
            assert out.read_bytes() == setup["reference"], (sig, delay, code)
            out.unlink()
        debris = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
        if sig == signal.SIGINT:
            assert debris == [], (delay, debris)  # Ctrl-C cleans its staging folder
            # Inside main() the CLI reports it in one line. Known limit: a Ctrl-C in the first
            # ~0.5 s, while Python is still importing the CLI, shows Python's own traceback
            # (exit -2); nothing has been written by then.
            # A signal after the output is in place may land while the interpreter shuts down,
            # when Python has put back the default handler (exit -2): the work is complete then.
            if "loading the network" in err and code != 0 and not (finished and code == -signal.SIGINT):
                assert code == 130 and err.strip().splitlines()[-1] == "motionet: interrupted", err
                assert "Traceback" not in err
            else:
                assert code in (0, 130, -signal.SIGINT), err
        outcomes.append((sig.name, round(delay, 2), code, debris))
        for p in tmp_path.iterdir():  # SIGKILL cannot clean up: remove its hidden staging folder
            if p.name.startswith("."):
                shutil.rmtree(p)
    proc = subprocess.run(keypoints_cmd(setup["folder"], out, setup["weights"]), check=False, capture_output=True, text=True,
                          env=ENV, timeout=300)
    assert proc.returncode == 0, (proc.stderr, outcomes)
    assert out.read_bytes() == setup["reference"], outcomes
    print("kills (signal, delay s, exit code, leftovers):", outcomes)


def _child_script(body: str) -> list[str]:
    return [sys.executable, "-c", body]


SLOW_EXPORT_CHILD = """
import sys, time
from motionet_cli import app as A
import motionet_cli.export as E
real = E.export_motion
def slow_export(motion, path, units="cm", **kwargs):
    real(motion, path, units=units, **kwargs)          # the file is complete in the staging folder ...
    sys.stderr.write("READY\\n"); sys.stderr.flush()
    time.sleep(60)                           # ... and the kill comes before the rename
E.export_motion = slow_export
sys.exit(A.main(sys.argv[1:]))
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_kill_while_writing_outputs(setup, tmp_path, sig):
    outs = [tmp_path / "walk.bvh", tmp_path / "walk.npz"]
    args = keypoints_cmd(setup["folder"], outs[0], setup["weights"])[3:] + ["-o", str(outs[1])]
    proc = subprocess.Popen(preexec_fn=default_sigint, args=_child_script(SLOW_EXPORT_CHILD) + args, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=ENV, cwd=REPO)
    code, err = _signal_when_ready(proc, sig)
    assert not any(o.exists() for o in outs), err
    assert not (tmp_path / "walk.json").exists()  # the NPZ's sidecar neither
    leftovers = [p.name for p in tmp_path.iterdir()]
    if sig == signal.SIGINT:
        assert code == 130 and err.strip().splitlines()[-1] == "motionet: interrupted", err
        assert leftovers == [], leftovers
    else:
        assert code == -signal.SIGKILL
        # Only hidden staging folders can remain after SIGKILL, never a file under an output name.
        assert all(n.startswith(".walk.") and n.endswith(".partial") for n in leftovers), leftovers


SLOW_DETECTOR_CHILD = """
import sys, time
from motionet_cli import app as A, pipeline as P
sys.path.insert(0, {tests!r})
from test_cli_fakes import FakePredictor, fake_keypoints
class SlowDetector:
    name = "slow"
    def detect(self, frames, info, progress=None):
        n = 0
        for n, frame in enumerate(frames, start=1):
            assert frame.shape == (info.height, info.width, 3)
            if n == 3:
                sys.stderr.write("READY\\n"); sys.stderr.flush()
            time.sleep(0.2)
        return fake_keypoints(n, fps=info.fps, size=(info.width, info.height))
P.make_detector = lambda options: SlowDetector()
P.load_predictor = lambda weights, refine=True, high_view=None: FakePredictor()
sys.exit(A.main(sys.argv[1:]))
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_kill_motionet_video_during_decoding(tmp_path, sig):
    import cv2

    clip = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"mp4v"), 30, (64, 48))
    for i in range(40):
        writer.write(np.full((48, 64, 3), 5 * i, np.uint8))
    writer.release()
    out, kp = tmp_path / "clip.bvh", tmp_path / "kp"
    proc = subprocess.Popen(preexec_fn=default_sigint, args=_child_script(SLOW_DETECTOR_CHILD.format(tests=str(TESTS)))
                            + ["video", str(clip), "-o", str(out), "--save-keypoints", str(kp)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV, cwd=REPO)
    code, err = _signal_when_ready(proc, sig)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.mp4"], err  # nothing at all was written
    if sig == signal.SIGINT:
        assert code == 130 and err.strip().splitlines()[-1] == "motionet: interrupted" and "Traceback" not in err, err
    else:
        assert code == -signal.SIGKILL


# ----------------------------------------------------------------------------------- train


def _write_mocap(folder: Path) -> Path:
    """Three walking clips (model/synthetic.py) written as BVH by the project's exporter."""
    from model.motion import Motion
    from model.synthetic import walking_clip
    from motionet_cli.export import write_bvh

    folder.mkdir()
    for i in range(3):
        c = walking_clip(90, heading_deg=40.0 * i, speed=1.0 + 0.2 * i, name=f"walk{i}")
        m = Motion(bones=c.bones.astype(float), rotations=c.rotations.astype(float),
                   root_positions=c.root_positions.astype(float), contacts=c.contacts.astype(float), fps=30.0)
        write_bvh(m, folder / f"walk{i}.bvh")
    return folder


EPOCHS, STEPS = 12, 10


def train_cmd(data: Path, out: Path, resume: bool) -> list[str]:
    return CLI + ["train", "--data", str(data), "--val", str(data), "--out", str(out), "--channels", "16",
                  "--stages", "1", "--batch-size", "4", "--checkpoint-every", "2", "--epochs", str(EPOCHS),
                  "--steps-per-epoch", str(STEPS), "--val-every", "4", "--threads", "1"] + (["--resume"] if resume else [])


def _step(path: Path) -> int:
    return int(CK.load_dict(path, expected=(CK.FORMAT,))["step"])


@pytest.mark.slow
def test_train_killed_repeatedly_resumes_from_its_checkpoints(tmp_path):
    data = _write_mocap(tmp_path / "mocap")
    total = EPOCHS * STEPS
    # The uninterrupted run: the reference for the final weights.
    whole = tmp_path / "whole"
    proc = subprocess.run(train_cmd(data, whole, False), check=False, capture_output=True, text=True, env=ENV, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert _step(whole / "last.pt") == total

    out = tmp_path / "killed"
    last = out / "last.pt"
    rng = random.Random(7)
    steps_at_kill = []
    loads = 0
    for k in range(3):
        proc = subprocess.Popen(preexec_fn=default_sigint, args=train_cmd(data, out, resume=k > 0), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True, env=ENV)
        previous = steps_at_kill[-1] if steps_at_kill else 0
        target = previous + rng.randrange(6, 30, 2)  # let it make some progress past its start
        deadline = time.time() + 300
        seen = previous
        while time.time() < deadline and proc.poll() is None:
            if last.exists():
                seen = _step(last)  # loadable at any moment, while the trainer keeps replacing it
                loads += 1
                assert seen >= previous
                if seen >= target:
                    break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before the kill"
        time.sleep(rng.uniform(0.0, 0.15))  # land anywhere: mid-step, mid-save, between saves
        proc.send_signal(signal.SIGKILL)
        _, err = _wait(proc)
        step = _step(last)  # never corrupt after a kill
        assert step >= seen and step % 2 == 0 and step < total
        if k > 0:
            assert f"resumed at step {previous}" in err, err
        steps_at_kill.append(step)
    proc = subprocess.run(train_cmd(data, out, resume=True), check=False, capture_output=True, text=True, env=ENV, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert f"resumed at step {steps_at_kill[-1]}" in proc.stderr
    final = CK.load_dict(last, expected=(CK.FORMAT,))
    assert int(final["step"]) == total
    reference = CK.load_dict(whole / "last.pt", expected=(CK.FORMAT,))
    for key, value in reference["model"].items():  # exact resume: the same weights
        assert torch.equal(final["model"][key], value), key
    assert steps_at_kill == sorted(steps_at_kill) and loads > 0
    print(f"train: killed at checkpoint steps {steps_at_kill}, {loads} checkpoint loads while running")
