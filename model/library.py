"""The motion library training samples are drawn from: every mocap clip of a folder, read,
mapped to the 17 joints (model.mocap.rig_mapper, with an optional user joint map), resampled to
the model frame rate and reduced to rotations, root trajectory, bone lengths and contacts.
Built once and cached as one NPZ per source file.

A folder may hold files that cannot be used (unreadable, a NaN, not a humanoid, too short):
they are skipped and listed with their reason in `MotionLibrary.skipped`, unless `strict`, which
refuses on the first; only a folder with nothing usable left is refused."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable

import numpy as np

from .errors import InputError

if TYPE_CHECKING:
    from .mocap.rig_mapper import JointMap

# The shared mocap of this project's checkout (`../shared/data/mocap/{train,val}`), the default
# training and validation data of `motionet train`, `motionet evaluate` and the weight averaging.
SHARED_MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mocap"

MODEL_FPS = 30.0  # model frame rate: the natural rate of video
MOCAP_SUFFIXES = (".bvh", ".amc")
# Sources whose joint positions come from a retargeted rig with wrong proportions
# (shared/README.md): their rotations are used, their bone lengths are not.
RETARGETED_SOURCES = ("cmu_bvh_iclone_retargeted", "cmu_bvh_daz_gpmat")
CACHE_VERSION = "4"  # 2: the structural rig mapper; 3: contacts from the toes too; 4: held through crouches


@dataclass(frozen=True)
class LibraryClip:
    """One clip at MODEL_FPS: rotations `(T, 17, 4)`, root `(T, 3)` m, contacts `(T, 2)` bool,
    bones `(10,)` m, and whether those bones are a real performer's."""

    name: str
    subject: str
    rotations: np.ndarray
    root_positions: np.ndarray
    contacts: np.ndarray
    bones: np.ndarray
    real_skeleton: bool

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])


@dataclass(frozen=True)
class SkippedFile:
    """A mocap file left out of a library, and why (one line)."""

    path: Path
    reason: str


@dataclass(frozen=True)
class MotionLibrary:
    clips: tuple[LibraryClip, ...]
    skipped: tuple[SkippedFile, ...] = ()

    @property
    def num_frames(self) -> int:
        return sum(c.num_frames for c in self.clips)

    def skeleton_bank(self) -> np.ndarray:
        """`(K, 10)` bone vectors of the distinct real performers (metres)."""
        seen: dict[str, np.ndarray] = {}
        for c in self.clips:
            if c.real_skeleton:
                seen.setdefault(c.subject, c.bones)
        if not seen:  # a user library of retargeted rigs only: use what there is
            seen = {c.subject: c.bones for c in self.clips}
        return np.stack(list(seen.values()))

    def subjects(self) -> list[str]:
        return sorted({c.subject for c in self.clips})


def find_mocap_files(root: Path) -> list[Path]:
    """All BVH and AMC files under `root`, sorted."""
    root = Path(root)
    if not root.exists():
        raise InputError("mocap folder does not exist", root)
    files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.suffix.lower() in MOCAP_SUFFIXES)
    if not files:
        raise InputError("no .bvh or .amc mocap files found", root)
    return files


def _manifest_info(root: Path) -> dict[Path, tuple[float, str, str, str]]:
    """Resolved path -> (fps, subject, source, split) from a manifest.csv at or above `root`."""
    from .mocap import read_manifest

    for folder in [root, *root.parents][:5]:
        manifest = folder / "manifest.csv"
        if manifest.is_file():
            return {
                (manifest.parent / e.path).resolve(): (e.fps, e.subject, e.source, e.split)
                for e in read_manifest(manifest)
            }
    return {}


