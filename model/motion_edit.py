"""Export edits: the options animators apply to a finished clip before it is written, as pure
`Motion -> Motion` functions, so every exporter (BVH, GLB, NPZ, and any later one) gets them from
one place.

`apply_edits` runs them in a fixed order, each on the output of the one before:

1. `trim(start_s, end_s)`: keep the frames whose time `i / fps` lies in `[start_s, end_s)`
   (original frames, not re-sampled: a trimmed frame equals the original frame exactly).
2. `resample(fps)`: new frames every `1 / fps` seconds from the first frame to the last
   (no extrapolation): local rotations by quaternion slerp, root position and root depth
   linearly, foot contacts from the nearest original frame.
3. `in_place()`: the root's horizontal path (world X and Z) is removed; its height (Y) and
   every rotation are kept, so the performer walks on the spot (Mixamo's "In Place").
4. `prepend_tpose()`: frame 0 becomes the rest pose (every local rotation identity, the
   T-pose facing +Z) standing on the floor, which retargeting tools use to match skeletons.

The root is the hips joint (`skeleton.JOINT_NAMES[0]`, exported as "Hips"): every option that
moves "the root" moves that joint. Times are seconds from the clip's first frame; positions are
metres, as everywhere in `Motion`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from . import skeleton as S

if TYPE_CHECKING:  # model.motion and model.quaternion import torch: the CLI imports this module
    from .motion import Motion  # for ExportEdits while `motionet --help` stays fast

# Times within this many seconds of a frame count as that frame (float text such as "1.1").
TIME_TOLERANCE_S = 1e-6
# Resampling rates above this are refused: beyond any display or engine rate.
MAX_FPS = 1000.0


@dataclass(frozen=True)
class ExportEdits:
    """The export options as given (`--start`, `--end`, `--fps`, `--in-place`, `--tpose-frame`).

    start_s, end_s: seconds from the clip's first frame; None = the clip's start / end.
    fps: output frame rate; None = keep the clip's rate.
    fps_option: the name messages give the output rate (`motionet keypoints` calls it
        --output-fps, as its --fps is the input's rate).
    """

    start_s: float | None = None
    end_s: float | None = None
    fps: float | None = None
    in_place: bool = False
    tpose_frame: bool = False
    fps_option: str = field(default="--fps", compare=False)


@dataclass(frozen=True)
class EditReport:
    """What `apply_edits` did, for the summary.

    frames_in, fps_in: the estimated clip; frames_out, fps_out: what the exporters get.
    first_frame, last_frame: the original frames kept by the trim (inclusive, 0-based).
    applied: one short phrase per option used, in the order applied; empty when none.
    """

    frames_in: int
    fps_in: float
    frames_out: int
    fps_out: float
    first_frame: int
    last_frame: int
    in_place: bool
    tpose_frame: bool
    applied: tuple[str, ...]


def check_edits(edits: ExportEdits, duration_s: float | None = None) -> None:
    """Raise ValueError (a one-line message naming the option) for values no clip accepts, and,
    when `duration_s` (the clip's length `frames / fps`, seconds) is known, for a range outside it."""
    for name, value in (("--start", edits.start_s), ("--end", edits.end_s), (edits.fps_option, edits.fps)):
        if value is not None and not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value}")
    if edits.start_s is not None and edits.start_s < 0:
        raise ValueError(f"--start must be 0 s or later, got {edits.start_s:g} s")
    if edits.end_s is not None and edits.end_s <= 0:
        raise ValueError(f"--end must be after 0 s, got {edits.end_s:g} s")
    if edits.start_s is not None and edits.end_s is not None and edits.start_s >= edits.end_s:
        raise ValueError(f"--start ({edits.start_s:g} s) must be before --end ({edits.end_s:g} s)")
    if edits.fps is not None and not 0 < edits.fps <= MAX_FPS:
        raise ValueError(f"{edits.fps_option} must be above 0 and at most {MAX_FPS:g}, got {edits.fps:g}")
    if duration_s is None:
        return
    if edits.start_s is not None and edits.start_s >= duration_s - TIME_TOLERANCE_S:
        raise ValueError(f"--start {edits.start_s:g} s is beyond the clip, which lasts {duration_s:.2f} s")
    if edits.end_s is not None and edits.end_s > duration_s + TIME_TOLERANCE_S:
        raise ValueError(f"--end {edits.end_s:g} s is beyond the clip, which lasts {duration_s:.2f} s "
                         "(leave --end out to keep the rest)")


def _take(motion: Motion, index: np.ndarray) -> Motion:
    """The frames `index (N,)` of `motion` (every per-frame array, root depth included)."""
    depth = None if motion.root_depth is None else np.asarray(motion.root_depth)[index]
    return motion.with_(rotations=motion.rotations[index], root_positions=motion.root_positions[index],
                        contacts=motion.contacts[index], root_depth=depth)


def trim_range(num_frames: int, fps: float, start_s: float | None, end_s: float | None) -> tuple[int, int]:
    """The frames `[first, stop)` whose times `i / fps` lie in `[start_s, end_s)` (None = open end);
    ValueError when that range holds no frame."""
    first = 0 if start_s is None else max(0, math.ceil(start_s * fps - TIME_TOLERANCE_S * fps))
    stop = num_frames if end_s is None else min(num_frames, math.ceil(end_s * fps - TIME_TOLERANCE_S * fps))
    if stop <= first:
        shown = f"{0.0 if start_s is None else start_s:g}-{'end' if end_s is None else f'{end_s:g}'} s"
        raise ValueError(f"--start/--end {shown} holds no frame of the {fps:g} fps clip")
    return first, stop


def trim(motion: Motion, start_s: float | None, end_s: float | None) -> Motion:
    """The original frames with times in `[start_s, end_s)` seconds (see `trim_range`)."""
    first, stop = trim_range(motion.num_frames, motion.fps, start_s, end_s)
    return _take(motion, np.arange(first, stop))


def resample_times(num_frames: int, fps_in: float, fps_out: float) -> np.ndarray:
    """Output sample times `(N,)` seconds: `k / fps_out` for every k up to the last input frame's
    time `(num_frames - 1) / fps_in`, so N = floor((num_frames - 1) * fps_out / fps_in) + 1."""
    if num_frames == 0:
        return np.zeros(0)
    count = math.floor((num_frames - 1) * fps_out / fps_in + 1e-9) + 1
    return np.arange(count) / fps_out


def resample(motion: Motion, fps: float) -> Motion:
    """`motion` at `fps` frames per second over the same span (see `resample_times`).

    Rotations `(T, 17, 4)` by slerp between the two neighbouring frames (scipy's `Slerp`, per
    joint), root positions `(T, 3)` m and root depth linearly, contacts `(T, 2)` from the nearest
    frame (they are per-frame decisions, not quantities to blend). Where a new time falls on an
    old frame, that frame is reproduced to round-off.
    """
    from scipy.spatial.transform import Slerp

    from . import quaternion as Q

    T = motion.num_frames
    times = resample_times(T, motion.fps, fps)
    if T < 2:
        return motion.with_(fps=float(fps))
    src = np.arange(T) / motion.fps
    times = np.minimum(times, src[-1])  # the last sample may overshoot by round-off
    rotations = np.empty((len(times), S.NUM_JOINTS, 4))
    for j in range(S.NUM_JOINTS):
        slerp = Slerp(src, Q.to_scipy(motion.rotations[:, j]))
        rotations[:, j] = Q.from_scipy(slerp(times), (len(times),))
    rotations = Q.np_qcontinuous(rotations)  # keep w's sign steady: exporters expect smooth curves
    roots = np.stack([np.interp(times, src, motion.root_positions[:, k]) for k in range(3)], axis=-1)
    nearest = np.clip(np.floor(times * motion.fps + 0.5).astype(int), 0, T - 1)
    depth = None if motion.root_depth is None else np.interp(times, src, np.asarray(motion.root_depth))
    return motion.with_(rotations=rotations, root_positions=roots, contacts=motion.contacts[nearest],
                        root_depth=depth, fps=float(fps))


def in_place(motion: Motion, xz: tuple[float, float] | None = None) -> Motion:
    """The root's horizontal motion removed: world X and Z held at `xz` metres (default: the
    first frame's), Y (height) and every rotation kept, facing included."""
    if motion.num_frames == 0:
        return motion
    roots = np.array(motion.root_positions, dtype=np.float64)
    hold = roots[0, [0, 2]] if xz is None else np.asarray(xz, dtype=np.float64)
    roots[:, [0, 2]] = hold
    return motion.with_(root_positions=roots)


def standing_root_height(bones: np.ndarray) -> float:
    """Root (hips) height in metres when the T-pose of `bones (10,)` m stands on a floor at y = 0:
    the ankle centres sit `skeleton.ANKLE_HEIGHT_FRACTION` of the stature above it, as in
    `model.postprocess.world`."""
    bones = np.asarray(bones, dtype=np.float64)
    ankle_below_root = -S.tpose_positions(bones)[S.JOINT_INDEX["right_ankle"], 1]
    return float(ankle_below_root + S.ANKLE_HEIGHT_FRACTION * S.stature(bones))


def prepend_tpose(motion: Motion, root_height: float | None = None) -> Motion:
    """A rest-pose frame added before frame 0: every local rotation identity (the T-pose facing
    +Z, which is the BVH/GLB rest pose), the root at the first frame's X and Z and at
    `root_height` metres (default: the first frame's height), both feet in contact, root depth
    copied from the first frame. The clip becomes one frame longer; `fps` is unchanged."""
    if motion.num_frames == 0:
        raise ValueError("--tpose-frame needs at least one frame")
    from . import quaternion as Q

    root = np.array(motion.root_positions[:1], dtype=np.float64)
    if root_height is not None:
        root[0, 1] = root_height
    rest = Q.np_qidentity((1, S.NUM_JOINTS))
    depth = None
    if motion.root_depth is not None:
        depth = np.concatenate([np.asarray(motion.root_depth)[:1], motion.root_depth])
    return motion.with_(
        rotations=np.concatenate([rest, motion.rotations]),
        root_positions=np.concatenate([root, motion.root_positions]),
        contacts=np.concatenate([np.ones((1, 2)), motion.contacts]),
        root_depth=depth,
    )


def apply_edits(motion: Motion, edits: ExportEdits, on_floor: bool = True) -> tuple[Motion, EditReport]:
    """`edits` applied to `motion` in the module's order; returns the motion for the exporters
    and a report. Raises ValueError (one line, naming the option) for values the clip refuses.

    on_floor: the motion is in the world frame of `model.postprocess.world.to_world` (floor at
    y = 0, start at X = Z = 0): `--in-place` then holds the root at X = Z = 0 and the T-pose frame
    stands on the floor. False (camera space): the first frame's X/Z and height are used instead.
    """
    check_edits(edits, motion.duration)
    applied: list[str] = []
    first, stop = 0, motion.num_frames
    out = motion
    if edits.start_s is not None or edits.end_s is not None:
        first, stop = trim_range(motion.num_frames, motion.fps, edits.start_s, edits.end_s)
        out = _take(out, np.arange(first, stop))
        applied.append(f"trimmed to frames {first}-{stop - 1} ({first / motion.fps:.2f}-"
                       f"{(stop - 1) / motion.fps:.2f} s)")
    if edits.fps is not None and edits.fps != motion.fps:
        frames_before = out.num_frames
        out = resample(out, edits.fps)
        applied.append(f"resampled {motion.fps:g} -> {edits.fps:g} fps ({frames_before} -> "
                       f"{out.num_frames} frames)")
    if edits.in_place:
        out = in_place(out, (0.0, 0.0) if on_floor else None)
        applied.append("in place (root X/Z held" + (" at 0)" if on_floor else " at the first frame's)"))
    if edits.tpose_frame:
        out = prepend_tpose(out, standing_root_height(out.bones) if on_floor else None)
        applied.append("T-pose frame 0 added")
    report = EditReport(
        frames_in=motion.num_frames, fps_in=float(motion.fps), frames_out=out.num_frames,
        fps_out=float(out.fps), first_frame=first, last_frame=stop - 1, in_place=edits.in_place,
        tpose_frame=edits.tpose_frame, applied=tuple(applied),
    )
    return out, report
