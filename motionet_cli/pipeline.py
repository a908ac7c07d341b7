"""The video/keypoints -> animation pipeline as plain functions.

    keypoints (decode + detect, or read OpenPose JSON)
      -> predictor.predict (camera frame, metres, skeleton at the requested height)
      -> scale_to_height (only if the predictor's skeleton is off the requested height)
      -> to_world (unless camera space) -> foot_ik (if on) -> motion.check_finite()
      -> export edits (`model.motion_edit`: --start/--end, --fps, --in-place, --tpose-frame)
      -> export to every output, all or nothing

The export edits are one call between the estimate and the exporters, so every format gets
them; --preview and --plots show the whole estimate, frame for frame with the input.

Validation (`plan.py`: `plan_jobs`, `check_video`, `check_keypoints_dir`) runs before any
heavy work, so a typo in an output path fails in milliseconds, not after minutes of detection.
Every write goes to a hidden staging folder beside its target, and files are renamed into
place only once every output of an input is complete (`outputs.py`), so an interrupted or
failed run leaves no partial file.

Heavy modules (torch, OpenCV, MediaPipe) are imported inside the functions that need them so
`motionet --help` stays fast.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from detectors import stride as ST
from model.camera_tilt import CameraTilt
from model.keypoints import Keypoints2D
from model import skeleton as S
from model.motion_edit import EditReport, ExportEdits, check_edits

from .errors import CliError, PipelineError
from .outputs import PersonOutputs, write_outputs, write_people_outputs
from .plan import Job
from .progress import Reporter

if TYPE_CHECKING:  # these pull in torch / OpenCV; keep `motionet --help` fast
    from detectors.base import Detector
    from detectors.video import VideoInfo
    from detectors.video_metadata import RecordedCamera
    from model.gravity import GravityEstimate
    from model.motion import Motion
    from model.postprocess.foot_ik import FootIKReport
    from model.postprocess.contacts import ContactReport
    from model.postprocess.planted import PlantedReport
    from model.postprocess.sunk_feet import SunkFeetReport
    from model.postprocess.world import WorldAlignment
    from detectors.scene_lines import FrameKeeper
    from model.lens_distortion import LensDistortion
    from model.scene_focal import SceneFocal
    from model.scene_lines import LineSegments, SceneVertical


class Predictor(Protocol):
    """What the pipeline needs of `model.inference.Predictor`."""

    def predict(
        self,
        kp: Keypoints2D,
        focal_px: float | None = None,
        height_m: float = ...,
        progress: Callable[[int, int], None] | None = None,
        estimate_up: bool = True,
        camera_tilt: CameraTilt | None = None,
        scene_lines: LineSegments | None = None,
        pitch_from_lines: bool = False,
        focal_from_scene: bool = False,
    ) -> Motion: ...

VIDEO_SUFFIXES: tuple[str, ...] = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v")
# Relative stature mismatch above which the pipeline rescales the predictor's skeleton.
HEIGHT_TOLERANCE = 1e-3


# --------------------------------------------------------------------------- options/results


@dataclass(frozen=True)
class PipelineOptions:
    """Post-processing and export choices shared by `motionet video` and `motionet keypoints`.

    height_m: performer's stature in metres; None -> the model's DEFAULT_HEIGHT_M.
    focal_px: focal length in pixels; None -> `model.camera.default_focal_px` (image diagonal).
    focal_35mm: or the focal length as a 35 mm-equivalent length, converted for each clip's frame.
    units: BVH length unit, "cm" or "m" (GLB/NPZ are always metres).
    edits: trim, resampling, in place and T-pose frame, applied to every output
        (`model.motion_edit`).
    camera_tilt: the camera's pitch and roll where the user knows them (`--camera-pitch`,
        `--camera-roll`); they replace the gravity estimate's.
    scene_lines: for video, read the camera's roll from the scene's vertical edges where they
        settle it, and bound its pitch (with `focal_px`: read it) (`detectors.scene_lines`,
        `model.scene_lines`, `gravity.with_scene_vertical`); `--no-scene-lines` turns it off.
    focal_from_scene: without `focal_px`, take the focal length from the scene's horizontal
        edges where they give one (`model.scene_focal`; on by default since bench/RESULTS.md 30,
        `--no-focal-from-scene` turns it off); it is looked for and reported either way.
    floor_levels: where the feet stand steadily at another level (stepped or jumped down off
        something, or up onto it; `postprocess.floor_levels`), hold their contacts there
        (`--floor-levels`); the levels are looked for and reported either way.
    """

    height_m: float | None = None
    focal_px: float | None = None
    focal_35mm: float | None = None  # the focal length as a 35 mm-equivalent length (`--focal 26mm`)
    units: str = "cm"
    foot_ik: bool = True
    camera_space: bool = False
    edits: ExportEdits = ExportEdits()
    camera_tilt: CameraTilt = CameraTilt()
    scene_lines: bool = True
    focal_from_scene: bool = True
    floor_levels: bool = False


@dataclass(frozen=True)
class DetectorOptions:
    """Which 2D detector and person (1 = largest and most persistent, 2 = next, ...) for video."""

    name: str = "blazepose"
    model_path: Path | None = None
    person: int | None = None
    detect_fps: float | None = None  # run the detector at most this often; None = every frame
    max_people: int | None = None  # BlazePose: people tracked per tile; None = the detector's choice
    every_person: bool = False  # --person all: follow everyone found (person is then None)
    parallel_frames: int | None = None  # BlazePose: frames worked on at once; None = its default
    choose_every: int | None = None  # BlazePose: frames between the choose pass's searches; None = its default


@dataclass(frozen=True)
class KeypointsOptions:
    """How to read an OpenPose JSON folder (OpenPose stores neither fps nor image size).
    person: 1 = the largest and most persistent person, as for video; None = that one."""

    fps: float
    image_size: tuple[int, int] | None = None
    person: int | None = None
    layout: str | None = None
    scene_video: Path | None = None  # --scene-video: the source video, for the scene's edges


@dataclass(frozen=True)
class StageTimings:
    """Wall-clock seconds per stage (time.perf_counter)."""

    keypoints_s: float = 0.0  # decode + detect (video) or reading JSON (keypoints)
    network_s: float = 0.0
    postprocess_s: float = 0.0
    export_s: float = 0.0  # exporters, plus --preview / --plots rendering when asked for
    load_s: float = 0.0  # loading the network weights (once per run, charged to the first input)

    @property
    def total_s(self) -> float:
        return self.keypoints_s + self.network_s + self.postprocess_s + self.export_s + self.load_s


@dataclass(frozen=True)
class MotionReport:
    """What the estimation stages decided, for the summary."""

    height_m: float
    height_is_default: bool
    focal_px: float
    focal_is_default: bool
    rescaled: bool
    world_aligned: bool
    foot_ik: bool
    world_alignment: WorldAlignment | None = None  # identity in camera space
    foot_ik_report: FootIKReport | None = None  # None with --no-foot-ik
    contact_report: ContactReport | None = None  # None in camera space
    planted_report: PlantedReport | None = None  # None in camera space
    # The fit to the 2D keypoints: mean reprojection residual before and after, in units of
    # the clip's 2D body scale; None with --no-refine.
    reprojection: tuple[float, float] | None = None
    # Which MotioNet lifted the clip (`model.view_experts`): "default", or "high-view" for a
    # camera estimated to look down more than 30 degrees; "" when the predictor does not say.
    network: str = ""
    # What the scene's vertical edges said of world up (video only; None when not searched).
    scene_vertical: SceneVertical | None = None
    # What its horizontal edges said of the focal length (None when not searched), and whether
    # `focal_px` is theirs (`--focal-from-scene`).
    scene_focal: SceneFocal | None = None
    focal_from_scene: bool = False
    # The 35 mm-equivalent length `focal_px` was given as (`--focal 26mm`) or recorded as, None otherwise.
    focal_35mm: float | None = None
    # Whether `focal_px` is the one the camera recorded in the file (a better default than the
    # diagonal, which the scene's walls still replace), and what the file says of the camera
    # (`detectors.video_metadata`; None when no file was read).
    focal_recorded: bool = False
    recorded_camera: RecordedCamera | None = None
    # The lens distortion the scene's bent edges showed, taken out of them and of the keypoints
    # (None when no scene was read).
    scene_lens: LensDistortion | None = None
    # Where the 2D fit's depth reading was replaced by its upright mirror (`model.depth_mirror`):
    # ((start, end), ...) seconds into the clip; () where it was not.
    depth_mirror_s: tuple[tuple[float, float], ...] = ()
    # People filmed together: the height (metres) of the floor this person's contacts stand on
    # above the shared floor (`world.own_floor_heights`); 0 on the shared floor.
    own_floor_m: float = 0.0
    # Stretches where the feet stood at another level (`postprocess.floor_levels`):
    # ((start_s, end_s, height_m), ...), the height from this person's floor; () for none.
    floor_levels_s: tuple[tuple[float, float, float], ...] = ()
    floor_levels_held: bool = False  # whether their contacts were held there (`--floor-levels`)
    # The feet the contacts missed that sank through the floor and were lifted onto it after
    # foot IK (`postprocess.sunk_feet`); None in camera space or with --no-foot-ik.
    sunk_feet_report: SunkFeetReport | None = None
    # How much the network's inputs shook (`Predictor.last_keypoint_jitter`: `clip_jitter` at
    # the model's 30 fps, a fraction of the body's image height a frame; None where it cannot be
    # measured), and the frames they were smoothed over against it (0: not smoothed, being as
    # steady as the training 2D, or --no-smooth-keypoints).
    keypoint_jitter: float | None = None
    keypoint_window: int = 0

    @property
    def focal(self) -> tuple[float, str]:
        """(focal length in pixels, where it came from: "given", "recorded", "scene" or "default")."""
        if self.focal_from_scene:
            return self.focal_px, "scene"
        return self.focal_px, "recorded" if self.focal_recorded else "default" if self.focal_is_default else "given"

    @property
    def focal_known(self) -> bool:
        """Whether the focal length is known well enough for the scene's vertical edges to set
        the pitch: given (`--focal`) or the scene's walls', not the default or a recorded one."""
        return not (self.focal_is_default or self.focal_recorded)

    def floor_heights(self, frames: int, fps: float):
        """`(frames,)` metres: the world Y of the floor under this person in each frame at `fps`,
        from their own floor (`own_floor_m`) and the stretches at another level
        (`floor_levels_s`), for the preview's grid; None where it is Y = 0 throughout."""
        if not self.own_floor_m and not self.floor_levels_s:
            return None
        import numpy as np

        heights = np.full(frames, float(self.own_floor_m))
        for start_s, end_s, height in self.floor_levels_s:
            heights[int(round(start_s * fps)):int(round(end_s * fps))] += height
        return heights

    def world_notes(self) -> dict:
        """What the NPZ's JSON keeps beside the world frame (`outputs.PersonOutputs.world_notes`):
        "network", which MotioNet lifted the clip, where the predictor says; "focal_px" and "focal_from" ("given", "recorded",
        "scene" or "default"); "lens_k1" where a scene was read (0.0: no lens found);
        "depth_mirror_s", the runs read as their upright depth mirror, where there are any;
        "own_floor_m", how far above the shared floor this person stands, where they do not stand
        on it (`--person all`: someone on a box); "floor_levels", [start_s, end_s, height_m] for
        each stretch where the feet stood at another level, where there are any;
        "feet_lifted", the frames per foot [right, left] lifted back onto the floor after foot IK
        and the deepest sink in mm (`postprocess.sunk_feet`), where any was; "keypoint_jitter",
        how much the keypoints shook (a fraction of body height a frame) and the frames the inputs
        were smoothed over, where it was measured; and
        "camera", what the video file names (make, model, lens, recorded focal_35mm), where it
        names anything."""
        notes: dict = {}
        if self.network:
            notes["network"] = self.network
        focal_px, focal_from = self.focal
        notes["focal_px"], notes["focal_from"] = round(float(focal_px), 2), focal_from
        if self.lens_k1 is not None:
            notes["lens_k1"] = round(self.lens_k1, 4)
        if self.depth_mirror_s:
            notes["depth_mirror_s"] = [[round(start, 3), round(end, 3)] for start, end in self.depth_mirror_s]
        if self.own_floor_m:
            notes["own_floor_m"] = round(float(self.own_floor_m), 3)
        if self.floor_levels_s:
            notes["floor_levels"] = [[round(a, 3), round(b, 3), round(h, 3)] for a, b, h in self.floor_levels_s]
        sunk = self.sunk_feet_report
        if sunk is not None and sunk.lifted:
            notes["feet_lifted"] = {"frames": list(sunk.frames_lifted), "deepest_mm": round(sunk.deepest_mm, 1)}
        if self.keypoint_jitter is not None:
            notes["keypoint_jitter"] = {"median": round(float(self.keypoint_jitter), 5),
                                        "smoothed_frames": int(self.keypoint_window)}
        camera = self.recorded_camera
        named = {} if camera is None else {k: v for k, v in (("make", camera.make), ("model", camera.model),
                                                                ("lens", camera.lens_model),
                                                                ("focal_35mm", camera.focal_35mm)) if v is not None}
        if named:
            notes["camera"] = named
        return notes

    @property
    def lens_k1(self) -> float | None:
        """The radial distortion the scene's edges showed (0.0: none clear); None when no scene was read."""
        return None if self.scene_lens is None else float(self.scene_lens.k1)


