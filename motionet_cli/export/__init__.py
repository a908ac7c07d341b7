"""Exporters: a `Motion` to BVH (rig retargeting), FBX (studio and game-engine pipelines), GLB
(viewers, game engines) or NPZ (analysis).

`export_motion` picks the writer from the output suffix; every writer refuses NaN motion and
writes atomically, and the same Motion always gives a byte-identical file.
"""

from __future__ import annotations

from pathlib import Path

from model.errors import InputError
from model.motion import Motion

from .bvh import ROTATION_ORDERS, UNIT_SCALE, write_bvh
from .fbx import write_fbx
from .glb import write_glb
from .npz import write_npz

SUPPORTED_SUFFIXES: tuple[str, ...] = (".bvh", ".fbx", ".glb", ".npz")

__all__ = [
    "ROTATION_ORDERS",
    "SUPPORTED_SUFFIXES",
    "UNIT_SCALE",
    "export_motion",
    "write_bvh",
    "write_fbx",
    "write_glb",
    "write_npz",
]


def export_motion(motion: Motion, path: str | Path, units: str = "cm", world: dict | None = None) -> Path:
    """Write `motion` to `path` in the format its suffix names (case-insensitive); returns the path.

    units applies to BVH only ("cm" or "m"); FBX is always centimetres (its own unit declared in the
    file, so importers scale it), GLB and NPZ always metres.
    world: how the world frame was found (`WorldAlignment.to_dict()`), kept in the NPZ's JSON.
    Raises InputError for an unsupported suffix or units, or a missing output folder.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        shown = f"'{path.suffix}'" if path.suffix else "no suffix"
        raise InputError(
            f"unsupported output format ({shown}); supported suffixes: {', '.join(SUPPORTED_SUFFIXES)}",
            path,
        )
    if units not in UNIT_SCALE:
        raise InputError(f"unsupported units {units!r} (use one of: {', '.join(UNIT_SCALE)})", path)
    if not path.parent.is_dir():
        raise InputError(f"output folder {str(path.parent)!r} does not exist", path)
    if suffix == ".bvh":
        write_bvh(motion, path, units=units)
    elif suffix == ".fbx":
        write_fbx(motion, path)
    elif suffix == ".glb":
        write_glb(motion, path)
    else:
        write_npz(motion, path, world=world)
    return path
