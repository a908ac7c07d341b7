"""detectors/video_metadata.py: the camera a video file names, and the focal length it recorded.

Files are built here box by box to the QuickTime layout phones write (the movie's `meta` with no
version and flags, as iPhones write it; FFmpeg's under `udta`, with them; the lens on the video
track), and, where FFmpeg is installed, written by FFmpeg and read back by ffprobe as an
independent writer and reader.
"""

from __future__ import annotations

import json
import shutil
import struct
import subprocess

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from detectors.video_metadata import FOCAL_35MM_KEY, LENS_MODEL_KEY, RecordedCamera, read_recorded_camera
from mp4_boxes import FTYP, box, mdta_meta, movie, trak


IPHONE = movie(
    mdta_meta({"com.apple.quicktime.make": "Apple", "com.apple.quicktime.model": "iPhone 15 Pro",
               "com.apple.quicktime.software": "26.1"}),
    trak(b"vide", mdta_meta({LENS_MODEL_KEY: "iPhone 15 Pro back camera 6.765mm f/1.78", FOCAL_35MM_KEY: "24"})),
    trak(b"soun"),
)


def write(tmp_path, data: bytes, name: str = "clip.mov"):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def test_reads_an_iphone_movie_and_its_video_tracks_lens(tmp_path):
    camera = read_recorded_camera(write(tmp_path, IPHONE))
    assert camera == RecordedCamera(make="Apple", model="iPhone 15 Pro",
                                    lens_model="iPhone 15 Pro back camera 6.765mm f/1.78", focal_35mm=24.0)
    assert camera.device == "Apple iPhone 15 Pro"


def test_the_video_tracks_focal_length_wins_over_the_movies_and_other_tracks(tmp_path):
    data = movie(mdta_meta({FOCAL_35MM_KEY: "50"}), trak(b"soun", mdta_meta({FOCAL_35MM_KEY: "77"})),
                 trak(b"vide", mdta_meta({FOCAL_35MM_KEY: "26"})))
    assert read_recorded_camera(write(tmp_path, data)).focal_35mm == 26.0
    # Without a value on the video track, the movie's comes before another track's.
    data = movie(mdta_meta({FOCAL_35MM_KEY: "50"}), trak(b"soun", mdta_meta({FOCAL_35MM_KEY: "77"})), trak(b"vide"))
    assert read_recorded_camera(write(tmp_path, data)).focal_35mm == 50.0


def test_reads_an_android_recording_under_udta_with_a_versioned_meta(tmp_path):
    data = movie(box(b"udta", mdta_meta({"com.android.version": "15", "com.android.manufacturer": "Google",
                                         "com.android.model": "Pixel 9 Pro"}, full_box=True)), trak(b"vide"))
    camera = read_recorded_camera(write(tmp_path, data, "PXL_1.mp4"))
    assert (camera.make, camera.model, camera.focal_35mm) == ("Google", "Pixel 9 Pro", None)
    assert camera.device == "Google Pixel 9 Pro"


@pytest.mark.parametrize(("value", "expected"), [
    ("26", 26.0), ("50.00mm", 50.0), (" 13.5 mm", 13.5), (26.0, 26.0), (77, 77.0),
    ((24, struct.pack(">d", 120.0)), 120.0), ((2, "28".encode("utf-16-be")), 28.0),
    # Not a lens anyone films people with: misread metadata, left out.
    ("-13", None), ("0", None), ("2000", None), ("wide", None), ((23, b"\x00\x00"), None),
])
def test_focal_length_values_as_phones_and_tools_write_them(tmp_path, value, expected):
    data = movie(trak(b"vide", mdta_meta({FOCAL_35MM_KEY: value})))
    assert read_recorded_camera(write(tmp_path, data)).focal_35mm == expected


def test_a_model_that_starts_with_the_make_is_not_named_twice():
    assert RecordedCamera(make="Google", model="Google Pixel 8").device == "Google Pixel 8"
    assert RecordedCamera(make="samsung", model="SM-S918B").device == "samsung SM-S918B"
    assert RecordedCamera(model="iPhone 12").device == "iPhone 12"
    assert RecordedCamera().device is None


def test_a_meta_box_of_another_handler_is_not_read_as_mdta(tmp_path):
    data = movie(mdta_meta({"com.apple.quicktime.make": "Apple"}, handler=b"mdir"))
    assert read_recorded_camera(write(tmp_path, data)) == RecordedCamera()