@dataclass(frozen=True)
class PipelineResult:
    """Everything the end-of-run summary shows for one input."""

    input: Path
    kind: str  # "video" or "keypoints"
    source: str  # Keypoints2D.source: detector / reader description
    frames: int
    input_fps: float
    output_fps: float
    image_size: tuple[int, int]
    person: int | None  # the --person asked for (1 = most prominent); None = automatic
    frames_missing: int
    report: MotionReport
    timings: StageTimings
    outputs: tuple[Path, ...]
    keypoints_dir: Path | None = None
    image_size_estimated: bool = False  # OpenPose input without --image-size
    person_choice: str | None = None  # the detector's account of whom it followed
    edit_report: EditReport | None = None  # what the export edits did (None: not run)

    @property
    def duration_s(self) -> float:
        return self.frames / self.input_fps if self.input_fps > 0 else 0.0

    @property
    def end_to_end_fps(self) -> float:
        total = self.timings.total_s
        return self.frames / total if total > 0 else 0.0


def set_threads(n: int | None) -> None:
    """Limit torch and OpenCV worker threads (None leaves the libraries' defaults)."""
    if n is None:
        return
    import cv2
    import torch

    torch.set_num_threads(n)
    cv2.setNumThreads(n)


# ------------------------------------------------------------------------------------- stages


