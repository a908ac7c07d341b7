"""A run's outputs written all or nothing: every exported file, its sidecars and the saved
keypoints are staged in hidden folders beside their targets and renamed into place only once
all of them are complete, so an error or Ctrl-C never leaves a partial output behind.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from model.keypoints import Keypoints2D

if TYPE_CHECKING:
    from model.motion import Motion
    from model.postprocess.world import WorldAlignment


@contextlib.contextmanager
def _staging_dirs() -> Iterator[list[Path]]:
    """Yield a list to register staging folders in; they are removed on the way out, whatever
    happens (after a successful commit they are empty)."""
    dirs: list[Path] = []
    try:
        yield dirs
    finally:
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)


def write_outputs(
    motion: Motion,
    outputs: Sequence[Path],
    units: str,
    keypoints: Keypoints2D | None = None,
    keypoints_dir: Path | None = None,
    keypoints_stem: str | None = None,
    world_alignment: WorldAlignment | None = None,
    world_notes: Mapping[str, object] | None = None,
) -> tuple[Path, ...]:
    """Export `motion` to every output (and the keypoints as OpenPose JSON), all or nothing.

    Each output is written under its own name into a hidden staging folder beside its target,
    so files an exporter writes next to its output (the NPZ's `<stem>.json` summary) are
    caught too. Only when every output is complete are the files renamed into place; an error
    or Ctrl-C before that leaves no output behind and the staging folders are removed.
    Keypoint files are named `<keypoints_stem>_<frame:012d>_keypoints.json`, as OpenPose names
    them after the video. Returns every path written, outputs first.
    """
    return write_people_outputs([PersonOutputs(motion, tuple(outputs), keypoints, keypoints_dir, keypoints_stem,
                                               world_alignment, dict(world_notes or {}))], units)[0]


@dataclass(frozen=True)
class PersonOutputs:
    """One person's motion and where it goes (see `write_outputs`)."""

    motion: Motion
    outputs: tuple[Path, ...]
    keypoints: Keypoints2D | None = None
    keypoints_dir: Path | None = None
    keypoints_stem: str | None = None
    world_alignment: WorldAlignment | None = None  # how the world frame was found (NPZ metadata)
    # What else the run decided of the camera and the world frame, kept beside it in the NPZ's
    # JSON `world` block (`MotionReport.world_notes`: the network, the focal length and where it
    # came from, the lens, the runs read as their depth mirror, the camera the file names).
    world_notes: Mapping[str, object] = field(default_factory=dict)


def write_people_outputs(people: Sequence[PersonOutputs], units: str) -> list[tuple[Path, ...]]:
    """`write_outputs` for several people of one input, all or nothing across all of them.
    Returns each person's paths written, outputs first."""
    from .export import export_motion

    moves: list[tuple[Path, Path]] = []  # (staged, final)
    owners: list[int] = []  # the person each move is for
    with _staging_dirs() as staging:
        for k, person in enumerate(people):
            for target in person.outputs:
                target.parent.mkdir(parents=True, exist_ok=True)
                stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent))
                staging.append(stage)
                world = None if person.world_alignment is None else person.world_alignment.to_dict()
                if world is not None:
                    world.update(person.world_notes)
                export_motion(person.motion, stage / target.name, units=units, world=world)
                written = sorted(stage.iterdir(), key=lambda p: (p.name != target.name, p.name))
                moves.extend((p, target.parent / p.name) for p in written)
                owners.extend([k] * len(written))
            kp_dir = person.keypoints_dir
            if person.keypoints is not None and kp_dir is not None:
                from detectors.openpose_json import write_openpose_dir

                kp_dir.parent.mkdir(parents=True, exist_ok=True)
                stage = Path(tempfile.mkdtemp(prefix=f".{kp_dir.name}.", suffix=".partial", dir=kp_dir.parent))
                staging.append(stage)
                write_openpose_dir(person.keypoints, stage / kp_dir.name, stem=person.keypoints_stem or kp_dir.name)
                moves.append((stage / kp_dir.name, kp_dir))
                owners.append(-1)  # not listed among the outputs
        for staged, final in moves:
            if staged.is_dir() and final.is_dir():
                final.rmdir()  # validated empty by plan_jobs; os.replace cannot replace a folder
            os.replace(staged, final)
    return [tuple(final for (_, final), owner in zip(moves, owners) if owner == k) for k in range(len(people))]