def test_a_64_bit_mdat_before_the_movie_is_stepped_over(tmp_path):
    mdat = struct.pack(">I4sQ", 1, b"mdat", 16 + 1000) + bytes(1000)
    data = FTYP + mdat + IPHONE[len(FTYP):]
    assert read_recorded_camera(write(tmp_path, data)).focal_35mm == 24.0


def test_a_file_cut_short_or_not_a_movie_names_no_camera(tmp_path):
    cut = IPHONE[: len(IPHONE) - 40]  # inside the video track's `meta`
    assert read_recorded_camera(write(tmp_path, cut)) == RecordedCamera()
    for other in (b"", b"FAKEVIDEO 10\n", b"RIFF\x24\x00\x00\x00AVI LIST", b"\x1aE\xdf\xa3" + bytes(60)):
        assert read_recorded_camera(write(tmp_path, other, "other.bin")) == RecordedCamera()
    assert read_recorded_camera(tmp_path / "missing.mp4") == RecordedCamera()
    assert read_recorded_camera(tmp_path) == RecordedCamera()  # a folder


@settings(max_examples=150, deadline=None)
@given(cut=st.integers(0, len(IPHONE)), flip=st.integers(0, len(IPHONE) - 1), byte=st.integers(0, 255))
def test_any_damaged_copy_reads_without_raising(tmp_path_factory, cut, flip, byte):
    data = bytearray(IPHONE)
    data[flip] = byte
    camera = read_recorded_camera(write(tmp_path_factory.mktemp("damaged"), bytes(data[:cut])))
    assert isinstance(camera, RecordedCamera)
    assert camera.focal_35mm is None or 8.0 <= camera.focal_35mm <= 800.0


# ------------------------------------------------------------------------ FFmpeg as the writer

needs_ffmpeg = pytest.mark.skipif(shutil.which("ffmpeg") is None or shutil.which("ffprobe") is None,
                                  reason="FFmpeg is not installed (Debian: apt-get install ffmpeg)")


def _ffmpeg_clip(path, metadata: dict, movflags: str | None = "use_metadata_tags"):
    cmd = ["ffmpeg", "-v", "error", "-y", "-f", "lavfi", "-i", "testsrc=size=160x90:rate=10", "-t", "0.3",
           "-c:v", "mpeg4"]
    for key, value in metadata.items():
        cmd += ["-metadata", f"{key}={value}"]
    if movflags:
        cmd += ["-movflags", movflags]
    subprocess.run([*cmd, str(path)], check=True, capture_output=True)
    return path


def _ffprobe_tags(path) -> dict:
    out = subprocess.run(["ffprobe", "-v", "error", "-show_entries", "format_tags", "-of", "json", str(path)],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out).get("format", {}).get("tags", {})


@needs_ffmpeg
@pytest.mark.parametrize("suffix", [".mov", ".mp4"])
def test_reads_what_ffmpeg_writes_as_ffprobe_reads_it(tmp_path, suffix):
    written = {"com.apple.quicktime.make": "Apple", "com.apple.quicktime.model": "iPhone 16",
               FOCAL_35MM_KEY: "26", LENS_MODEL_KEY: "iPhone 16 back camera 5.96mm f/1.6"}
    path = _ffmpeg_clip(tmp_path / f"clip{suffix}", written)
    tags = _ffprobe_tags(path)
    assert {k: tags[k] for k in written} == written  # the independent reader agrees on what is there
    camera = read_recorded_camera(path)
    assert (camera.make, camera.model, camera.lens_model) == ("Apple", "iPhone 16", written[LENS_MODEL_KEY])
    assert camera.focal_35mm == float(tags[FOCAL_35MM_KEY]) == 26.0


@needs_ffmpeg
def test_ffmpegs_default_atoms_are_not_mistaken_for_a_camera(tmp_path):
    """Without `use_metadata_tags` FFmpeg writes iTunes-style `udta` atoms and no `keys`: the
    reverse-DNS names are dropped, so the file names no camera."""
    path = _ffmpeg_clip(tmp_path / "plain.mp4", {"title": "take 3", "com.android.model": "Pixel 8"}, movflags=None)
    assert "com.android.model" not in _ffprobe_tags(path)
    assert read_recorded_camera(path) == RecordedCamera()