def resolve_height(height_m: float | None) -> tuple[float, bool]:
    """(height in metres, whether it is the default)."""
    if height_m is not None:
        return float(height_m), False
    from model.inference import DEFAULT_HEIGHT_M

    return float(DEFAULT_HEIGHT_M), True


def resolve_focal(focal_px: float | None, image_size: tuple[int, int],
                  focal_35mm: float | None = None,
                  recorded: RecordedCamera | None = None) -> tuple[float, str]:
    """(focal length in pixels, where it came from: "given", "recorded" or "default").

    In order: `focal_px` or `focal_35mm` (the user's `--focal`, in pixels or as a 35 mm-equivalent
    length such as `--focal 26mm`); the 35 mm-equivalent length the camera `recorded` in the
    file (`detectors.video_metadata`; recent iPhones write it); else the model's default,
    `model.camera.default_focal_px` (the image diagonal, a 53° diagonal field of view), so
    inference assumes the camera that training randomised around (focal error 0.8-1.25x). A
    35 mm-equivalent length is converted for this frame by `model.camera.focal_px_from_35mm`.
    A phone's main camera, 26 mm equivalent, is 0.63 x the diagonal of a 16:9 frame, read with
    the default at a focal error of 1.59 (bench/RESULTS.md 28). The scene's walls may still
    replace the default or a recorded length (`Predictor.predict`'s focal_from_scene, RESULTS 30
    and 31).
    """
    from model.camera import default_focal_px, focal_px_from_35mm

    if focal_px is not None:
        return float(focal_px), "given"
    if focal_35mm is not None:
        return focal_px_from_35mm(focal_35mm, image_size), "given"
    if recorded is not None and recorded.focal_35mm is not None:
        return focal_px_from_35mm(recorded.focal_35mm, image_size), "recorded"
    return float(default_focal_px(image_size)), "default"


