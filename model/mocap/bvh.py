"""BVH reader: any hierarchy and channel layout to global joint positions (`RawClip`).

Semantics (written down because BVH files disagree):
- Each joint's local transform is Translate(OFFSET + position channels) * R, where R is the
  product of its rotation channels in the order listed (`Zrotation Xrotation Yrotation` means
  R = Rz Rx Ry: intrinsic Z, then X, then Y), angles in degrees. Position channels are added to
  OFFSET on every joint, root included (iClone puts the hip height in the root OFFSET and
  only the motion in the channels; files with a zero root OFFSET are unaffected). A joint may
  carry any subset of the six channels in any order; translations are applied before rotations.
- End Sites are kept as leaf joints named `<parent>_End` (made unique if the rig already has
  that name), because on many rigs the head top or toe tip exists only as an End Site.
- Frame rate: `Frame Time` from the header unless `fps` is given (the caller's value wins:
  some exporters write a wrong frame time).
- Units: metres per file unit is `units` when given (a name of `clip.UNIT_FACTORS` or a
  number), else inferred: the candidate (m, cm, mm, inch, CMU unit) bringing the clip's height
  closest to a typical 1.7 m stature (`clip.infer_unit`).
- Up axis: converted to Y-up by a proper rotation when the head joints sit above the feet
  along another axis (`clip.up_rotation`).
- Line endings CR, LF or CRLF, any whitespace. Every syntax or data error raises `InputError`
  naming the file and line.

Hand-written rather than `bvhio`: that library treats position channels as replacing OFFSET
(wrong for iClone exports), needs glm, and gives no line-numbered errors; it is used in the
tests as an independent reference.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from model.errors import InputError
from model.mocap.clip import RawClip, infer_unit, unit_factor, up_rotation
from model.mocap.euler import euler_matrices

_LINE_SPLIT = re.compile(r"\r\n|\r|\n")
_CHANNEL_KINDS = {
    "xposition": ("p", 0), "yposition": ("p", 1), "zposition": ("p", 2),
    "xrotation": ("r", 0), "yrotation": ("r", 1), "zrotation": ("r", 2),
}


@dataclass
class _Joint:
    name: str
    parent: int
    line: int
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    channels: list[str] = field(default_factory=list)  # canonical lower-case names
    first_channel: int = 0  # column of its first channel in a MOTION line
    end_site: bool = False


@dataclass(frozen=True)
class BvhHierarchy:
    """Parsed HIERARCHY: joints in file order (parents first), End Sites included as leaves."""

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray  # (J, 3) file units
    channels: tuple[tuple[str, ...], ...]  # per joint, e.g. ("xposition", "zrotation", ...)
    first_channel: tuple[int, ...]  # per joint, column of its first channel
    num_channels: int


class _Tokens:
    """Whitespace tokens of the hierarchy with their 1-based line numbers."""

    def __init__(self, lines: list[str], path: Path):
        self.path = path
        self.items: list[tuple[str, int]] = []
        for number, text in enumerate(lines, start=1):
            # braces glued to words ("Hips{") still count as braces
            for word in text.split():
                for piece in re.split(r"([{}])", word):
                    if piece:
                        self.items.append((piece, number))
        self.pos = 0

    def last_line(self) -> int:
        return self.items[-1][1] if self.items else 1

    def peek(self) -> tuple[str, int] | None:
        return self.items[self.pos] if self.pos < len(self.items) else None

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise InputError(f"unexpected end of file, expected {what}", self.path, self.last_line())
        item = self.items[self.pos]
        self.pos += 1
        return item

    def expect(self, word: str) -> int:
        token, line = self.next(repr(word))
        if token.lower() != word.lower():
            raise InputError(f"expected {word!r}, found {token!r}", self.path, line)
        return line

    def number(self, what: str) -> float:
        token, line = self.next(what)
        try:
            value = float(token)
        except ValueError:
            raise InputError(f"expected a number for {what}, found {token!r}", self.path, line) from None
        if not math.isfinite(value):
            raise InputError(f"{what} is not finite: {token!r}", self.path, line)
        return value

    def rest_of_line_name(self, line: int) -> str:
        """Joint name: the tokens after ROOT/JOINT on the same line (names may hold spaces)."""
        words: list[str] = []
        while (item := self.peek()) is not None and item[1] == line and item[0] != "{":
            words.append(item[0])
            self.pos += 1
        if not words:
            raise InputError("joint without a name", self.path, line)
        return " ".join(words)


def _parse_joint(tok: _Tokens, joints: list[_Joint], name: str, parent: int, line: int, column: int) -> int:
    """Parse one joint body (from its '{' to its '}'); returns the next free channel column."""
    index = len(joints)
    joint = _Joint(name=name, parent=parent, line=line, first_channel=column)
    joints.append(joint)
    tok.expect("{")
    seen_offset = False
    while True:
        token, tline = tok.next(f"'}}' closing joint {name!r} opened at line {line}")
        key = token.upper()
        if key == "}":
            break
        if key == "OFFSET":
            joint.offset = np.array([tok.number(f"OFFSET of {name!r}") for _ in range(3)])
            seen_offset = True
        elif key == "CHANNELS":
            count_token, cline = tok.next("channel count")
            if not (count_token.isascii() and count_token.isdigit()):  # "³".isdigit() is True
                raise InputError(f"CHANNELS of {name!r}: expected a count, found {count_token!r}", tok.path, cline)
            count = int(count_token)
            if joint.channels:
                raise InputError(f"joint {name!r} has two CHANNELS lines", tok.path, cline)
            for _ in range(count):
                ch, chline = tok.next(f"{count} channel names for {name!r}")
                if ch.lower() not in _CHANNEL_KINDS:
                    raise InputError(f"unknown channel {ch!r} on joint {name!r}", tok.path, chline)
                joint.channels.append(ch.lower())
            if len(set(joint.channels)) != len(joint.channels):
                raise InputError(f"joint {name!r} repeats a channel", tok.path, cline)
            column += count
        elif key == "JOINT":
            child_name = tok.rest_of_line_name(tline)
            column = _parse_joint(tok, joints, child_name, index, tline, column)
        elif key == "END":
            tok.expect("Site")
            tok.expect("{")
            tok.expect("OFFSET")
            offset = np.array([tok.number(f"End Site OFFSET of {name!r}") for _ in range(3)])
            tok.expect("}")
            joints.append(_Joint(name=f"{name}_End", parent=index, line=tline, offset=offset,
                                 first_channel=column, end_site=True))
        elif key in ("MOTION", "ROOT", "HIERARCHY"):
            raise InputError(f"missing '}}' for joint {name!r} opened at line {line} (found {token!r})",
                             tok.path, tline)
        else:
            raise InputError(f"unexpected {token!r} in joint {name!r}", tok.path, tline)
    if not seen_offset:
        raise InputError(f"joint {name!r} has no OFFSET", tok.path, line)
    return column


def _unique_names(joints: list[_Joint]) -> tuple[str, ...]:
    """Joint names, with End-Site names made unique against real joints (`_End2`, ...)."""
    taken = {j.name for j in joints if not j.end_site}
    names = []
    for j in joints:
        name = j.name
        if j.end_site:
            k = 1
            while name in taken:
                k += 1
                name = f"{j.name}{k}"
            taken.add(name)
        names.append(name)
    return tuple(names)


def parse_hierarchy(lines: list[str], path: Path) -> tuple[BvhHierarchy, int]:
    """Parse the HIERARCHY section of `lines`; returns it and the index of the MOTION line."""
    motion_index = next((i for i, text in enumerate(lines) if text.strip().upper() == "MOTION"), None)
    if motion_index is None:
        raise InputError("no MOTION section", path, len(lines))
    tok = _Tokens(lines[:motion_index] + ["MOTION"], path)
    tok.expect("HIERARCHY")
    root_line = tok.expect("ROOT")
    joints: list[_Joint] = []
    try:
        num_channels = _parse_joint(tok, joints, tok.rest_of_line_name(root_line), -1, root_line, 0)
    except RecursionError:  # real rigs nest < 100 deep; this is past Python's recursion limit
        line = tok.items[min(tok.pos, len(tok.items) - 1)][1]
        raise InputError(f"joint hierarchy nested too deeply ({len(joints)} joints)", path, line) from None
    token, line = tok.next("MOTION")
    if token.upper() != "MOTION":
        raise InputError(f"expected MOTION after the root joint's '}}', found {token!r} "
                         "(several ROOTs are not supported)", path, line)
    hierarchy = BvhHierarchy(
        names=_unique_names(joints),
        parents=tuple(j.parent for j in joints),
        offsets=np.array([j.offset for j in joints], dtype=np.float64),
        channels=tuple(tuple(j.channels) for j in joints),
        first_channel=tuple(j.first_channel for j in joints),
        num_channels=num_channels,
    )
    return hierarchy, motion_index


def _header_value(lines: list[str], index: int, key: str, path: Path) -> tuple[str, int]:
    """Value after `key` ("Frames:" / "Frame Time:") on the next non-blank line from `index`."""
    while index < len(lines) and not lines[index].strip():
        index += 1
    if index >= len(lines):
        raise InputError(f"truncated MOTION header: missing {key!r}", path, len(lines))
    text = lines[index].strip()
    if not text.lower().replace(" ", "").startswith(key.lower().replace(" ", "")):
        raise InputError(f"expected {key!r}, found {text[:40]!r}", path, index + 1)
    value = text.split(":", 1)[1].strip() if ":" in text else ""
    return value, index


def parse_motion(lines: list[str], motion_index: int, num_channels: int,
                 path: Path) -> tuple[np.ndarray, float]:
    """MOTION section: channel values `(T, C)` and the header's frame time in seconds."""
    value, i = _header_value(lines, motion_index + 1, "Frames:", path)
    try:
        frames = int(value)
    except ValueError:
        raise InputError(f"frame count is not an integer: {value!r}", path, i + 1) from None
    if frames <= 0:
        raise InputError(f"frame count must be positive, got {frames}", path, i + 1)
    value, i = _header_value(lines, i + 1, "Frame Time:", path)
    try:
        frame_time = float(value)
    except ValueError:
        raise InputError(f"frame time is not a number: {value!r}", path, i + 1) from None
    data_start = i + 1
    rows = [(n, text) for n, text in enumerate(lines[data_start:], start=data_start + 1) if text.strip()]
    if len(rows) < frames:
        raise InputError(f"truncated MOTION: header says {frames} frames, found {len(rows)}", path, len(lines))
    if len(rows) > frames:
        raise InputError(f"header says {frames} frames but there are {len(rows)} data lines", path,
                         rows[frames][0])
    tokens: list[str] = []
    for number, text in rows:
        words = text.split()
        if len(words) != num_channels:
            raise InputError(f"expected {num_channels} values (one per channel), found {len(words)}", path, number)
        tokens.extend(words)
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        values = None
    if values is None or not np.isfinite(values).all():
        for number, text in rows:  # slow path only to name the offending line
            for word in text.split():
                try:
                    ok = math.isfinite(float(word))
                except ValueError:
                    ok = False
                if not ok:
                    raise InputError(f"not a finite number: {word!r}", path, number)
    if num_channels == 0:
        values = np.zeros((frames, 0))
    return values.reshape(frames, num_channels), frame_time


