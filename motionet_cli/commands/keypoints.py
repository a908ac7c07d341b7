"""`motionet keypoints`: a folder of OpenPose JSON -> MotioNet -> BVH/GLB/NPZ."""

from __future__ import annotations

import enum
import time
from pathlib import Path
from typing import Annotated

import typer

from detectors.layouts import LAYOUTS

from model.motion_edit import ExportEdits

from ..errors import CliError
from ..progress import Reporter
from . import (
    PERSON_HELP,
    CameraPitchOpt,
    CameraRollOpt,
    CameraSpaceOpt,
    EDIT_PANEL,
    OUTPUT_FPS_HELP,
    DebugOpt,
    EndOpt,
    FocalFromSceneOpt,
    FocalOpt,
    FloorLevelsOpt,
    FootIKOpt,
    HeightOpt,
    InPlaceOpt,
    OutputOpt,
    QuietOpt,
    DepthMirrorOpt,
    SmoothKeypointsOpt,
    RefineOpt,
    StartOpt,
    ThreadsOpt,
    TposeFrameOpt,
    Units,
    UnitsOpt,
    WeightsOpt,
    HighViewOpt,
    check_high_view,
    check_input_file,
    check_person,
    check_threads,
    effective_flags,
    pipeline_options,
    run_jobs,
)
from .video import PlotsOpt, PreviewOpt

INPUT_PANEL = "OpenPose input"

EPILOG = """\
[bold]Examples[/]

  [green]motionet keypoints openpose_json/ -o walk.bvh --fps 30[/]
      OpenPose BODY_25 frames (one *_keypoints.json per frame) to a BVH

  [green]motionet keypoints kp/ -o walk.glb -o walk.npz --fps 25 --image-size 1920x1080 --height 1.78[/]
      give the video's size (for the camera model) and the performer's height

  [green]motionet keypoints kp/ -o out/ --fps 30 --layout coco18 --person 2[/]
      18-keypoint COCO JSON, the second most prominent person, written to out/kp.bvh

  [green]motionet keypoints kp/ -o walk.bvh --fps 30 --output-fps 60 --in-place --tpose-frame[/]
      resample the 30 fps result to 60 fps, walk on the spot, T-pose frame first

  [green]motionet keypoints kp/ -o walk.bvh --fps 30 --preview walk_check.mp4 --plots plots/[/]
      also a side-by-side video (keypoints on a blank canvas) and plots to judge the result
"""


# The reader's layouts (body25, coco18, body25b, coco17, blazepose33) are the choices.
Layout = enum.Enum("Layout", {name: name for name in LAYOUTS}, type=str)


