"""Video reading (detectors.video) and the detector factory (detectors.base) on small videos
the tests write themselves with cv2.VideoWriter."""

from __future__ import annotations

import struct
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from detectors.base import make_detector
from detectors.video import VideoInfo, iter_frames, open_video
from model.errors import InputError

W, H, FPS, N = 96, 64, 25.0, 12


def _frame(i: int, width: int = W, height: int = H) -> np.ndarray:
    """Black frame with a white 12x12 square whose left edge is at x = 4 + 6 i."""
    f = np.zeros((height, width, 3), np.uint8)
    f[8:20, 4 + 6 * i:16 + 6 * i] = 255
    return f


def _write(path: Path, n: int = N, fps: float = FPS) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (W, H))
    assert writer.isOpened()
    for i in range(n):
        writer.write(_frame(i))
    writer.release()
    return path


def _square_left(frame: np.ndarray) -> int:
    cols = np.flatnonzero(frame[..., 0].max(axis=0) > 128)
    return int(cols.min())


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    return _write(tmp_path_factory.mktemp("vid") / "clip.mp4")


def test_open_video_reports_size_fps_count(video):
    info = open_video(video)
    assert info == VideoInfo(path=video, fps=FPS, frame_count=N, width=W, height=H, rotation_degrees=0)


def test_iter_frames_yields_every_frame_in_order(video):
    frames = list(iter_frames(video))
    assert len(frames) == N
    assert all(f.shape == (H, W, 3) and f.dtype == np.uint8 for f in frames)
    # the square moves 6 px per frame (mp4v blurs edges by a pixel at most)
    lefts = [_square_left(f) for f in frames]
    assert np.all(np.abs(np.array(lefts) - (4 + 6 * np.arange(N))) <= 1)


def test_iter_frames_small_queue_and_early_close_stop_the_reader(video):
    before = {t.name for t in threading.enumerate()}
    gen = iter_frames(video, queue_frames=1)
    first = next(gen)
    assert _square_left(first) <= 5
    gen.close()  # must join the reader thread, not hang on the full queue
    leftover = [t for t in threading.enumerate() if t.name.startswith("video-reader") and t.name not in before]
    assert leftover == []


def test_rotation_metadata_gives_upright_frames(tmp_path, video):
    """A 90-degree display matrix patched into the mp4's track header (as phones write it):
    frames come out rotated, and width/height are the upright size."""
    data = bytearray(video.read_bytes())
    tkhd = data.find(b"tkhd")
    assert tkhd > 0 and data[tkhd + 4] == 0  # version-0 track header
    matrix = tkhd + 4 + 40  # box type, version/flags, 2 times, id, reserved, duration, 8+2+2+2+2
    assert struct.unpack(">9i", data[matrix:matrix + 36]) == (65536, 0, 0, 0, 65536, 0, 0, 0, 1 << 30)
    data[matrix:matrix + 36] = struct.pack(">9i", 0, 65536, 0, -65536, 0, 0, 0, 0, 1 << 30)
    rotated = tmp_path / "portrait.mp4"
    rotated.write_bytes(bytes(data))

    info = open_video(rotated)
    assert info.rotation_degrees == 90
    assert (info.width, info.height) == (H, W)
    frames = list(iter_frames(rotated))
    assert len(frames) == N and frames[0].shape == (W, H, 3)
    # 90 degrees clockwise: the square near the top-left of the stored frame is top-right now
    expected = cv2.rotate(_frame(0), cv2.ROTATE_90_CLOCKWISE)
    assert np.mean(np.abs(frames[0].astype(int) - expected.astype(int))) < 8


def test_missing_file(tmp_path):
    missing = tmp_path / "nope.mp4"
    with pytest.raises(InputError) as err:
        open_video(missing)
    assert err.value.path == missing and "not found" in str(err.value)
    with pytest.raises(InputError):
        iter_frames(missing)


def test_text_file_is_not_a_video(tmp_path):
    text = tmp_path / "notes.mp4"
    text.write_text("this is not a video\n" * 50)
    for fn in (open_video, lambda p: list(iter_frames(p))):
        with pytest.raises(InputError) as err:
            fn(text)
        assert err.value.path == text


def test_empty_file(tmp_path):
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    with pytest.raises(InputError) as err:
        open_video(empty)
    assert err.value.path == empty and "empty" in str(err.value)


def test_directory_is_not_a_video(tmp_path):
    with pytest.raises(InputError) as err:
        open_video(tmp_path)
    assert err.value.path == tmp_path


def test_container_without_frames(tmp_path):
    """A writer opened and closed with no frame: whatever cv2 leaves behind is rejected."""
    path = tmp_path / "zero.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (W, H))
    writer.release()
    if not path.exists():
        path.write_bytes(b"")
    with pytest.raises(InputError) as err:
        open_video(path)
    assert err.value.path == path


def test_truncated_video_keeps_the_decodable_frames(tmp_path, video):
    """A file cut short decodes up to the cut (no crash, no hang), or is rejected cleanly."""
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(video.read_bytes()[: video.stat().st_size // 2])
    try:
        frames = list(iter_frames(cut))
    except InputError as err:
        assert err.path == cut
    else:
        assert 0 < len(frames) <= N


def test_make_detector_rejects_bad_requests(tmp_path):
    with pytest.raises(InputError, match="unknown detector"):
        make_detector("openpose-live")
    with pytest.raises(InputError, match="needs a pose model"):
        make_detector("onnx")
    with pytest.raises(InputError, match="person must be 1 or more"):
        make_detector("blazepose", person=0)
    with pytest.raises(InputError) as err:
        make_detector("onnx", model_path=tmp_path / "missing.onnx")
    assert err.value.path == tmp_path / "missing.onnx"
    with pytest.raises(InputError):
        make_detector("blazepose", model_path=tmp_path / "x.onnx")
    with pytest.raises(InputError, match="max people must be 1 or more"):
        make_detector("blazepose", max_people=0)
    with pytest.raises(InputError, match="parallel frames must be 1 or more"):
        make_detector("blazepose", parallel_frames=0)


def test_blazepose_tracks_as_many_people_per_tile_as_the_rank_asked_for():
    """One per tile by default (the fast path), N for --person N, an explicit value wins."""
    from detectors.blazepose import MAX_PEOPLE

    assert MAX_PEOPLE == 1
    assert make_detector().max_people == 1
    assert make_detector(person=1).max_people == 1
    assert make_detector(person=3).max_people == 3
    assert make_detector(person=3, max_people=2).max_people == 2
    assert make_detector(max_people=4).max_people == 4
    assert make_detector().phases == 2 and make_detector(parallel_frames=1).phases == 1


def test_make_detector_blazepose_is_lazy_and_named():
    det = make_detector()
    assert det.name == "blazepose" and callable(det.detect)