def forward_kinematics(h: BvhHierarchy, values: np.ndarray) -> np.ndarray:
    """Global positions `(T, J, 3)` in file units and axes from channel values `(T, C)`."""
    frames = values.shape[0]
    count = len(h.names)
    pos = np.zeros((frames, count, 3))
    rot = np.zeros((frames, count, 3, 3))
    for j in range(count):
        chans = h.channels[j]
        local_t = np.broadcast_to(h.offsets[j], (frames, 3)).copy()
        axes = ""
        angle_cols = []
        for k, ch in enumerate(chans):
            kind, axis = _CHANNEL_KINDS[ch]
            col = h.first_channel[j] + k
            if kind == "p":
                local_t[:, axis] += values[:, col]
            else:
                axes += "XYZ"[axis]
                angle_cols.append(col)
        if axes:
            # intrinsic: "ZXY" gives Rz @ Rx @ Ry, the BVH convention
            local_r = euler_matrices(axes, np.radians(values[:, angle_cols]), intrinsic=True)
        else:
            local_r = None
        p = h.parents[j]
        if p < 0:
            pos[:, j] = local_t
            rot[:, j] = local_r if local_r is not None else np.eye(3)
        else:
            pos[:, j] = pos[:, p] + np.einsum("tij,tj->ti", rot[:, p], local_t)
            rot[:, j] = rot[:, p] if local_r is None else np.matmul(rot[:, p], local_r)
    return pos