def load_predictor(weights: Path | None, refine: bool = True, high_view: str | None = None) -> Predictor:
    """The network, ready for `predict` (InputError for unusable weights); refine=False skips
    the fit to the 2D keypoints (`model.refine`); high_view: the high-view network's file,
    "none", or None for the default (`model.inference.load_predictor`)."""
    from model.inference import load_predictor as _load

    return _load(weights, refine=refine, high_view_weights=high_view)


def estimate_motion(
    kp: Keypoints2D,
    predictor: Predictor,
    options: PipelineOptions,
    reporter: Reporter,
    scene_lines: LineSegments | None = None,
    recorded: RecordedCamera | None = None,
) -> tuple[Motion, MotionReport, float, float]:
    """Network + post-processing. Returns (motion, report, network seconds, post seconds).
    scene_lines: the video's straight edges (`scene_edges`), for world up; None for keypoints;
    recorded: what the video file says of its camera (`recorded_camera`), for the focal length."""
    return estimate_motions([kp], predictor, options, reporter, scene_lines, recorded)[0]


def estimate_motions(
    kps: Sequence[Keypoints2D],
    predictor: Predictor,
    options: PipelineOptions,
    reporter: Reporter,
    scene_lines: LineSegments | None = None,
    recorded: RecordedCamera | None = None,
) -> list[tuple[Motion, MotionReport, float, float]]:
    """`estimate_motion` for people filmed together (`--person all`): each lifted by the
    network on its own (keeping that prediction's gravity estimate, `predictor.last_gravity`),
    then all placed in one world frame with a common floor (`world.to_world_shared`: the first
    person at the origin, world up the people's gravity estimates pooled by
    `world.pool_gravity`), then for each person the motion contacts (`add_motion_contacts`)
    and foot IK that the single-person path runs. One keypoint track gives exactly
    `estimate_motion`'s result."""
    height_m, height_default = resolve_height(options.height_m)
    lifted = []
    for kp in kps:
        focal_px, focal_from = resolve_focal(options.focal_px, kp.image_size, options.focal_35mm, recorded)
        # A recorded focal length is the lens's, not the frame's (a stabilisation crop narrows the
        # frame): the scene's walls still come first, and the vertical edges only bound the pitch
        # with it (bench/RESULTS.md 31).
        replaceable = focal_from in ("default", "recorded")
        t0 = time.perf_counter()
        motion, rescaled = _lift(kp, predictor, height_m, focal_px, reporter, estimate_up=not options.camera_space,
                                 camera_tilt=options.camera_tilt, scene_lines=scene_lines,
                                 pitch_from_lines=not replaceable, focal_from_scene=options.focal_from_scene)
        # What the predictor said of this person, read before the next lift.
        scene_focal = getattr(predictor, "last_scene_focal", None)
        if replaceable and options.focal_from_scene and scene_focal is not None and scene_focal.found:
            focal_px, focal_from = getattr(predictor, "last_focal_px", focal_px), "scene"
        lifted.append(_Lifted(motion, rescaled, focal_px, focal_from, _reprojection(predictor),
                              getattr(predictor, "last_network", ""), getattr(predictor, "last_scene_vertical", None),
                              scene_focal, getattr(predictor, "last_lens", None), getattr(predictor, "last_gravity", None),
                              _depth_mirror_s(predictor), time.perf_counter() - t0,
                              getattr(predictor, "last_keypoint_jitter", None),
                              int(getattr(predictor, "keypoint_window", 0)) if getattr(predictor, "last_smoothed", False)
                              else 0))

    from model.postprocess import world

    t1 = time.perf_counter()
    motions = [one.motion for one in lifted]
    if options.camera_space:
        placed, alignment = [world.camera_space(m)[0] for m in motions], world.camera_space(motions[0])[1]
    else:
        from model.gravity import with_known_tilt

        # The user's angles hold for the camera everyone shares, so they are applied after pooling.
        gravity = with_known_tilt(world.pool_gravity([one.gravity for one in lifted], [m.num_frames for m in motions]),
                                  options.camera_tilt)
        placed, alignment = world.to_world_shared(motions, gravity=gravity)
    # Someone on a box keeps their feet on it: each person's contacts are held at their own floor.
    floors = [0.0] * len(placed) if options.camera_space else world.own_floor_heights(placed)
    place_s = (time.perf_counter() - t1) / len(motions)
    out = []
    for motion, one, floor_y in zip(placed, lifted, floors, strict=True):
        t2 = time.perf_counter()
        from model.postprocess.feet import plant_feet

        feet = plant_feet(motion, on_floor=not options.camera_space, pin=options.foot_ik,
                          view_axis=alignment.view_axis(), camera_centre=alignment.translation, floor_y=floor_y,
                          hold_levels=options.floor_levels)
        motion, contact_report, ik_report = feet.motion, feet.contact_report, feet.ik_report
        try:
            motion.check_finite()
        except ValueError as exc:
            raise PipelineError(f"the estimated motion is unusable: {exc}") from exc
        report = MotionReport(
            height_m=height_m,
            height_is_default=height_default,
            focal_px=one.focal_px,
            focal_is_default=one.focal_from == "default",
            rescaled=one.rescaled,
            world_aligned=not options.camera_space,
            foot_ik=options.foot_ik,
            world_alignment=alignment,
            foot_ik_report=ik_report,
            contact_report=contact_report,
            planted_report=feet.planted_report,
            sunk_feet_report=feet.sunk_report,
            keypoint_jitter=one.keypoint_jitter,
            keypoint_window=one.keypoint_window,
            reprojection=one.reprojection,
            network=one.network,
            scene_vertical=one.scene_vertical,
            scene_focal=one.scene_focal,
            focal_from_scene=one.focal_from == "scene",
            focal_35mm=_focal_35mm(one.focal_from, options, recorded),
            focal_recorded=one.focal_from == "recorded",
            recorded_camera=recorded,
            scene_lens=one.scene_lens,
            depth_mirror_s=one.depth_mirror_s,
            own_floor_m=floor_y,
            floor_levels_s=_levels_s(feet.floor_levels, motion.fps),
            floor_levels_held=options.floor_levels,
        )
        net_s = one.seconds
        out.append((motion, report, net_s, place_s + time.perf_counter() - t2))
    if not options.camera_space:  # sliding onto the floor may have moved the first root off X = Z = 0
        starts = world.start_at_origin([m for m, *_ in out])
        out = [(m, *rest) for m, (_, *rest) in zip(starts, out, strict=True)]
    return out


