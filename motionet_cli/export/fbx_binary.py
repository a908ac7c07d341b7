"""A generic encoder for binary FBX 7.4 documents: a tree of `Node`s to bytes.

Hand-written because no maintained, permissively licensed pure-Python FBX writer exists (the
Autodesk SDK is closed, Blender's exporter is GPL and lives inside Blender). The format is the
public, reverse-engineered description of binary FBX (Blender's "FBX binary file format
specification", 2013, public domain), for versions below 7500 (32-bit offsets):

    file   = magic (23 bytes) + version (uint32) + node* + null record + footer
    node   = end_offset (uint32, absolute) + property count (uint32)
             + property list length (uint32, bytes) + name length (uint8) + name
             + property* + [node* + null record]      (the bracket only for a nested list)
    null record = 13 zero bytes (what an all-zero node header reads as)

Properties are one type code byte and a little-endian value:
    Y int16, C bool (1 byte), I int32, F float32, D float64, L int64,
    S string / R raw bytes (uint32 length + bytes),
    f/d/l/i/b arrays of float32/float64/int64/int32/bool: count, encoding (0 raw, 1 zlib),
    byte length of the stored data (uint32 each), then the data.

This module knows nothing about scenes; `fbx.py` builds the tree.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

VERSION = 7400
MAGIC = b"Kaydara FBX Binary  \x00\x1a\x00"
NULL_RECORD = b"\x00" * 13  # a node header of zeros: closes a nested list (FBX < 7500)

# FileId, CreationTime and the footer id are tied together by a checksum that only the
# Autodesk SDK knows; every open writer (Blender's, assimp's) uses this one known-valid triple,
# so the SDK (Unity, Unreal, Maya) accepts the file. Readers that do not check ignore them.
FILE_ID = b"\x28\xb3\x2a\xeb\xb6\x24\xcc\xc2\xbf\xc8\xb0\x2a\xa9\x2b\xfc\xf1"
CREATION_TIME = "1970-01-01 10:00:00:000"
FOOTER_ID = b"\xfa\xbc\xab\x09\xd0\xc8\xd4\x66\xb1\x76\xfb\x83\x1c\xf7\x26\x7e"
FOOTER_MAGIC = b"\xf8\x5a\x8c\x6a\xde\xf5\xd9\x7e\xec\xe9\x0c\xe3\x75\x8f\x29\x0b"

SCALAR_FORMATS: dict[str, str] = {"Y": "<h", "C": "<?", "I": "<i", "F": "<f", "D": "<d", "L": "<q"}
ARRAY_DTYPES: dict[str, str] = {"f": "<f4", "d": "<f8", "l": "<i8", "i": "<i4", "b": "u1"}
# Arrays at least this many bytes long are zlib-compressed (encoding 1); shorter ones are stored
# raw, where the zlib header would cost more than it saves.
COMPRESS_MIN_BYTES = 128

_HEADER = struct.Struct("<IIIB")  # end offset, property count, property list length, name length


@dataclass
class Node:
    """One FBX node: a name, typed properties and optional nested nodes.

    props: each entry either a `(type_code, value)` pair, or a plain value whose type picks the
        code: bool -> C, int -> I (int32), float -> D, str -> S, bytes -> R, numpy array -> the
        array code of its dtype (float32 f, float64 d, int64 l, int32 i, bool b). Pass
        `("L", n)` for int64 values such as object ids and times.
    children: None writes no nested list. A list (even empty) writes the nested nodes and the
        closing null record; nodes without properties always get one, as the Autodesk SDK writes
        `Name: {}` scopes.
    """

    name: str
    props: list[Any] = field(default_factory=list)
    children: list["Node"] | None = None

    def add(self, name: str, *props: Any, children: list["Node"] | None = None) -> "Node":
        """Append a child node (creating the nested list) and return it."""
        node = Node(name, list(props), children)
        if self.children is None:
            self.children = []
        self.children.append(node)
        return node


def typed(value: Any) -> tuple[str, Any]:
    """The `(type_code, value)` pair for a property given as in `Node.props`."""
    if isinstance(value, tuple) and len(value) == 2 and isinstance(value[0], str):
        code = value[0]
        if code not in SCALAR_FORMATS and code not in ARRAY_DTYPES and code not in ("S", "R"):
            raise ValueError(f"unknown FBX property type {code!r}")
        return value
    if isinstance(value, (bool, np.bool_)):
        return "C", bool(value)
    if isinstance(value, (int, np.integer)):
        return "I", int(value)
    if isinstance(value, (float, np.floating)):
        return "D", float(value)
    if isinstance(value, str):
        return "S", value
    if isinstance(value, bytes):
        return "R", value
    if isinstance(value, np.ndarray):
        code = {"f4": "f", "f8": "d", "i8": "l", "i4": "i", "b1": "b"}.get(f"{value.dtype.kind}{value.dtype.itemsize}")
        if code is None:
            raise ValueError(f"no FBX array type for dtype {value.dtype}")
        return code, value
    raise ValueError(f"no FBX property type for {type(value).__name__}")


def encode_property(value: Any) -> bytes:
    """One property's bytes: type code and value."""
    code, v = typed(value)
    if code in SCALAR_FORMATS:
        return code.encode() + struct.pack(SCALAR_FORMATS[code], v)
    if code in ("S", "R"):
        data = v.encode("utf-8") if isinstance(v, str) else bytes(v)
        return code.encode() + struct.pack("<I", len(data)) + data
    arr = np.ascontiguousarray(np.asarray(v).ravel(), dtype=ARRAY_DTYPES[code])
    raw = arr.tobytes()
    encoding = 0
    if len(raw) >= COMPRESS_MIN_BYTES:
        raw, encoding = zlib.compress(raw, 9), 1
    return code.encode() + struct.pack("<III", arr.size, encoding, len(raw)) + raw


