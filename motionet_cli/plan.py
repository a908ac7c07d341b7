"""What a run will write, checked before any heavy work: output targets, the jobs (one input
and its outputs each), and the inputs' headers.

A typo in an output path fails here in milliseconds, not after minutes of detection: every
target folder is probed by creating a file in it (`os.access` lies on read-only mounts and for
root), each input gets its own outputs, and no output may overwrite an input or another output.
Split from `pipeline.py`, which runs the jobs, so that it reads as the story of a run.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import CliError

if TYPE_CHECKING:  # pulls in OpenCV; keep `motionet --help` fast
    from detectors.video import VideoInfo

DEFAULT_OUTPUT_SUFFIX = ".bvh"


@dataclass(frozen=True)
class Job:
    """One input and everything to write for it."""

    input: Path
    outputs: tuple[Path, ...]
    keypoints_dir: Path | None = None
    preview: Path | None = None  # --preview: side-by-side MP4 (motionet_cli.render.preview)
    plots_dir: Path | None = None  # --plots: folder of PNG plots (motionet_cli.render.plots)


def _probe_writable(folder: Path) -> None:
    """Raise CliError unless a file can be created in `folder` (a real probe: os.access lies on
    read-only mounts and for root)."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".motionet-probe.", dir=folder)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise CliError(f"output folder is not writable ({reason})", folder) from None
    os.close(fd)
    os.unlink(probe)


def _existing_ancestor(folder: Path) -> Path:
    """The nearest folder at or above `folder` that exists (for checking a folder we will create)."""
    p = folder
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_folder_target(folder: Path) -> None:
    """A `-o DIR/` target: an existing writable folder, or creatable under a writable one."""
    if folder.exists():
        if not folder.is_dir():
            raise CliError("output folder is a file, not a folder", folder)
        _probe_writable(folder)
        return
    base = _existing_ancestor(folder)
    if not base.is_dir():
        raise CliError(f"cannot create output folder: {base} is a file", folder)
    _probe_writable(base)


def _check_file_target(path: Path) -> None:
    """A file target: supported suffix, an existing writable parent folder, not a folder itself."""
    from .export import SUPPORTED_SUFFIXES

    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        shown = f"'{path.suffix}'" if path.suffix else "no suffix"
        raise CliError(
            f"unsupported output format ({shown}); use one of {', '.join(SUPPORTED_SUFFIXES)} "
            "or a folder ending with /",
            path,
        )
    parent = path.parent
    if not parent.exists():
        raise CliError("output folder does not exist", parent)
    if not parent.is_dir():
        raise CliError("output folder is a file, not a folder", parent)
    _probe_writable(parent)


def is_folder_target(path_text: str) -> bool:
    """`-o` names a folder when it ends with a path separator or is an existing folder."""
    return path_text.endswith(("/", os.sep)) or Path(path_text).is_dir()


def plan_jobs(
    inputs: Sequence[Path],
    outputs: Sequence[str],
    keypoints_dir: Path | None = None,
    stem_of=lambda p: Path(p).stem,
    preview: str | None = None,
    plots_dir: Path | None = None,
) -> list[Job]:
    """Map each input to its output paths and check them all before any heavy work.

    outputs: the `-o` values as typed (a trailing "/" marks a folder). A folder gives
    `FOLDER/<stem>.bvh` per input; a file is allowed with one input only. With several inputs
    `keypoints_dir` gets one subfolder per input. `preview` (as typed) is an .mp4 file, or a
    folder for `FOLDER/<stem>.mp4` (required with several inputs); `plots_dir` gets one
    subfolder per input when there are several. Raises CliError naming the offending path.
    """
    if not outputs:
        raise CliError("no output given; pass -o OUT.bvh (or .fbx, .glb, .npz) or -o FOLDER/")
    several = len(inputs) > 1
    file_targets = [o for o in outputs if not is_folder_target(o)]
    if several and file_targets:
        raise CliError(
            f"{len(inputs)} inputs need an output folder (-o FOLDER/), not a file name",
            file_targets[0],
        )
    for o in outputs:
        if is_folder_target(o):
            _check_folder_target(Path(o))
        else:
            _check_file_target(Path(o))

    stems = [stem_of(p) for p in inputs]
    if several and len(set(stems)) != len(stems):
        dup = next(s for s in stems if stems.count(s) > 1)
        clash = next(p for p, s in zip(inputs, stems, strict=True) if s == dup)
        raise CliError(f"two inputs have the same name '{dup}'; their outputs would collide", clash)

    if keypoints_dir is not None:
        if several:  # each stem names a subfolder: "..", "." or a separator would escape it
            for p, s in zip(inputs, stems, strict=True):
                if s in ("", ".", "..") or "/" in s or os.sep in s:
                    raise CliError(f"input name {s!r} cannot name a --save-keypoints subfolder; rename the file", p)
        kp_dirs = [keypoints_dir / s for s in stems] if several else [keypoints_dir]
        for d in kp_dirs:
            if d.exists() and (not d.is_dir() or any(d.iterdir())):
                raise CliError("--save-keypoints folder exists and is not empty; pass a new or empty folder", d)
        _check_folder_target(keypoints_dir)
    else:
        kp_dirs = [None] * len(inputs)

    jobs: list[Job] = []
    seen: dict[Path, Path] = {}
    input_set = {Path(p).resolve() for p in inputs}
    for inp, stem, kp_dir in zip(inputs, stems, kp_dirs, strict=True):
        paths: list[Path] = []
        for o in outputs:
            target = Path(o) / f"{stem}{DEFAULT_OUTPUT_SUFFIX}" if is_folder_target(o) else Path(o)
            key = target.resolve()
            if key in input_set:
                raise CliError("output would overwrite an input", target)
            if key in seen:
                raise CliError("the same output is given twice", target)
            seen[key] = target
            paths.append(target)
        jobs.append(Job(input=Path(inp), outputs=tuple(paths), keypoints_dir=kp_dir))
    if preview is not None or plots_dir is not None:
        jobs = _plan_views(jobs, stems, preview, plots_dir, seen, input_set)
    return jobs