@dataclass(frozen=True)
class _Lifted:
    """One person's camera-frame motion and what the predictor said while lifting it
    (`estimate_motions`); `focal_from` as `resolve_focal` says, or "scene"."""

    motion: Motion
    rescaled: bool
    focal_px: float
    focal_from: str
    reprojection: tuple[float, float] | None
    network: str
    scene_vertical: SceneVertical | None
    scene_focal: SceneFocal | None
    scene_lens: LensDistortion | None
    gravity: GravityEstimate | None
    depth_mirror_s: tuple[tuple[float, float], ...]
    seconds: float
    keypoint_jitter: float | None = None  # `Predictor.last_keypoint_jitter`
    keypoint_window: int = 0  # frames the inputs were smoothed over, 0: not smoothed


def _levels_s(levels, fps: float) -> tuple[tuple[float, float, float], ...]:
    """`postprocess.floor_levels.FloorLevels.levels` in seconds: ((start_s, end_s, height_m), ...)."""
    if levels is None:
        return ()
    return tuple((start / fps, end / fps, float(height)) for start, end, height in levels.levels)


def _depth_mirror_s(predictor: Predictor) -> tuple[tuple[float, float], ...]:
    """The runs the predictor read as their upright depth mirror (`Predictor.last_depth_mirror`,
    frames at MODEL_FPS), in seconds; () for none or a predictor that does not say."""
    runs = getattr(predictor, "last_depth_mirror", None) or ()
    if not runs:
        return ()
    from model.library import MODEL_FPS

    return tuple((s / MODEL_FPS, e / MODEL_FPS) for s, e in runs)


def _focal_35mm(focal_from: str, options: PipelineOptions, recorded: RecordedCamera | None) -> float | None:
    """The 35 mm-equivalent length the clip's focal length came from (`--focal 26mm`, or the
    one recorded in the file; `focal_from` as `resolve_focal` says), None for one in pixels or
    the default (which the scene's may have replaced)."""
    if focal_from == "recorded":
        return recorded.focal_35mm
    return options.focal_35mm if focal_from == "given" and options.focal_px is None else None


def recorded_camera(video: Path) -> RecordedCamera:
    """What `video`'s metadata says of its camera (`detectors.video_metadata`; empty when it
    says nothing or is not an MP4 / QuickTime file)."""
    from detectors.video_metadata import read_recorded_camera

    return read_recorded_camera(video)