def _encode_node(node: Node, out: bytearray) -> None:
    name = node.name.encode("ascii")
    if len(name) > 255:
        raise ValueError(f"FBX node name longer than 255 bytes: {node.name[:40]!r}...")
    start = len(out)
    out += _HEADER.pack(0, 0, 0, len(name)) + name  # end offset and lengths patched below
    props = b"".join(encode_property(p) for p in node.props)
    out += props
    children = node.children
    if children is None and not node.props:
        children = []
    if children is not None:
        for child in children:
            _encode_node(child, out)
        out += NULL_RECORD
    if len(out) > 0xFFFFFFFF:
        raise ValueError("FBX 7.4 files are limited to 4 GiB")
    _HEADER.pack_into(out, start, len(out), len(node.props), len(props), len(name))


def encode(nodes: Sequence[Node], version: int = VERSION) -> bytes:
    """The whole binary FBX file for the top-level `nodes` (FBX 7.4 layout, 32-bit offsets)."""
    if version >= 7500:
        raise ValueError("this encoder writes FBX < 7500 (32-bit node offsets) only")
    out = bytearray(MAGIC + struct.pack("<I", version))
    for node in nodes:
        _encode_node(node, out)
    out += NULL_RECORD
    # Footer: its id, zero padding to a 16-byte boundary, 4 zero bytes, the version again,
    # 120 zero bytes and a fixed magic; the file length is then a multiple of 16.
    out += FOOTER_ID
    out += b"\x00" * (-len(out) % 16)
    out += b"\x00" * 4 + struct.pack("<I", version) + b"\x00" * 120 + FOOTER_MAGIC
    return bytes(out)


def property_70(name: str, type_name: str, label: str, flags: str, *values: Any) -> Node:
    """One `P:` entry of a Properties70 block: name, type, label, flags ("A" = animatable), values."""
    return Node("P", [name, type_name, label, flags, *values])


def object_name(name: str, cls: str) -> str:
    """A binary FBX object name: "Name\\x00\\x01Class" (the ASCII form writes "Class::Name")."""
    return f"{name}\x00\x01{cls}"
