"""What a video file says of the camera that filmed it: make, model, lens, and the lens's
35 mm-equivalent focal length, read from the QuickTime metadata phones write.

Phones store it as QuickTime "mdta" metadata (Apple, QuickTime File Format, "Metadata"): a
`meta` box whose `keys` box lists reverse-DNS names and whose `ilst` box holds one value per
key, each in a child box named by the key's 1-based index. iPhones write
`com.apple.quicktime.make` / `.model` for the movie and, on recent iOS, `.camera.lens_model` and
`.camera.focal_length.35mm_equivalent` on the video track; Android's recorder writes
`com.android.manufacturer` / `.model` / `.version`. The `meta` box sits under `moov`,
`moov/udta` (FFmpeg), a `trak` or its `udta`.

Why a reader of our own (about a hundred lines of the standard library): mutagen's MP4 reader
knows iTunes-style `ilst` atoms named by four characters, not the `keys`-indexed lists, and
PyAV would bring a second FFmpeg beside OpenCV's. It reads only the few small boxes on the way
to `meta` (seeking past `mdat`, however large), and any file it cannot follow (not ISO-BMFF,
cut short, corrupt) gives an empty record: the metadata is a hint, never a reason to fail.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

FOCAL_35MM_KEY = "com.apple.quicktime.camera.focal_length.35mm_equivalent"
LENS_MODEL_KEY = "com.apple.quicktime.camera.lens_model"
_MAKE_KEYS = ("com.apple.quicktime.make", "com.android.manufacturer")
_MODEL_KEYS = ("com.apple.quicktime.model", "com.android.model")

# A 35 mm-equivalent focal length outside this is not a lens anyone films people with (a
# fish-eye is ~8 mm, a long telephoto some hundreds): such a value is misread metadata.
FOCAL_35MM_RANGE = (8.0, 800.0)
_MAX_META_BYTES = 1 << 20  # a `meta` box holds some hundred bytes; a larger one is not metadata
_CONTAINERS = {b"moov", b"trak", b"udta"}  # the boxes walked into on the way to `meta`
_LEADING_NUMBER = re.compile(r"\s*([0-9]+(?:\.[0-9]*)?)")


@dataclass(frozen=True)
class RecordedCamera:
    """The camera a video file names. Every field is None when the file does not say.

    focal_35mm: the 35 mm-equivalent focal length the camera recorded for the video track
        (millimetres, e.g. 26.0 for a phone's main camera), within FOCAL_35MM_RANGE.
    lens_model: e.g. "iPhone 15 Pro back camera 6.765mm f/1.78".
    """

    make: str | None = None
    model: str | None = None
    lens_model: str | None = None
    focal_35mm: float | None = None

    @property
    def device(self) -> str | None:
        """"Apple iPhone 15 Pro", "Google Pixel 8", ...: the make and model, the make left out
        where the model already starts with it; None when the file names neither."""
        make, model = self.make, self.model
        if make and model and model.lower().startswith(make.lower()):
            make = None
        named = " ".join(p for p in (make, model) if p)
        return named or None


def read_recorded_camera(path: str | Path) -> RecordedCamera:
    """The camera `path` names in its QuickTime metadata (`RecordedCamera`; all None when the
    file names none, is not an MP4 / QuickTime file, or cannot be followed). The video track's
    values come before the movie's."""
    try:
        with open(path, "rb") as f:
            movie: dict[str, object] = {}
            video_track: dict[str, object] = {}
            for kind, start, end in _boxes(f, 0, _file_size(f)):
                if kind == b"moov":
                    _read_moov(f, start, end, movie, video_track)
                    break
    except (OSError, ValueError, struct.error):
        return RecordedCamera()
    values = {**movie, **video_track}
    return RecordedCamera(
        make=_text(values, _MAKE_KEYS),
        model=_text(values, _MODEL_KEYS),
        lens_model=_text(values, (LENS_MODEL_KEY,)),
        focal_35mm=_focal_35mm(values.get(FOCAL_35MM_KEY)),
    )


def _file_size(f: BinaryIO) -> int:
    f.seek(0, 2)
    return f.tell()


def _boxes(f: BinaryIO, start: int, end: int):
    """(type, payload start, payload end) of the boxes laid end to end in [start, end).
    ValueError for a box that does not fit (a cut or corrupt file)."""
    at = start
    while at + 8 <= end:
        f.seek(at)
        size, kind = struct.unpack(">I4s", f.read(8))
        header = 8
        if size == 1:  # a 64-bit size follows (an `mdat` over 4 GB)
            (size,) = struct.unpack(">Q", f.read(8))
            header = 16
        elif size == 0:  # to the end of the enclosing box
            size = end - at
        if size < header or at + size > end:
            raise ValueError(f"box {kind!r} at {at} does not fit")
        yield kind, at + header, at + size
        at += size


def _read_moov(f: BinaryIO, start: int, end: int, movie: dict, video_track: dict) -> None:
    """Collect the `mdta` values of `moov` (and its `udta`) into `movie`, and those of the video
    track (its handler `vide`) into `video_track`."""
    for kind, s, e in _boxes(f, start, end):
        if kind == b"trak":
            found: dict[str, object] = {}
            is_video = _collect_meta(f, s, e, found, want_handler=True)
            (video_track if is_video else movie).update({k: v for k, v in found.items()
                                                         if is_video or k not in movie})
        elif kind in (b"meta", b"udta"):
            _collect_meta(f, s, e, movie, inside=kind)


def _collect_meta(f: BinaryIO, start: int, end: int, into: dict, want_handler: bool = False,
                  inside: bytes = b"trak") -> bool:
    """Read every `meta` box at or under [start, end) (a `trak`, `udta` or `meta` payload)
    into `into`; returns whether a `trak`'s media handler is video (`want_handler`)."""
    if inside == b"meta":
        _read_meta(f, start, end, into)
        return False
    is_video = False
    for kind, s, e in _boxes(f, start, end):
        if kind == b"meta":
            _read_meta(f, s, e, into)
        elif kind == b"udta":
            _collect_meta(f, s, e, into, inside=b"udta")
        elif want_handler and kind == b"mdia":
            is_video = any(k == b"hdlr" and _handler(f, hs) == b"vide" for k, hs, _ in _boxes(f, s, e))
    return is_video


def _handler(f: BinaryIO, payload: int) -> bytes:
    """A `hdlr` box's handler type: after version/flags (4) and pre_defined (4)."""
    f.seek(payload + 8)
    return f.read(4)


def _read_meta(f: BinaryIO, start: int, end: int, into: dict) -> None:
    """The `keys` and `ilst` of one `meta` payload into `into` (name -> str | int | float)."""
    if end - start > _MAX_META_BYTES:
        return
    f.seek(start)
    # QuickTime's `meta` has no version and flags; ISO-BMFF's (FFmpeg under `udta`) has: tell
    # them apart by whether a box type starts four bytes in.
    if f.read(8)[4:8] not in (b"hdlr", b"keys", b"ilst"):
        start += 4
    names: list[str] = []
    items: list[tuple[int, int, int]] = []
    handler = b""
    for kind, s, e in _boxes(f, start, end):
        if kind == b"hdlr":
            handler = _handler(f, s)
        elif kind == b"keys":
            f.seek(s + 4)  # version and flags
            (count,) = struct.unpack(">I", f.read(4))
            for _ in range(count):
                size, namespace = struct.unpack(">I4s", f.read(8))
                name = f.read(max(size - 8, 0))
                names.append(name.decode("utf-8", "replace") if namespace == b"mdta" else "")
        elif kind == b"ilst":
            items = [(int.from_bytes(k, "big"), s2, e2) for k, s2, e2 in _boxes(f, s, e)]
    if handler != b"mdta":
        return
    for index, s, e in items:
        if 1 <= index <= len(names) and names[index - 1]:
            value = _data_value(f, s, e)
            if value is not None:
                into[names[index - 1]] = value


def _data_value(f: BinaryIO, start: int, end: int) -> str | int | float | None:
    """The first `data` box's value in an `ilst` item: after its type (4 bytes, a well-known
    type in the low 24 bits) and locale (4). UTF-8 / UTF-16 text, big-endian integers and floats."""
    for kind, s, e in _boxes(f, start, end):
        if kind != b"data" or e - s < 8:
            continue
        f.seek(s)
        (type_code,) = struct.unpack(">I", f.read(4))
        f.read(4)
        raw = f.read(e - s - 8)
        well_known = type_code & 0xFFFFFF
        if well_known == 1:
            return raw.decode("utf-8", "replace").strip("\x00")
        if well_known == 2:
            return raw.decode("utf-16-be", "replace").strip("\x00")
        if well_known in (21, 22) and 1 <= len(raw) <= 8:
            return int.from_bytes(raw, "big", signed=well_known == 21)
        if well_known == 23 and len(raw) == 4:
            return struct.unpack(">f", raw)[0]
        if well_known == 24 and len(raw) == 8:
            return struct.unpack(">d", raw)[0]
        return None
    return None


def _text(values: dict, keys: tuple[str, ...]) -> str | None:
    for key in keys:
        value = values.get(key)
        if isinstance(value, str) and value.strip():
            return value.strip()
    return None


def _focal_35mm(value: object) -> float | None:
    """A recorded 35 mm-equivalent focal length in mm: a number, or text such as "26" or
    "50.00mm"; None when absent or outside FOCAL_35MM_RANGE."""
    if isinstance(value, str):
        match = _LEADING_NUMBER.match(value)
        value = float(match.group(1)) if match else None
    if isinstance(value, (int, float)) and FOCAL_35MM_RANGE[0] <= float(value) <= FOCAL_35MM_RANGE[1]:
        return float(value)
    return None