def _lift(kp: Keypoints2D, predictor: Predictor, height_m: float, focal_px: float,
          reporter: Reporter, estimate_up: bool = True,
          camera_tilt: CameraTilt | None = None, scene_lines: LineSegments | None = None,
          pitch_from_lines: bool = False, focal_from_scene: bool = False) -> tuple[Motion, bool]:
    """The network's camera-frame motion of one person, at `height_m` (and whether it had to
    be rescaled to it). estimate_up: also estimate the world up (`predictor.last_gravity`),
    which only the world frame uses; camera_tilt: the user's known angles, in its place;
    scene_lines, pitch_from_lines: the scene's edges, and whether their pitch can be trusted
    (`Predictor.predict`); focal_from_scene: the focal length from the scene's horizontal edges,
    where they give one."""
    T = kp.num_frames
    with reporter.stage("network", total=T) as update:

        def network_progress(done: int, total: int) -> None:
            # The predictor counts windows, not frames: show it as a share of the clip's frames.
            update(round(T * done / total) if total > 0 else 0, T)

        motion = predictor.predict(kp, focal_px=focal_px, height_m=height_m, progress=network_progress,
                                   estimate_up=estimate_up, camera_tilt=camera_tilt, scene_lines=scene_lines,
                                   pitch_from_lines=pitch_from_lines, focal_from_scene=focal_from_scene)
        update(T, T)
    try:  # before post-processing too: NaN would surface there as an opaque LinAlgError
        motion.check_finite()
    except ValueError as exc:
        raise PipelineError(f"the network's motion is unusable: {exc}") from exc
    if abs(S.stature(motion.bones) - height_m) > HEIGHT_TOLERANCE * height_m:
        from model.postprocess.height import scale_to_height

        return scale_to_height(motion, height_m), True
    return motion, False


def wants_scene_edges(options: PipelineOptions) -> bool:
    """Whether world up is read from the scene's edges too: not in camera space, not with
    `--no-scene-lines`, not when the user gave both camera angles."""
    return not options.camera_space and options.scene_lines and len(options.camera_tilt.given) < 2


def scene_edges(video: Path, kps: Sequence[Keypoints2D], options: PipelineOptions, reporter: Reporter,
                keeper: FrameKeeper | None = None) -> LineSegments | None:
    """The straight edges of a few frames of `video` with the people of `kps` left out
    (`detectors.scene_lines`; from the frames `keeper` kept during detection, if any), or None
    where they are not wanted (`wants_scene_edges`)."""
    if not wants_scene_edges(options) or not kps:
        return None
    from detectors.scene_lines import FRAMES, find_line_segments

    with reporter.stage("reading the scene's edges", total=FRAMES) as update:
        found = find_line_segments(video, kps[0], people=list(kps[1:]), kept=keeper.kept if keeper else None)
        update(FRAMES, FRAMES)
    return found


def check_clip_edits(edits: ExportEdits, frames: int, fps: float, what: str | Path) -> None:
    """CliError naming `what` when --start/--end fall outside a clip of `frames` at `fps`;
    called as soon as the clip's length is known (the video header, then the keypoints), so a
    range past the end fails before the network runs."""
    if frames <= 0 or not fps > 0:
        return
    try:
        check_edits(edits, frames / fps)
    except ValueError as exc:
        raise CliError(str(exc), what) from None


def edit_for_export(motion: Motion, options: PipelineOptions) -> tuple[Motion, EditReport]:
    """The export edits (`model.motion_edit.apply_edits`) on the estimated motion: what every
    exporter writes. In world space --in-place holds the root at X = Z = 0 and the T-pose frame
    stands on the floor; in camera space both keep the first frame's position."""
    from model.motion_edit import apply_edits

    try:
        return apply_edits(motion, options.edits, on_floor=not options.camera_space)
    except ValueError as exc:
        raise CliError(str(exc)) from None


def _reprojection(predictor: Predictor) -> tuple[float, float] | None:
    fit = getattr(predictor, "last_refinement", None)  # test doubles may have none
    return None if fit is None else (fit.reprojection_before, fit.reprojection_after)


# ---------------------------------------------------------------------------------- whole runs


def write_views(
    job: Job,
    motion: Motion | Sequence[Motion],
    kp: Keypoints2D | Sequence[Keypoints2D],
    report: MotionReport,
    reporter: Reporter,
    video: Path | None = None,
) -> tuple[Path, ...]:
    """The job's --preview video (decoding `video` again, frame by frame; None: keypoints on a
    blank canvas) and --plots PNGs, each written atomically after the outputs are in place, so a
    failure here never costs the exported motion. Returns the paths written.

    With one motion and keypoint set per person (`--person all`, one shared world frame and
    `report` the first person's) the preview shows everyone, each in their own colour, and
    the plots go to one subfolder per person (`person1/`, ...)."""
    several = isinstance(motion, (list, tuple))
    motions = list(motion) if several else [motion]
    written: list[Path] = []
    if job.preview is not None:
        from .render.preview import render_pipeline_preview

        job.preview.parent.mkdir(parents=True, exist_ok=True)  # a --preview FOLDER/ is created on use
        with reporter.stage(f"rendering {job.preview.name}", total=motions[0].num_frames) as update:
            stats = render_pipeline_preview(
                job.preview, motion, kp, report.world_alignment, report.focal_px, report.world_aligned,
                video=video, progress=update, lens_k1=report.lens_k1 or 0.0,
                floor_heights=report.floor_heights(motions[0].num_frames, motions[0].fps),
            )
        reporter.note(stats.summary())
        written.append(job.preview)
    if job.plots_dir is not None:
        from .render.plots import write_plots

        for k, m in enumerate(motions, start=1):
            folder = job.plots_dir / f"person{k}" if several else job.plots_dir
            title = f"{job.input.name}, person {k}" if several else job.input.name
            written.extend(write_plots(m, folder, title=title))
    return tuple(written)


