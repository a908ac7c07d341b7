"""QuickTime / MP4 boxes built by hand, for tests of `detectors.video_metadata` and of the
pipeline's use of it (this module holds no tests). The layout follows Apple's QuickTime File
Format ("Metadata": `meta` with `hdlr` "mdta", `keys`, and `ilst` items named by key index)."""

from __future__ import annotations

import struct


def box(kind: bytes, payload: bytes = b"") -> bytes:
    return struct.pack(">I4s", 8 + len(payload), kind) + payload


def _data(value) -> bytes:
    """An `ilst` item's `data` box: text as UTF-8 (type 1), a float as float32 (23), an int as
    uint32 (22), or (type, raw bytes)."""
    if isinstance(value, tuple):
        type_code, raw = value
    elif isinstance(value, str):
        type_code, raw = 1, value.encode()
    elif isinstance(value, float):
        type_code, raw = 23, struct.pack(">f", value)
    else:
        type_code, raw = 22, struct.pack(">I", value)
    return box(b"data", struct.pack(">II", type_code, 0) + raw)


def mdta_meta(values: dict, full_box: bool = False, handler: bytes = b"mdta") -> bytes:
    """A `meta` box holding `values` (name -> value) as QuickTime `keys` + `ilst`."""
    names = list(values)
    hdlr = box(b"hdlr", bytes(8) + handler + bytes(13))
    keys = box(b"keys", bytes(4) + struct.pack(">I", len(names))
               + b"".join(struct.pack(">I4s", 8 + len(n.encode()), b"mdta") + n.encode() for n in names))
    ilst = box(b"ilst", b"".join(box(struct.pack(">I", i + 1), _data(values[n])) for i, n in enumerate(names)))
    return box(b"meta", (bytes(4) if full_box else b"") + hdlr + keys + ilst)


def trak(handler: bytes, *children: bytes) -> bytes:
    mdia = box(b"mdia", box(b"hdlr", bytes(8) + handler + bytes(13)))
    return box(b"trak", box(b"tkhd", bytes(84)) + mdia + b"".join(children))


FTYP = box(b"ftyp", b"qt  " + bytes(4) + b"qt  ")


def movie(*moov_children: bytes, mdat: bytes = box(b"mdat", bytes(64))) -> bytes:
    return FTYP + mdat + box(b"moov", box(b"mvhd", bytes(100)) + b"".join(moov_children))
