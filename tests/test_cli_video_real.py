"""`motionet video` with the real decoder and BlazePose detector (and a tiny random network):
checks the wiring between the CLI and the detector, not motion quality. Slower than
tests/test_cli.py because MediaPipe starts up."""

from __future__ import annotations

from pathlib import Path

import bvhio
import numpy as np
import pytest
from test_cli_fakes import make_tiny_weights

from motionet_cli.app import main

cv2 = pytest.importorskip("cv2")


def write_video(path: Path, frames, fps: float = 30.0) -> Path:
    frames = list(frames)
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    for f in frames:
        writer.write(f)
    writer.release()
    return path


@pytest.fixture(scope="module")
def weights(tmp_path_factory) -> Path:
    return make_tiny_weights(tmp_path_factory.mktemp("w") / "tiny.pt")


@pytest.mark.slow
def test_video_without_a_person_is_a_one_line_error(tmp_path, capsys, weights):
    clip = write_video(tmp_path / "empty.mp4", (np.full((96, 128, 3), 30 + 5 * i, np.uint8) for i in range(6)))
    code = main(["video", str(clip), "-o", str(tmp_path / "a.bvh"), "--weights", str(weights), "--threads", "1"])
    err = capsys.readouterr().err
    assert code == 2, err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"motionet: error: {clip}") and "no person" in last
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.mp4"]


@pytest.mark.slow
@pytest.mark.shared
def test_real_footage_end_to_end(tmp_path, capsys, weights, shared_dir, monkeypatch):
    """The first 40 frames of the multi-person demo, at about half size, through the whole CLI."""
    monkeypatch.setenv("COLUMNS", "250")
    cap = cv2.VideoCapture(str(shared_dir / "data" / "video" / "sports2d_demo.mp4"))
    frames = []
    while len(frames) < 40:
        ok, f = cap.read()
        assert ok
        frames.append(cv2.resize(f, (884, 496), interpolation=cv2.INTER_AREA))  # even sizes for mp4v
    cap.release()
    clip = write_video(tmp_path / "demo.mp4", frames)

    out = tmp_path / "out"
    code = main([str(clip), "-o", f"{out}/", "-o", str(tmp_path / "demo.glb"), "--save-keypoints",
                 str(tmp_path / "kp"), "--weights", str(weights), "--threads", "1", "--height", "1.7"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert bvhio.readAsBvh(str(out / "demo.bvh")).FrameCount == 40
    assert (tmp_path / "demo.glb").read_bytes()[:4] == b"glTF"
    assert len(list((tmp_path / "kp").glob("demo_*_keypoints.json"))) == 40
    assert "person 1 of" in captured.out  # the detector's account of whom it followed
    assert "884×496 px" in captured.out


@pytest.mark.slow
@pytest.mark.shared
def test_ctrl_c_while_blazepose_works_on_two_frames_at_once(tmp_path, weights, shared_dir):
    """A real SIGINT mid-detection, with the trackers' threads busy: exit 130 within seconds,
    one line, no traceback, nothing written."""
    import signal
    import subprocess
    import sys
    import time

    cap = cv2.VideoCapture(str(shared_dir / "data" / "video" / "sports2d_demo.mp4"))
    frames = []
    while len(frames) < 120:
        ok, f = cap.read()
        assert ok
        frames.append(cv2.resize(f, (884, 496), interpolation=cv2.INTER_AREA))
    cap.release()
    clip = write_video(tmp_path / "demo.mp4", frames + frames[::-1])  # ~8 s of detection here
    repo = Path(__file__).resolve().parents[1]
    # Restore SIGINT's default: shells without job control (CI) start jobs with it ignored.
    proc = subprocess.Popen([sys.executable, "-m", "motionet_cli.app", "video", str(clip), "-o", str(tmp_path / "a.bvh"),
                             "--weights", str(weights)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            cwd=repo, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        lines = []
        for line in proc.stderr:
            lines.append(line)
            if line.startswith("detecting"):
                break
        time.sleep(3.0)  # well into the clip: frames are in flight on the tracker threads
        assert proc.poll() is None, "".join(lines)
        sent = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        rest = proc.communicate(timeout=30)[1]
        took = time.perf_counter() - sent
    finally:
        proc.kill()
    err = "".join(lines) + rest
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "motionet: interrupted" and "Traceback" not in err, err
    assert took < 10.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.mp4"]
