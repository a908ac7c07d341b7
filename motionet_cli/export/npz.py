"""NPZ export: every array of the Motion plus world joint positions, for analysis and for
re-import, with a small JSON summary beside it (`<stem>.json`).

Arrays (all SI units):
    bones (10,) m, bone_names (10,), rotations (T, 17, 4) local quaternions w,x,y,z,
    root_positions (T, 3) m, contacts (T, 2) (right, left ankle), fps (), joint_names (17,),
    parents (17,), positions (T, 17, 3) world metres, root_depth (T,) when present, then `extra`.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from model import skeleton as S
from model.motion import Motion
from model.atomic import atomic_path, write_text_atomic

# Fixed zip member timestamp: numpy's savez stamps the current time, which would make two exports
# of the same Motion differ; writing the members ourselves keeps the file byte-identical.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def motion_arrays(motion: Motion, extra: Mapping[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """The named arrays stored in the NPZ, in file order (pure)."""
    arrays: dict[str, np.ndarray] = {
        "bones": np.asarray(motion.bones, dtype=np.float64),
        "bone_names": np.array(S.BONE_NAMES),
        "rotations": np.asarray(motion.rotations, dtype=np.float64),
        "root_positions": np.asarray(motion.root_positions, dtype=np.float64),
        "contacts": np.asarray(motion.contacts, dtype=np.float64),
        "fps": np.array(float(motion.fps)),
        "joint_names": np.array(S.JOINT_NAMES),
        "parents": np.array(S.PARENTS, dtype=np.int64),
        "positions": motion.positions(),
    }
    if motion.root_depth is not None:
        arrays["root_depth"] = np.asarray(motion.root_depth, dtype=np.float64)
    for name, value in (extra or {}).items():
        if name in arrays:
            raise ValueError(f"extra array {name!r} would overwrite a Motion array")
        if not name or "/" in name:
            raise ValueError(f"invalid extra array name {name!r}")
        arrays[name] = np.asarray(value)
    return arrays


def motion_summary(motion: Motion) -> dict:
    """The small JSON summary: frames, fps, duration s, bone lengths m by name, stature m, joints."""
    bones = np.asarray(motion.bones, dtype=np.float64)
    return {
        "frames": motion.num_frames,
        "fps": round(float(motion.fps), 6),
        "duration": round(float(motion.duration), 6),
        "bone_lengths": {name: round(float(v), 6) for name, v in zip(S.BONE_NAMES, bones)},
        "stature": round(S.stature(bones), 6),
        "joint_names": list(S.JOINT_NAMES),
    }


def summary_path(path: str | Path) -> Path:
    """Where the JSON summary of an NPZ at `path` goes: same folder and stem, `.json`."""
    return Path(path).with_suffix(".json")


def write_npz(motion: Motion, path: str | Path, extra: Mapping[str, np.ndarray] | None = None,
              world: dict | None = None) -> None:
    """Write `motion` as an NPZ at `path` and its summary at `<stem>.json` (both atomically).

    extra: more arrays to store (names must not clash with the standard ones).
    world: how the world frame was found (`WorldAlignment.to_dict()`): stored under "world" in
        the JSON, and its gravity estimate as the array `gravity_up_camera (3,)`.
    Raises ValueError for a Motion with NaN/Inf or a bad extra array (nothing is written).
    """
    path = Path(path)
    motion.check_finite()
    extra = dict(extra or {})
    if world is not None and world.get("gravity"):
        extra["gravity_up_camera"] = np.asarray(world["gravity"]["up"], dtype=np.float64)
    arrays = motion_arrays(motion, extra)
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, value in arrays.items():
                info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                with zf.open(info, "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, value, allow_pickle=False)
    summary = motion_summary(motion)
    if world is not None:
        summary["world"] = world
    write_text_atomic(summary_path(path), json.dumps(summary, indent=2) + "\n")