def split_lines(path: Path) -> list[str]:
    """Lines of a text file with any line ending; bytes that are not UTF-8 read as Latin-1."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror or exc}", path) from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    return _LINE_SPLIT.split(text)


def read_bvh(path: str | Path, fps: float | None = None, units: str | None = None) -> RawClip:
    """Read a BVH file to a `RawClip`: positions `(T, J, 3)` metres, Y-up, J including End Sites.

    fps: frames per second, overriding the header's Frame Time. units: metres per file unit as a
    unit name ("m", "cm", "mm", "inch", "cmu") or a number; inferred from stature when None.
    """
    path = Path(path)
    lines = split_lines(path)
    hierarchy, motion_index = parse_hierarchy(lines, path)
    values, frame_time = parse_motion(lines, motion_index, hierarchy.num_channels, path)
    if fps is None:
        # inf gives 0 fps and a subnormal time an infinite one: both unusable
        if not (frame_time > 0 and math.isfinite(frame_time) and math.isfinite(1.0 / frame_time)):
            raise InputError(f"Frame Time must be a positive number, got {frame_time}", path, motion_index + 3)
        fps = 1.0 / frame_time
    elif not (fps > 0 and math.isfinite(fps)):
        raise InputError(f"fps must be positive, got {fps}", path)
    with np.errstate(over="ignore", invalid="ignore"):
        positions = forward_kinematics(hierarchy, values)
    bad = ~np.isfinite(positions).all(axis=(1, 2))
    if bad.any():  # every value is finite, but offsets + translations exceed the float range
        t = int(np.argmax(bad))
        rows = [n for n, text in enumerate(lines[motion_index + 1:], start=motion_index + 2) if text.strip()][2:]
        raise InputError(f"frame {t + 1}: joint positions overflow (values too large)", path, rows[t])
    rotation = up_rotation(positions, hierarchy.names)
    positions = positions @ rotation.T
    if units is None:
        _, factor = infer_unit(positions)
    else:
        try:
            factor = unit_factor(units)
        except ValueError:
            raise InputError(f"unknown units {units!r} (use m, cm, mm, inch, cmu or a number)", path) from None
    return RawClip(
        joint_names=hierarchy.names,
        parents=hierarchy.parents,
        positions=positions * factor,
        fps=float(fps),
        path=path,
        source="bvh",
        metres_per_unit=factor,
        unit_inferred=units is None,
        world_rotation=rotation,
    )