def keypoints(
    folder: Annotated[
        Path,
        typer.Argument(metavar="DIR", help="Folder of OpenPose JSON files, one per frame, in name order.", show_default=False),
    ],
    output: OutputOpt,
    fps: Annotated[
        float,
        typer.Option("--fps", help="Frame rate of the video the keypoints came from (OpenPose JSON does not store it).", show_default=False, rich_help_panel=INPUT_PANEL),
    ],
    image_size: Annotated[
        str | None,
        typer.Option("--image-size", metavar="WxH", help="Size of the source video in pixels, e.g. 1920x1080 (default: estimated from the keypoints).", show_default=False, rich_help_panel=INPUT_PANEL),
    ] = None,
    person: Annotated[
        int | None,
        typer.Option("--person", metavar="N", help=PERSON_HELP, show_default=False, rich_help_panel=INPUT_PANEL),
    ] = None,
    layout: Annotated[
        Layout | None,
        typer.Option("--layout", help="Keypoint layout of pose_keypoints_2d (default: from the number of keypoints; body25b must be named).", show_default=False, rich_help_panel=INPUT_PANEL),
    ] = None,
    scene_video: Annotated[
        Path | None,
        typer.Option("--scene-video", metavar="FILE", help="The video the keypoints were detected on: its size is the image size, "
                     "and its scene's vertical edges set the camera's roll and bound its pitch, as in motionet video.",
                     show_default=False, rich_help_panel=INPUT_PANEL),
    ] = None,
    preview: PreviewOpt = None,
    plots: PlotsOpt = None,
    height: HeightOpt = None,
    focal: FocalOpt = None,
    units: UnitsOpt = Units.cm,
    refine: RefineOpt = True,
    depth_mirror: DepthMirrorOpt = True,
    smooth_keypoints: SmoothKeypointsOpt = True,
    foot_ik: FootIKOpt = True,
    floor_levels: FloorLevelsOpt = False,
    camera_space: CameraSpaceOpt = False,
    camera_pitch: CameraPitchOpt = None,
    camera_roll: CameraRollOpt = None,
    focal_from_scene: FocalFromSceneOpt = None,
    in_place: InPlaceOpt = False,
    start: StartOpt = None,
    end: EndOpt = None,
    output_fps: Annotated[
        float | None,
        typer.Option("--output-fps", metavar="N", help=OUTPUT_FPS_HELP + " --fps is the input's rate here.",
                     show_default=False, rich_help_panel=EDIT_PANEL),
    ] = None,
    tpose_frame: TposeFrameOpt = False,
    weights: WeightsOpt = None,
    high_view: HighViewOpt = None,
    threads: ThreadsOpt = None,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Turn OpenPose 2D keypoints (JSON per frame) into a 3D animation.

    For keypoints from any detector that writes the OpenPose format; skips video decoding
    and detection.
    """
    from .. import pipeline as P
    from .. import plan as PL

    quiet, debug = effective_flags(quiet, debug)
    edits = ExportEdits(start_s=start, end_s=end, fps=output_fps, in_place=in_place, tpose_frame=tpose_frame,
                         fps_option="--output-fps")
    if focal_from_scene and scene_video is None:
        raise CliError("--focal-from-scene reads the scene's edges: pass the video the keypoints came from with "
                       "--scene-video")
    options = pipeline_options(height, focal, units, foot_ik, camera_space, edits, camera_pitch, camera_roll,
                               focal_from_scene=False if scene_video is None else focal_from_scene,
                               floor_levels=floor_levels)
    if not fps > 0:
        raise CliError(f"--fps must be positive, got {fps:g}")
    size = PL.parse_image_size(image_size) if image_size is not None else None
    if scene_video is not None:
        check_input_file(scene_video, "--scene-video")
        size = _scene_video_size(scene_video, size)
    check_person(person)
    check_threads(threads)
    check_input_file(weights, "--weights")
    check_high_view(high_view)
    PL.check_keypoints_dir(folder)
    jobs = PL.plan_jobs([folder], output, stem_of=lambda p: Path(p).resolve().name, preview=preview, plots_dir=plots)
    P.set_threads(threads)

    kopts = P.KeypointsOptions(fps=fps, image_size=size, person=person, layout=None if layout is None else layout.value,
                               scene_video=scene_video)
    # Reading JSON is cheap and is where malformed input shows up: do it before loading the network.
    t0 = time.perf_counter()
    kp = P.read_keypoints(folder, kopts)
    read_s = time.perf_counter() - t0

    def run_one(job: PL.Job, predictor: P.Predictor, reporter: Reporter) -> P.PipelineResult:
        return P.run_keypoints(job, kp, read_s, predictor, kopts, options, reporter)

    run_jobs(jobs, run_one, weights, quiet, refine, high_view, depth_mirror, smooth_keypoints)


def _scene_video_size(video: Path, size: tuple[int, int] | None) -> tuple[int, int]:
    """The upright frame size of `--scene-video` (InputError naming it when it is no video),
    which must agree with `--image-size` when both are given (CliError)."""
    from detectors.video import open_video

    info = open_video(video)
    found = (int(info.width), int(info.height))
    if size is not None and tuple(size) != found:
        raise CliError(f"--image-size {size[0]}x{size[1]} differs from the video's {found[0]}x{found[1]}", video)
    return found


def register(app: typer.Typer) -> None:
    app.command("keypoints", epilog=EPILOG, no_args_is_help=True)(keypoints)