PREVIEW_SUFFIX = ".mp4"


def _plan_views(
    jobs: list[Job], stems: list[str], preview: str | None, plots_dir: Path | None,
    seen: dict[Path, Path], input_set: set[Path],
) -> list[Job]:
    """Add the --preview file and --plots folder to each job (checked like the outputs)."""
    import dataclasses
    import importlib.util

    several = len(jobs) > 1
    previews: list[Path | None] = [None] * len(jobs)
    if preview is not None:
        if is_folder_target(preview):
            _check_folder_target(Path(preview))
            previews = [Path(preview) / f"{s}{PREVIEW_SUFFIX}" for s in stems]
        elif several:
            raise CliError(f"{len(jobs)} inputs need a --preview folder (--preview FOLDER/), not a file name", preview)
        else:
            target = Path(preview)
            if target.suffix.lower() != PREVIEW_SUFFIX:
                shown = f"'{target.suffix}'" if target.suffix else "no suffix"
                raise CliError(f"--preview writes an MP4 video; the name must end in .mp4 (got {shown})", target)
            if not target.parent.is_dir():
                raise CliError("--preview folder does not exist", target.parent)
            _probe_writable(target.parent)
            previews = [target]
        for p in previews:
            key = p.resolve()
            if key in input_set:
                raise CliError("--preview would overwrite an input", p)
            if key in seen:
                raise CliError("--preview is also given as an output", p)
    plots: list[Path | None] = [None] * len(jobs)
    if plots_dir is not None:
        if importlib.util.find_spec("matplotlib") is None:
            raise CliError("--plots needs matplotlib (pip install matplotlib)")
        _check_folder_target(plots_dir)
        plots = [plots_dir / s for s in stems] if several else [plots_dir]
    return [dataclasses.replace(j, preview=pv, plots_dir=pl) for j, pv, pl in zip(jobs, previews, plots, strict=True)]


def check_video(path: Path) -> VideoInfo:
    """Open `path`'s header (cheap) and return its VideoInfo; CliError/InputError if unusable."""
    if not path.exists():
        raise CliError("no such file", path)
    if path.is_dir():
        raise CliError("is a folder, not a video (for OpenPose JSON use `motionet keypoints`)", path)
    from detectors.video import open_video
    from model.errors import InputError

    try:
        info = open_video(path)
    except InputError:
        raise
    except Exception as exc:  # a decoder failing on a non-video file is the user's input, not a bug
        raise CliError(f"not a readable video ({type(exc).__name__}: {exc})", path) from exc
    if getattr(info, "width", 1) <= 0 or getattr(info, "height", 1) <= 0:
        raise CliError("not a readable video (no picture size)", path)
    return info


def check_keypoints_dir(path: Path) -> None:
    """An existing folder (its content is checked by the OpenPose reader, file by file)."""
    if not path.exists():
        raise CliError("no such folder", path)
    if not path.is_dir():
        raise CliError("is not a folder (pass the folder of OpenPose *_keypoints.json files)", path)


def parse_image_size(text: str) -> tuple[int, int]:
    """`"1920x1080"` -> (1920, 1080); CliError for anything else."""
    parts = text.lower().replace("×", "x").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise CliError(f"--image-size must look like 1920x1080, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise CliError(f"--image-size must be positive, got {text!r}")
    return w, h