def make_detector(options: DetectorOptions) -> Detector:
    """The 2D detector for one video; made before the network loads so a bad --detector-model
    or --person fails fast (InputError from `detectors.base.make_detector`)."""
    from detectors.base import make_detector as _make

    max_people = options.max_people
    if options.every_person and max_people is None:
        max_people = 2  # the choose pass then finds people who share a tile with someone else
    return _make(options.name, model_path=options.model_path, person=options.person,
                 max_people=max_people, parallel_frames=options.parallel_frames, choose_every=options.choose_every)


def run_video(
    job: Job,
    info: VideoInfo,
    detector: Detector,
    person: int | None,
    predictor: Predictor,
    options: PipelineOptions,
    reporter: Reporter,
    detect_fps: float | None = None,
    choose_first: bool = False,
) -> PipelineResult:
    """Video file -> outputs. `info` is the VideoInfo from `check_video`, `detector` one from
    `make_detector` (fresh per video), `person` the --person it was made with; `detect_fps`
    runs the detector at most that often (`detectors.stride`), None on every frame.

    `choose_first` (--choose-first) hands the detector frames it can read twice, so BlazePose
    chooses whom to follow on every 6th frame and then follows only them (faster with people
    around, slower with one person in view: bench/RESULTS.md section 9); by default the clip is
    read once and every tile tracks everyone, the choice made at the end."""
    from detectors.video import VideoFrames, iter_frames

    t0 = time.perf_counter()
    total = int(getattr(info, "frame_count", 0) or 0)  # the container's estimate
    stride = ST.detection_stride(info.fps, detect_fps)
    with reporter.stage(f"detecting {job.input.name}", total=total) as update:
        # progress(n): video frames read so far (with choose_first, the share of the two passes'
        # work done, in video frames), which may overrun the container's estimate.
        frames = VideoFrames(job.input) if choose_first else iter_frames(job.input)
        keeper = None
        if not choose_first and wants_scene_edges(options):  # keep a few frames for the scene's edges
            from detectors.scene_lines import FrameKeeper, frame_indices

            frames = keeper = FrameKeeper(frames, frame_indices(total))
        kp = ST.detect_strided(detector, frames, info, stride,
                               lambda n: update(n, max(total, n)))
    choice = getattr(detector, "last_choice", None)  # detectors.blazepose.PersonChoice, if any
    check_clip_edits(options.edits, kp.num_frames, kp.fps, job.input)
    edges = scene_edges(job.input, [kp], options, reporter, keeper)
    t1 = time.perf_counter()

    motion, report, net_s, post_s = estimate_motion(kp, predictor, options, reporter, edges, recorded_camera(job.input))

    t2 = time.perf_counter()
    exported, edit_report = edit_for_export(motion, options)
    outputs = write_outputs(exported, job.outputs, options.units, kp, job.keypoints_dir, job.input.stem,
                            world_alignment=report.world_alignment, world_notes=report.world_notes())
    outputs += write_views(job, motion, kp, report, reporter, video=job.input)
    t3 = time.perf_counter()

    return PipelineResult(
        input=job.input,
        kind="video",
        source=kp.source or getattr(detector, "name", "detector"),
        frames=kp.num_frames,
        input_fps=float(kp.fps),
        output_fps=float(exported.fps),
        image_size=tuple(kp.image_size),
        person=person,
        person_choice=choice.summary() if hasattr(choice, "summary") else None,
        frames_missing=kp.frames_missing(),
        report=report,
        timings=StageTimings(keypoints_s=t1 - t0, network_s=net_s, postprocess_s=post_s, export_s=t3 - t2),
        outputs=outputs,
        keypoints_dir=job.keypoints_dir,
        edit_report=edit_report,
    )


def person_paths(paths: Sequence[Path], person: int) -> tuple[Path, ...]:
    """The outputs of the `person`-th person (from 1) with `--person all`: `out/clip.bvh` ->
    `out/clip_person1.bvh`, ..."""
    return tuple(p.with_name(f"{p.stem}_person{person}{p.suffix}") for p in paths)


