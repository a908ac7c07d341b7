"""Mocap file readers (BVH, Acclaim ASF/AMC) and the mapping of their rigs onto the 17-joint
skeleton.

    clip = read_mocap(path)            # RawClip: (T, J, 3) metres, Y-up, the file's own joints
    mapped = map_rig(clip)             # MappedClip: (T, 17, 3) metres, model.skeleton order,
                                       # with the RigMapping found (units, up axis, sources)

Frame rate: `fps` argument, else the `fps` column of the nearest `manifest.csv` above the file
that lists it (the project's mocap manifest is authoritative: some headers are wrong and AMC
has none), else the BVH header; an AMC with neither raises InputError.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from model.errors import InputError
from model.mocap.asf_amc import AsfSkeleton, read_amc, read_asf, rest_clip
from model.mocap.bvh import read_bvh
from model.mocap.clip import RawClip
from model.mocap.joint_map import to_skeleton17, toes
from model.mocap.rig_mapper import JointMap, MappedClip, NotHumanoid, RigMapping, map_rig, read_joint_map

__all__ = [
    "AsfSkeleton", "JointMap", "ManifestEntry", "MappedClip", "NotHumanoid", "RawClip", "RigMapping",
    "find_asf", "manifest_fps", "map_rig", "read_amc", "read_asf", "read_bvh", "read_joint_map",
    "read_manifest", "read_mocap", "rest_clip", "to_skeleton17", "toes",
]

MANIFEST_NAME = "manifest.csv"
_MANIFEST_COLUMNS = ("path", "source", "format", "subject", "frames", "fps", "split")


@dataclass(frozen=True)
class ManifestEntry:
    """One row of a mocap manifest. path: absolute (the CSV's path joined to its folder)."""

    path: Path
    source: str
    format: str
    subject: str
    frames: int
    fps: float
    split: str


def read_manifest(path: str | Path) -> list[ManifestEntry]:
    """Rows of a mocap `manifest.csv` (columns path, source, format, subject, frames, fps, split;
    others ignored). Raises InputError naming the file and line of a bad row."""
    path = Path(path)
    try:
        handle = path.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read manifest: {exc.strerror or exc}", path) from None
    entries = []
    with handle:
        reader = csv.DictReader(handle)
        missing = [c for c in _MANIFEST_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise InputError(f"manifest lacks columns: {', '.join(missing)}", path, 1)
        for row in reader:
            line = reader.line_num
            try:
                frames = int(row["frames"])
                fps = float(row["fps"])
            except (TypeError, ValueError):
                raise InputError(f"bad frames/fps: {row.get('frames')!r}, {row.get('fps')!r}", path, line) from None
            if frames < 0 or not fps > 0 or not row["path"]:
                raise InputError("frames must be >= 0, fps > 0 and path non-empty", path, line)
            entries.append(ManifestEntry(
                path=(path.parent / row["path"]).resolve(),
                source=row["source"], format=row["format"], subject=row["subject"],
                frames=frames, fps=fps, split=row["split"],
            ))
    return entries


@lru_cache(maxsize=8)
def _manifest_index(manifest: Path, mtime_ns: int) -> dict[Path, ManifestEntry]:
    return {e.path: e for e in read_manifest(manifest)}


def manifest_fps(path: str | Path) -> float | None:
    """fps of `path` in the nearest `manifest.csv` in its folder or above that lists it; None
    when no manifest lists it."""
    path = Path(path).resolve()
    for folder in path.parents:
        manifest = folder / MANIFEST_NAME
        if manifest.is_file():
            entry = _manifest_index(manifest, manifest.stat().st_mtime_ns).get(path)
            if entry is not None:
                return entry.fps
    return None


def find_asf(amc: str | Path) -> Path:
    """The ASF of an AMC: the only .asf in its folder, else the one whose name is the longest
    prefix of the AMC's name ("01.asf" for "01_02.amc"). InputError when none or ambiguous."""
    amc = Path(amc)
    candidates = sorted(p for p in amc.parent.iterdir() if p.suffix.lower() == ".asf") if amc.parent.is_dir() else []
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise InputError("no .asf skeleton file next to this AMC", amc)
    stem = amc.stem.lower()
    matching = [p for p in candidates if stem.startswith(p.stem.lower())]
    if matching:
        longest = max(len(p.stem) for p in matching)
        best = [p for p in matching if len(p.stem) == longest]
        if len(best) == 1:
            return best[0]
    raise InputError(f"several .asf files ({', '.join(p.name for p in candidates)}) and none is the "
                     "one prefix of this AMC's name", amc)


def read_mocap(path: str | Path, fps: float | None = None) -> RawClip:
    """Read a .bvh or .amc (with its .asf) to a `RawClip`; fps as in the module docstring."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".bvh", ".amc"):
        hint = " (an ASF holds only the skeleton: pass its .amc)" if suffix == ".asf" else ""
        raise InputError(f"unsupported mocap format {path.suffix!r}: expected .bvh or .amc{hint}", path)
    if not path.is_file():
        raise InputError("file not found", path)
    if fps is None:
        fps = manifest_fps(path)
    if suffix == ".bvh":
        return read_bvh(path, fps=fps)
    if fps is None:
        raise InputError("AMC files store no frame rate and no manifest.csv lists this file: pass fps", path)
    return read_amc(path, read_asf(find_asf(path)), fps)
