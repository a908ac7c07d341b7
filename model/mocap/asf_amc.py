"""Acclaim ASF (skeleton) and AMC (motion) readers, as used by the CMU and HDM05 databases.

Semantics (Acclaim, column-vector form; "applied first" = rightmost factor):
- `:units`: `length L` means one file unit is 1/L inch (CMU and HDM05: L = 0.45, so a unit is
  0.0254/0.45 = 0.056444 m); a unit word (m, cm, mm, inch) is also accepted. `angle deg|rad`
  applies to ASF axes and root orientation and to AMC values (an AMC `:DEGREES`/`:RADIANS`
  line overrides it for that AMC).
- Bone b has a unit `direction` d_b and `length` L_b in the global rest frame, and an `axis`
  ax ay az ORDER: its local frame C_b, the rotations by ax, ay, az about the fixed X, Y, Z axes
  applied in ORDER (`XYZ` gives C = Rz Ry Rx). The AMC values of its `dof` list rotate it about
  C_b's axes, applied in the order listed: M_b = R_last ... R_first. Global rest-relative rotation
  Q_b = Q_parent C_b M_b C_b^-1, start of b = end of its parent (or the root position), end of
  b = start + Q_b d_b L_b.
- Translation dofs (tx ty tz) of a bone move its start in its C frame; `l` adds to its length.
- Root (CMU's "Acclaim ASF line details"): `order` lists the AMC root values and is also the
  sequence of the root rotations about the fixed axes (`RX RY RZ`: X first); `axis` is the
  sequence of the pre-set `orientation` (x, y, z angles), which acts as the root's C;
  `position` is added to the AMC translation. CMU and HDM05 set both pre-sets to zero.
- `limits`, `bodymass`, `cofmass` and unknown sections are ignored.

`RawClip` from `read_amc`: joint 0 is "root" (the root position), then one joint per bone named
after the bone and placed at the bone's END (so "lfemur" is the knee, "head" the head top); its
parent is the end of the parent bone, i.e. its own bone's start.

Hand-written: no maintained Python package reads ASF/AMC with full axis/dof-order semantics
and line-numbered errors.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.errors import InputError
from model.mocap.bvh import split_lines
from model.mocap.clip import RawClip, unit_factor, up_rotation
from model.mocap.euler import euler_matrices

_AXES = ("x", "y", "z")
_DOFS = ("tx", "ty", "tz", "rx", "ry", "rz", "l")


@dataclass(frozen=True)
class AsfRoot:
    """Root of an ASF: AMC value order, rotation order, rest position (file units) and C angles."""

    order: tuple[str, ...]  # e.g. ("tx", "ty", "tz", "rx", "ry", "rz")
    axis: str  # sequence of the pre-set orientation, e.g. "XYZ" (X applied first)
    position: np.ndarray  # (3,) file units
    orientation: np.ndarray  # (3,) radians about X, Y, Z


@dataclass(frozen=True)
class AsfBone:
    """One ASF bone. direction: (3,) unit vector, global rest frame; length: file units;
    axis: (3,) radians about X, Y, Z, applied in `axis_order` to give C; dofs: AMC value order."""

    name: str
    parent: str  # "root" or another bone's name
    direction: np.ndarray
    length: float
    axis: np.ndarray
    axis_order: str
    dofs: tuple[str, ...]


@dataclass(frozen=True)
class AsfSkeleton:
    """A parsed ASF. bones are in topological order (parents first); angles are in radians."""

    name: str
    metres_per_unit: float
    angle_unit: str  # "deg" or "rad": how AMC values are written unless the AMC says otherwise
    root: AsfRoot
    bones: tuple[AsfBone, ...]
    path: Path

    def bone(self, name: str) -> AsfBone:
        for b in self.bones:
            if b.name == name:
                return b
        raise KeyError(name)


def _floats(words: list[str], count: int, what: str, path: Path, line: int) -> np.ndarray:
    if len(words) < count:
        raise InputError(f"{what}: expected {count} numbers, found {len(words)}", path, line)
    try:
        values = np.array([float(w) for w in words[:count]])
    except ValueError:
        raise InputError(f"{what}: not a number in {' '.join(words[:count])!r}", path, line) from None
    if not np.isfinite(values).all():
        raise InputError(f"{what}: not finite", path, line)
    return values


def _order(text: str, path: Path, line: int) -> str:
    order = text.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise InputError(f"axis order must be a permutation of XYZ, found {text!r}", path, line)
    return order


def read_asf(path: str | Path) -> AsfSkeleton:
    """Parse an Acclaim ASF skeleton file."""
    path = Path(path)
    lines = split_lines(path)
    name = path.stem
    length_factor = 0.0254  # Acclaim default: inches
    angle_unit = "deg"
    root_order: tuple[str, ...] = ("tx", "ty", "tz", "rx", "ry", "rz")
    root_axis = "XYZ"
    root_position = np.zeros(3)
    root_orientation_raw = np.zeros(3)
    raw_bones: list[dict] = []  # filled while parsing, turned into AsfBone below
    children: dict[str, list[str]] = {}
    section = ""
    bone: dict | None = None
    for number, text in enumerate(lines, start=1):
        stripped = text.split("#", 1)[0].strip()
        if not stripped:
            continue
        words = stripped.split()
        key = words[0].lower()
        if key.startswith(":"):
            section = key[1:]
            if section == "name" and len(words) > 1:
                name = " ".join(words[1:])
            if bone is not None:
                raise InputError(f"bone {bone.get('name')!r} has no 'end'", path, number)
            continue
        if section == "units":
            if key == "length" and len(words) > 1:
                try:
                    value = float(words[1])
                    if not value > 0:
                        raise ValueError
                    length_factor = 0.0254 / value
                except ValueError:
                    try:
                        length_factor = unit_factor(words[1])
                    except ValueError:
                        raise InputError(f"unknown length unit {words[1]!r}", path, number) from None
            elif key == "angle" and len(words) > 1:
                unit = words[1].lower()
                if unit.startswith("deg"):
                    angle_unit = "deg"
                elif unit.startswith("rad"):
                    angle_unit = "rad"
                else:
                    raise InputError(f"unknown angle unit {words[1]!r}", path, number)
        elif section == "root":
            if key == "order":
                root_order = tuple(w.lower() for w in words[1:])
                bad = [w for w in root_order if w not in _DOFS[:6]]
                if bad or len(set(root_order)) != len(root_order):
                    raise InputError(f"bad root order {' '.join(words[1:])!r}", path, number)
            elif key == "axis":
                root_axis = _order(words[1] if len(words) > 1 else "", path, number)
            elif key == "position":
                root_position = _floats(words[1:], 3, "root position", path, number)
            elif key == "orientation":
                root_orientation_raw = _floats(words[1:], 3, "root orientation", path, number)
        elif section == "bonedata":
            if key == "begin":
                if bone is not None:
                    raise InputError(f"'begin' inside bone {bone.get('name')!r} (missing 'end')", path, number)
                bone = {"line": number, "dofs": (), "axis": np.zeros(3), "order": "XYZ",
                        "direction": None, "length": None, "name": None}
            elif key == "end":
                if bone is None:
                    raise InputError("'end' without 'begin'", path, number)
                for field_name in ("name", "direction", "length"):
                    if bone[field_name] is None:
                        raise InputError(f"bone without {field_name}", path, bone["line"])
                raw_bones.append(bone)
                bone = None
            elif bone is None:
                raise InputError(f"{words[0]!r} outside a bone's begin/end", path, number)
            elif key == "name":
                if len(words) < 2:
                    raise InputError("bone name missing", path, number)
                bone["name"] = words[1]
            elif key == "direction":
                bone["direction"] = _floats(words[1:], 3, "direction", path, number)
            elif key == "length":
                bone["length"] = float(_floats(words[1:], 1, "length", path, number)[0])
            elif key == "axis":
                bone["axis"] = _floats(words[1:], 3, "axis", path, number)
                bone["order"] = _order(words[4] if len(words) > 4 else "XYZ", path, number)
            elif key == "dof":
                dofs = tuple(w.lower() for w in words[1:])
                bad = [w for w in dofs if w not in _DOFS]
                if bad or len(set(dofs)) != len(dofs):
                    raise InputError(f"bad dof list {' '.join(words[1:])!r}", path, number)
                bone["dofs"] = dofs
            # id, limits (and their continuation lines), bodymass, cofmass: ignored
        elif section == "hierarchy":
            if key in ("begin", "end"):
                continue
            children.setdefault(words[0], []).extend(words[1:])
    if bone is not None:
        raise InputError(f"bone {bone.get('name')!r} has no 'end'", path, len(lines))

    by_name = {b["name"]: b for b in raw_bones}
    if len(by_name) != len(raw_bones):
        raise InputError("two bones share a name", path)
    to_rad = math.pi / 180.0 if angle_unit == "deg" else 1.0
    parent_of: dict[str, str] = {}
    ordered: list[str] = []
    queue = deque(["root"])
    while queue:
        parent = queue.popleft()
        for child in children.get(parent, []):
            if child not in by_name:
                raise InputError(f"hierarchy names unknown bone {child!r}", path)
            if child in parent_of:
                raise InputError(f"bone {child!r} has two parents in the hierarchy", path)
            parent_of[child] = parent
            ordered.append(child)
            queue.append(child)
    missing = [b for b in by_name if b not in parent_of]
    if missing:
        raise InputError(f"bones not reachable from root in :hierarchy: {', '.join(missing)}", path)
    bones = []
    for bone_name in ordered:
        b = by_name[bone_name]
        norm = float(np.linalg.norm(b["direction"]))
        if norm == 0 and b["length"] != 0:
            raise InputError(f"bone {bone_name!r} has a zero direction", path, b["line"])
        bones.append(AsfBone(
            name=bone_name,
            parent=parent_of[bone_name],
            direction=b["direction"] / norm if norm > 0 else b["direction"],
            length=b["length"],
            axis=b["axis"] * to_rad,
            axis_order=b["order"],
            dofs=b["dofs"],
        ))
    return AsfSkeleton(
        name=name,
        metres_per_unit=length_factor,
        angle_unit=angle_unit,
        root=AsfRoot(order=root_order, axis=root_axis, position=root_position,
                     orientation=root_orientation_raw * to_rad),
        bones=tuple(bones),
        path=path,
    )


def _parse_amc(path: Path, skeleton: AsfSkeleton) -> tuple[dict[str, np.ndarray], float]:
    """AMC values per bone `(T, len(dofs))` (root: `(T, len(order))`) and radians per value unit."""
    lines = split_lines(path)
    dof_count = {b.name: len(b.dofs) for b in skeleton.bones if b.dofs}
    dof_count["root"] = len(skeleton.root.order)
    angle_unit = skeleton.angle_unit
    for text in lines:
        key = text.strip().upper()
        if key.startswith(":DEGREES"):
            angle_unit = "deg"
        elif key.startswith(":RADIANS"):
            angle_unit = "rad"
    to_rad = math.pi / 180.0 if angle_unit == "deg" else 1.0
    regular = _parse_regular(lines, dof_count)
    if regular is not None:
        return regular, to_rad
    fully_specified = False
    frames: list[dict[str, list[str]]] = []
    frame_lines: list[int] = []
    current: dict[str, list[str]] | None = None
    expected_number: int | None = None
    for number, text in enumerate(lines, start=1):
        stripped = text.split("#", 1)[0].strip()
        if not stripped:
            continue
        if stripped.startswith(":"):
            key = stripped.upper()
            if key.startswith(":FULLY-SPECIFIED"):
                fully_specified = True
            continue
        words = stripped.split()
        if len(words) == 1 and _is_frame_number(words[0]):
            frame_number = int(words[0])
            if expected_number is not None and frame_number != expected_number:
                raise InputError(f"frame {frame_number} follows frame {expected_number - 1}", path, number)
            expected_number = frame_number + 1
            current = {}
            frames.append(current)
            frame_lines.append(number)
            continue
        if current is None:
            raise InputError(f"data before the first frame number: {stripped[:40]!r}", path, number)
        name = words[0]
        if name not in dof_count:
            raise InputError(f"bone {name!r} is not a bone with dofs in {skeleton.path.name}", path, number)
        if len(words) - 1 != dof_count[name]:
            raise InputError(f"bone {name!r}: expected {dof_count[name]} values, found {len(words) - 1}",
                             path, number)
        if name in current:
            raise InputError(f"bone {name!r} twice in one frame", path, number)
        current[name] = words[1:]
    if not frames:
        raise InputError("no frames", path, len(lines))
    values: dict[str, np.ndarray] = {"root": np.zeros((len(frames), 0))}  # the frame count, if no dofs
    for name, count in dof_count.items():
        if count == 0:
            continue
        rows = []
        for k, frame in enumerate(frames):
            row = frame.get(name)
            if row is None:
                if fully_specified:
                    raise InputError(f"frame misses bone {name!r}", path, frame_lines[k])
                row = ["0"] * count
            rows.append(row)
        try:
            arr = np.array(rows, dtype=np.float64)
        except ValueError:
            arr = None
        if arr is None or not np.isfinite(arr).all():
            _raise_bad_number(path, lines, name, frame_lines)
        values[name] = arr
    return values, to_rad


def _parse_regular(lines: list[str], dof_count: dict[str, int]) -> dict[str, np.ndarray] | None:
    """Fast path for the usual AMC layout (every frame lists the same bones in the same order,
    frames numbered consecutively): values per bone `(T, dofs)`, or None to use the general
    parser, which also locates any error."""
    data = [t for t in (x.strip() for x in lines) if t and t[0] not in "#:"]
    if not data or not _is_frame_number(data[0]):
        return None
    block = next((i for i in range(1, len(data)) if _is_frame_number(data[i])), len(data))
    if len(data) % block:
        return None
    frames = len(data) // block
    numbers = data[0::block]
    if not all(_is_frame_number(n) for n in numbers):
        return None
    first = int(numbers[0])
    if [int(n) for n in numbers] != list(range(first, first + frames)):
        return None
    values: dict[str, np.ndarray] = {}
    for i in range(1, block):
        rows = [line.split() for line in data[i::block]]
        name = rows[0][0]
        if name not in dof_count or name in values or any(r[0] != name for r in rows):
            return None
        try:
            arr = np.array([r[1:] for r in rows], dtype=np.float64)
        except ValueError:  # ragged or not numeric
            return None
        if arr.shape != (frames, dof_count[name]) or not np.isfinite(arr).all():
            return None
        values[name] = arr
    if set(values) != {n for n, c in dof_count.items() if c}:
        return None
    values.setdefault("root", np.zeros((frames, 0)))  # the frame count, if no bone has dofs
    return values


def _is_frame_number(word: str) -> bool:
    """An AMC frame number line: ASCII digits only ("³".isdigit() is True but int() refuses it)."""
    return word.isascii() and word.isdigit()


def _raise_bad_number(path: Path, lines: list[str], bone: str, frame_lines: list[int]) -> None:
    """Find and report the first non-numeric or non-finite value of `bone` (slow path)."""
    for number in range(frame_lines[0], len(lines) + 1):
        words = lines[number - 1].split("#", 1)[0].split()
        if words and words[0] == bone:
            for word in words[1:]:
                try:
                    ok = math.isfinite(float(word))
                except ValueError:
                    ok = False
                if not ok:
                    raise InputError(f"bone {bone!r}: not a finite number: {word!r}", path, number)
    raise InputError(f"bone {bone!r}: bad values", path)


def _dof_rotation(dofs: tuple[str, ...], values: np.ndarray, to_rad: float) -> np.ndarray | None:
    """Rotation matrices `(T, 3, 3)` of the rotational dofs, applied in listed order; None if none."""
    axes = "".join(d[1] for d in dofs if d[0] == "r")
    if not axes:
        return None
    cols = [k for k, d in enumerate(dofs) if d[0] == "r"]
    # extrinsic: rotations about the fixed axes in the listed order
    return euler_matrices(axes, values[:, cols] * to_rad, intrinsic=False)


def _axis_matrix(order: str, xyz_angles: np.ndarray) -> np.ndarray:
    """C `(3, 3)`: rotations by `xyz_angles` (about X, Y, Z, radians) applied in `order`."""
    angles = np.array([xyz_angles["XYZ".index(a)] for a in order])
    return euler_matrices(order, angles[None], intrinsic=False)[0]


def _dof_translation(dofs: tuple[str, ...], values: np.ndarray) -> np.ndarray:
    out = np.zeros((values.shape[0], 3))
    for k, d in enumerate(dofs):
        if d in ("tx", "ty", "tz"):
            out[:, _AXES.index(d[1])] = values[:, k]
    return out


def amc_positions(skeleton: AsfSkeleton, values: dict[str, np.ndarray], to_rad: float) -> np.ndarray:
    """Acclaim FK: positions `(T, 1 + B, 3)` file units of the root and every bone end."""
    frames = next(iter(values.values())).shape[0]
    count = 1 + len(skeleton.bones)
    pos = np.zeros((frames, count, 3))
    rot = np.zeros((frames, count, 3, 3))
    root = skeleton.root
    rv = values.get("root", np.zeros((frames, len(root.order))))
    pos[:, 0] = root.position + _dof_translation(root.order, rv)
    c_root = _axis_matrix(root.axis, root.orientation)
    m_root = _dof_rotation(root.order, rv, to_rad)
    if m_root is None:
        m_root = np.broadcast_to(np.eye(3), (frames, 3, 3))
    rot[:, 0] = c_root @ m_root @ c_root.T
    index = {"root": 0}
    for k, bone in enumerate(skeleton.bones, start=1):
        index[bone.name] = k
        p = index[bone.parent]
        c = _axis_matrix(bone.axis_order, bone.axis)
        bv = values.get(bone.name)
        m = None if bv is None else _dof_rotation(bone.dofs, bv, to_rad)
        rot[:, k] = rot[:, p] if m is None else rot[:, p] @ (c @ m @ c.T)
        start = pos[:, p]
        length = np.full(frames, bone.length)
        if bv is not None and any(d[0] == "t" for d in bone.dofs):
            start = start + np.einsum("tij,tj->ti", rot[:, p] @ c, _dof_translation(bone.dofs, bv))
        if bv is not None and "l" in bone.dofs:
            length = length + bv[:, bone.dofs.index("l")]
        pos[:, k] = start + np.einsum("tij,j->ti", rot[:, k], bone.direction) * length[:, None]
    return pos


def _clip(skeleton: AsfSkeleton, positions: np.ndarray, path: Path, fps: float) -> RawClip:
    names = ("root",) + tuple(b.name for b in skeleton.bones)
    index = {n: i for i, n in enumerate(names)}
    parents = (-1,) + tuple(index[b.parent] for b in skeleton.bones)
    rotation = up_rotation(positions, names)
    with np.errstate(over="ignore", invalid="ignore"):
        positions = (positions @ rotation.T) * skeleton.metres_per_unit
    bad = ~np.isfinite(positions).all(axis=(1, 2))
    if bad.any():  # every value is finite, but lengths + translations exceed the float range
        raise InputError(f"frame {int(np.argmax(bad)) + 1}: joint positions overflow (values too large)", path)
    return RawClip(joint_names=names, parents=parents, positions=positions,
                   fps=float(fps), path=path, source="asf/amc",
                   metres_per_unit=skeleton.metres_per_unit, world_rotation=rotation)


def rest_clip(skeleton: AsfSkeleton) -> RawClip:
    """One-frame `RawClip` of the skeleton's rest pose (all AMC values zero), metres, Y-up:
    its bone lengths without reading any motion. fps is a placeholder 1.0."""
    values = {"root": np.zeros((1, len(skeleton.root.order)))}
    values.update({b.name: np.zeros((1, len(b.dofs))) for b in skeleton.bones if b.dofs})
    return _clip(skeleton, amc_positions(skeleton, values, 1.0), skeleton.path, 1.0)


def read_amc(path: str | Path, skeleton: AsfSkeleton, fps: float) -> RawClip:
    """Read an AMC motion on `skeleton` to a `RawClip`: positions `(T, 1 + B, 3)` metres, Y-up.

    fps is required: AMC files store no frame rate (CMU and HDM05 are mostly 120).
    """
    path = Path(path)
    if fps is None or not (fps > 0 and math.isfinite(fps)):
        raise InputError(f"AMC files store no frame rate: pass a positive fps (got {fps})", path)
    values, to_rad = _parse_amc(path, skeleton)
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported by _clip
        positions = amc_positions(skeleton, values, to_rad)
    return _clip(skeleton, positions, path, fps)
