"""The binary FBX encoder against bytes worked out by hand from the format description, and a
round trip through a small reader written here from that description (not from the encoder)."""

from __future__ import annotations

import struct
import zlib

import numpy as np

from motionet_cli.export.fbx_binary import Node, encode

# --------------------------------------------------------------------------- encoder

def test_minimal_node_bytes_worked_out_by_hand():
    data = encode([Node("A", [("I", 7)])])
    header = b"Kaydara FBX Binary  \x00\x1a\x00" + (7400).to_bytes(4, "little")
    # node at 27: 13-byte header + 1-byte name + 5-byte property 'I' 7 -> ends at 46
    node = (46).to_bytes(4, "little") + (1).to_bytes(4, "little") + (5).to_bytes(4, "little") + b"\x01" + b"A"
    node += b"I" + (7).to_bytes(4, "little")
    assert data[:46] == header + node
    assert data[46:59] == b"\x00" * 13  # null record ending the top-level list
    rest = data[59:]
    assert rest[:16] == bytes.fromhex("fabcab09d0c8d466b176fb831cf7267e")  # footer id
    assert len(data) % 16 == 0
    assert rest[-16:] == bytes.fromhex("f85a8c6adef5d97eece90ce3758f290b")
    assert rest[-140:-136] == (7400).to_bytes(4, "little") and rest[-136:-16] == b"\x00" * 120


SCALARS = {"Y": "<h", "C": "<?", "I": "<i", "F": "<f", "D": "<d", "L": "<q"}
ARRAYS = {"f": "<f4", "d": "<f8", "l": "<i8", "i": "<i4", "b": "u1"}


def read_fbx(data: bytes) -> list[tuple]:
    """A minimal binary FBX (< 7500) reader from the format description: the top-level nodes as
    (name, [(code, value)], children or None). Checks every end offset and null record."""
    assert data[:23] == b"Kaydara FBX Binary  \x00\x1a\x00"

    def prop(p: int) -> tuple[tuple, int]:
        code = chr(data[p])
        p += 1
        if code in SCALARS:
            return (code, struct.unpack_from(SCALARS[code], data, p)[0]), p + struct.calcsize(SCALARS[code])
        if code in "SR":
            (n,) = struct.unpack_from("<I", data, p)
            raw = data[p + 4:p + 4 + n]
            return (code, raw.decode() if code == "S" else raw), p + 4 + n
        count, encoding, length = struct.unpack_from("<III", data, p)
        raw = data[p + 12:p + 12 + length]
        raw = zlib.decompress(raw) if encoding == 1 else raw
        values = np.frombuffer(raw, dtype=ARRAYS[code])
        assert values.size == count
        return (code, values, encoding), p + 12 + length

    def node(p: int) -> tuple[tuple | None, int]:
        end, nprops, plen, nlen = struct.unpack_from("<IIIB", data, p)
        if end == 0:
            return None, p + 13
        name = data[p + 13:p + 13 + nlen].decode()
        p += 13 + nlen
        start, props = p, []
        for _ in range(nprops):
            value, p = prop(p)
            props.append(value)
        assert p - start == plen
        children = None
        if p < end:
            children = []
            while True:
                child, p = node(p)
                if child is None:
                    break
                children.append(child)
        assert p == end, name
        return (name, props, children), p

    p, top = 27, []
    while True:
        item, p = node(p)
        if item is None:
            return top
        top.append(item)


def test_encoder_round_trips_every_type_through_an_independent_reader():
    big = np.linspace(-1.0, 1.0, 300)
    tree = [
        Node("Header", [("Y", -3), True, 7, ("F", 0.5), 2.25, ("L", -(2 ** 40)), "héllo", b"\x00\x01raw"],
             children=[Node("Inner", [np.arange(5, dtype=np.int32)], children=[Node("Deep", [1])])]),
        Node("Arrays", [big, big.astype(np.float32), np.arange(64, dtype=np.int64), np.array([1, 0, 1], bool),
                        np.arange(3, dtype=np.int32)]),
        Node("Empty"),
        Node("Scope", ["x"], children=[]),
    ]
    back = read_fbx(encode(tree))
    assert [n[0] for n in back] == ["Header", "Arrays", "Empty", "Scope"]
    header = back[0]
    assert header[1][:7] == [("Y", -3), ("C", True), ("I", 7), ("F", 0.5), ("D", 2.25), ("L", -(2 ** 40)),
                             ("S", "héllo")]
    assert header[1][7] == ("R", b"\x00\x01raw")
    inner = header[2][0]
    assert inner[0] == "Inner" and inner[1][0][0] == "i" and list(inner[1][0][1]) == [0, 1, 2, 3, 4]
    assert inner[2] == [("Deep", [("I", 1)], None)]
    codes = [(p[0], p[2]) for p in back[1][1]]
    assert codes == [("d", 1), ("f", 1), ("l", 1), ("b", 0), ("i", 0)]  # large arrays zlib-compressed
    np.testing.assert_array_equal(back[1][1][0][1], big)
    np.testing.assert_array_equal(back[1][1][1][1], big.astype(np.float32))
    np.testing.assert_array_equal(back[1][1][3][1], [1, 0, 1])
    assert back[2] == ("Empty", [], []) and back[3] == ("Scope", [("S", "x")], [])