def run_video_people(
    job: Job,
    info: VideoInfo,
    detector: Detector,
    predictor: Predictor,
    options: PipelineOptions,
    reporter: Reporter,
    detect_fps: float | None = None,
) -> list[PipelineResult]:
    """`--person all`: video file -> one set of outputs per person found, best first
    (`person_paths`; keypoints into `--save-keypoints DIR/person1`, ...), all people in one world
    frame with a common floor (`estimate_motions`), written all or nothing. The detection time
    is charged to the first person's timings."""
    from detectors.video import VideoFrames

    t0 = time.perf_counter()
    total = int(getattr(info, "frame_count", 0) or 0)
    stride = ST.detection_stride(info.fps, detect_fps)
    with reporter.stage(f"detecting {job.input.name}", total=total) as update:
        kps = ST.detect_strided(detector, VideoFrames(job.input), info, stride,
                                lambda n: update(n, max(total, n)), every_person=True)
    choices = list(getattr(detector, "last_choices", []))
    for kp in kps:
        check_clip_edits(options.edits, kp.num_frames, kp.fps, job.input)
    edges = scene_edges(job.input, kps, options, reporter)
    t1 = time.perf_counter()

    estimated = estimate_motions(kps, predictor, options, reporter, edges, recorded_camera(job.input))

    t2 = time.perf_counter()
    # The same export edits for everyone (one clip, one time range), so the people stay in step.
    edited = [edit_for_export(motion, options) for motion, *_ in estimated]
    people = [PersonOutputs(exported, person_paths(job.outputs, k), kp,
                            None if job.keypoints_dir is None else job.keypoints_dir / f"person{k}",
                            f"{job.input.stem}_person{k}", report.world_alignment, report.world_notes())
              for k, (kp, (exported, _), (_, report, *_)) in enumerate(zip(kps, edited, estimated, strict=True),
                                                                       start=1)]
    written = write_people_outputs(people, options.units)
    views = write_views(job, [motion for motion, *_ in estimated], kps, estimated[0][1], reporter, video=job.input)
    export_s = (time.perf_counter() - t2) / len(people)

    results = []
    for k, (kp, (_, report, net_s, post_s), (exported, edit_report), outputs) in enumerate(
            zip(kps, estimated, edited, written, strict=True), start=1):
        choice = choices[k - 1] if k - 1 < len(choices) else None
        results.append(PipelineResult(
            input=job.input, kind="video", source=kp.source or getattr(detector, "name", "detector"),
            frames=kp.num_frames, input_fps=float(kp.fps), output_fps=float(exported.fps),
            image_size=tuple(kp.image_size), person=k,
            person_choice=choice.summary() if hasattr(choice, "summary") else None,
            frames_missing=kp.frames_missing(), report=report,
            timings=StageTimings(keypoints_s=t1 - t0 if k == 1 else 0.0, network_s=net_s, postprocess_s=post_s,
                                 export_s=export_s),
            outputs=outputs + (views if k == 1 else ()), keypoints_dir=people[k - 1].keypoints_dir,
            edit_report=edit_report,
        ))
    return results


def read_keypoints(folder: Path, kopts: KeypointsOptions) -> Keypoints2D:
    """OpenPose JSON folder -> Keypoints2D (InputError naming the file for bad JSON)."""
    from detectors.openpose_json import read_openpose_dir

    # The CLI counts people from 1 (as detectors.base does); the reader's `person` is 0-based.
    person = None if kopts.person is None else kopts.person - 1
    kp = read_openpose_dir(folder, kopts.fps, image_size=kopts.image_size, person=person, layout=kopts.layout)
    if kp.num_frames == 0:
        raise CliError("no frames in this folder", folder)
    return kp


def run_keypoints(
    job: Job,
    kp: Keypoints2D,
    read_s: float,
    predictor: Predictor,
    kopts: KeypointsOptions,
    options: PipelineOptions,
    reporter: Reporter,
) -> PipelineResult:
    """Keypoints read from an OpenPose folder (`read_keypoints`, `read_s` seconds) -> outputs;
    with `kopts.scene_video`, world up also from that video's scene edges (`scene_edges`)."""
    check_clip_edits(options.edits, kp.num_frames, kp.fps, job.input)
    t1 = time.perf_counter()
    edges = None if kopts.scene_video is None else scene_edges(kopts.scene_video, [kp], options, reporter)
    read_s += time.perf_counter() - t1  # reading the scene's edges is part of reading the input
    recorded = None if kopts.scene_video is None else recorded_camera(kopts.scene_video)
    motion, report, net_s, post_s = estimate_motion(kp, predictor, options, reporter, edges, recorded)

    t2 = time.perf_counter()
    exported, edit_report = edit_for_export(motion, options)
    outputs = write_outputs(exported, job.outputs, options.units, world_alignment=report.world_alignment,
                            world_notes=report.world_notes())
    outputs += write_views(job, motion, kp, report, reporter)
    t3 = time.perf_counter()
    return PipelineResult(
        input=job.input,
        kind="keypoints",
        source=kp.source or "OpenPose JSON",
        frames=kp.num_frames,
        input_fps=float(kp.fps),
        output_fps=float(exported.fps),
        image_size=tuple(kp.image_size),
        person=kopts.person,
        frames_missing=kp.frames_missing(),
        report=report,
        timings=StageTimings(keypoints_s=read_s, network_s=net_s, postprocess_s=post_s, export_s=t3 - t2),
        outputs=outputs,
        image_size_estimated=kopts.image_size is None,
        edit_report=edit_report,
    )