def _cache_key(path: Path, fps: float | None, joint_map: "JointMap | None" = None) -> str:
    stat = path.stat()
    mapping = "" if joint_map is None else repr((sorted(joint_map.joints.items()), joint_map.units))
    text = f"{CACHE_VERSION}|{path.resolve()}|{stat.st_size}|{stat.st_mtime_ns}|{fps}|{MODEL_FPS}|{mapping}"
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def load_clip(path: Path, fps: float | None, subject: str, source: str,
              joint_map: "JointMap | None" = None) -> LibraryClip:
    """Read one mocap file and reduce it to a LibraryClip at MODEL_FPS. InputError (one line
    naming the file) for anything that makes it unusable."""
    from .mocap import map_rig, read_mocap
    from .mocap.features import extract_features

    raw = read_mocap(path, fps=fps)
    mapped = map_rig(raw, joint_map)
    try:
        feats = extract_features(mapped.positions, raw.fps, target_fps=MODEL_FPS, toes=mapped.toes)
    except ValueError as exc:  # e.g. a degenerate rig whose mapped joints coincide
        raise InputError(f"cannot reduce to training features: {exc}", path) from None
    return LibraryClip(
        name=path.stem,
        subject=subject,
        rotations=feats.rotations.astype(np.float32),
        root_positions=feats.root_positions.astype(np.float32),
        contacts=feats.contacts.astype(bool),
        bones=feats.bones.astype(np.float32),
        real_skeleton=source not in RETARGETED_SOURCES,
    )


def _save_cached(path: Path, clip: LibraryClip) -> None:
    # A unique temp name: several training processes (torchrun) may fill the cache at once.
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
    np.savez(tmp, name=clip.name, subject=clip.subject, rotations=clip.rotations,
             root_positions=clip.root_positions, contacts=clip.contacts, bones=clip.bones,
             real_skeleton=clip.real_skeleton)
    os.replace(tmp, path)


def _load_cached(path: Path) -> LibraryClip:
    with np.load(path) as z:
        return LibraryClip(str(z["name"]), str(z["subject"]), z["rotations"], z["root_positions"],
                           z["contacts"], z["bones"], bool(z["real_skeleton"]))


def build_library(
    roots: Iterable[Path],
    fps: float | None = None,
    cache_dir: Path | None = None,
    min_frames: int = 16,
    progress: Callable[[int, int, str], None] | None = None,
    joint_map: "JointMap | None" = None,
    strict: bool = False,
) -> MotionLibrary:
    """Read every mocap file under `roots` into a MotionLibrary.

    fps: frame rate for files that store none (AMC) and no manifest gives; a manifest.csv at or
    above a root supplies per-file fps, subject and source (the shared data has one).
    joint_map: the user's overrides for every file (model.mocap.rig_mapper.JointMap).
    strict: raise on the first unusable file instead of skipping it. Raises InputError when no
    file is usable, naming the first skipped file and its reason.
    """
    entries: list[tuple[Path, float | None, str, str]] = []
    for root in roots:
        root = Path(root)
        info = _manifest_info(root if root.is_dir() else root.parent)
        for path in find_mocap_files(root):
            m = info.get(path.resolve())
            if m is not None:
                entries.append((path, m[0], m[1], m[2]))
            else:
                entries.append((path, fps, path.parent.name, path.parent.name))
    clips = []
    skipped: list[SkippedFile] = []
    for i, (path, clip_fps, subject, source) in enumerate(entries):
        if progress:
            progress(i, len(entries), path.name)
        try:
            clip = _library_clip(path, clip_fps, subject, source, cache_dir, joint_map)
            if clip.num_frames < min_frames:
                raise InputError(f"only {clip.num_frames} frames at {MODEL_FPS:g} fps (at least {min_frames} needed)", path)
        except InputError as exc:
            if strict:
                raise
            skipped.append(SkippedFile(path, exc.detail))
            continue
        clips.append(clip)
    if progress:
        progress(len(entries), len(entries), "")
    if not clips:
        first = skipped[0] if skipped else None
        why = f"; e.g. {first.path}: {first.reason}" if first else ""
        raise InputError(f"no usable mocap: all {len(entries)} files were skipped{why}",
                         Path(next(iter(roots), ".")))
    return MotionLibrary(tuple(clips), tuple(skipped))


def _library_clip(path: Path, fps: float | None, subject: str, source: str, cache_dir: Path | None,
                  joint_map: "JointMap | None") -> LibraryClip:
    """One file's LibraryClip, from the cache when it holds it."""
    cached = None
    if cache_dir is not None:
        cache_dir.mkdir(parents=True, exist_ok=True)
        cached = cache_dir / f"{path.stem}-{_cache_key(path, fps, joint_map)}.npz"
    if cached is not None and cached.exists():
        return _load_cached(cached)
    if path.suffix.lower() == ".amc" and fps is None:
        raise InputError("AMC files store no frame rate: pass --fps", path)
    clip = load_clip(path, fps, subject, source, joint_map)
    if cached is not None:
        _save_cached(cached, clip)
    return clip
