"""`motionet video`: video file(s) -> 2D keypoints -> MotioNet -> BVH/GLB/NPZ."""

from __future__ import annotations

import enum
from pathlib import Path
from typing import Annotated

import typer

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
    SceneLinesOpt,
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

DETECT_PANEL = "2D detection"
VIEW_PANEL = "See the result"

# --preview / --plots, shared with `motionet keypoints`. --preview is a str: a trailing "/"
# (a folder, for several inputs) would be lost in a Path.
PreviewOpt = Annotated[
    str | None,
    typer.Option(
        "--preview",
        metavar="FILE.mp4",
        help="Also write a side-by-side video: the input with its 2D keypoints, the 3D skeleton from "
        "the camera and from the side, floor grid and foot contacts (FOLDER/ for several inputs; with "
        "--person all, everyone in one video, each in their own colour).",
        show_default=False,
        rich_help_panel=VIEW_PANEL,
    ),
]
PlotsOpt = Annotated[
    Path | None,
    typer.Option(
        "--plots",
        metavar="DIR",
        help="Also write PNG plots into DIR: root path from above, root height, foot contacts, "
        "joint rotation speeds (needs matplotlib).",
        show_default=False,
        rich_help_panel=VIEW_PANEL,
    ),
]

EPILOG = """\
[bold]Examples[/]

  [green]motionet video dance.mp4 -o dance.bvh[/]
      one clip to a BVH in centimetres (the word [bold]video[/] may be left out)

  [green]motionet video dance.mp4 -o dance.bvh -o dance.glb --height 1.68[/]
      BVH and GLB at once, skeleton scaled to a 1.68 m performer

  [green]motionet video clips/*.mp4 -o out/[/]
      every clip to out/<name>.bvh

  [green]motionet video crowd.mp4 -o walker.bvh --person 2 --save-keypoints walker_kp/[/]
      follow the second most prominent person and keep the 2D keypoints as OpenPose JSON

  [green]motionet video crowd.mp4 -o crowd/ --person all[/]
      every person found: crowd/crowd_person1.bvh, crowd_person2.bvh, ... in one scene

  [green]motionet video dance.mp4 -o dance.bvh --preview check.mp4 --plots plots/[/]
      also a side-by-side video and plots to judge the result

  [green]motionet video walk.mp4 -o walk_cycle.bvh --in-place --start 1.5 --end 4 --fps 60 --tpose-frame[/]
      a game-ready cycle: walk on the spot, 1.5-4 s only, resampled to 60 fps, T-pose first

  [green]motionet video long_take.mp4 -o take.bvh --detect-fps 15[/]
      detect on every 2nd frame of a 30 fps video (about twice as fast), interpolate the rest
"""


class DetectorName(str, enum.Enum):
    blazepose = "blazepose"
    onnx = "onnx"


def video(
    inputs: Annotated[
        list[Path],
        typer.Argument(metavar="INPUT", help="Video file(s): .mp4 .mov .avi .mkv .webm .m4v, or anything OpenCV reads.", show_default=False),
    ],
    output: OutputOpt,
    detector: Annotated[
        DetectorName,
        typer.Option("--detector", help="2D keypoint detector: MediaPipe BlazePose, or an ONNX pose model.", rich_help_panel=DETECT_PANEL),
    ] = DetectorName.blazepose,
    detector_model: Annotated[
        Path | None,
        typer.Option("--detector-model", metavar="FILE", help="Model file for the detector (default: the detector's bundled model).", show_default=False, rich_help_panel=DETECT_PANEL),
    ] = None,
    person: Annotated[
        str | None,
        typer.Option("--person", metavar="N|all", help=PERSON_HELP + "; all = every person found, one output each "
                     "(-o out/ gives out/<video>_person1.bvh, ...), in one world frame with a common floor.",
                     show_default=False, rich_help_panel=DETECT_PANEL),
    ] = None,
    detect_fps: Annotated[
        float | None,
        typer.Option("--detect-fps", metavar="FPS", help="Run the detector at most FPS times a second and interpolate the frames between (faster; default: every frame).", show_default=False, rich_help_panel=DETECT_PANEL),
    ] = None,
    choose_first: Annotated[
        bool,
        typer.Option("--choose-first", help="BlazePose reads the clip twice: it chooses whom to follow on every 6th frame, then follows only that person (what --person all always does). With people around it took 0.68x the default's time, with one person in view 1.39x (bench/RESULTS.md section 9); keypoints may differ slightly.", rich_help_panel=DETECT_PANEL),
    ] = False,
    choose_every: Annotated[
        int | None,
        typer.Option("--choose-every", metavar="N", help="With --choose-first or --person all: search for people on every N-th frame while choosing whom to follow (default: 6; more is faster, and may split or miss people seen only briefly).", show_default=False, rich_help_panel=DETECT_PANEL),
    ] = None,
    max_people: Annotated[
        int | None,
        typer.Option("--max-people", metavar="N", help="People BlazePose tracks at once in each image tile (with --choose-first or --person all: while it looks for everyone on every 6th frame; default: 1, or N for --person N, 2 for --person all). More finds people who share a tile with someone else, at more detection time.", show_default=False, rich_help_panel=DETECT_PANEL),
    ] = None,
    parallel_frames: Annotated[
        int | None,
        typer.Option("--parallel-frames", metavar="N", help="BlazePose works on N consecutive frames at once, each image tile's (with --choose-first or --person all: each followed person's) trackers taking turns (default: 2, faster on two cores; 1: one tracker each, slightly steadier keypoints).", show_default=False, rich_help_panel=DETECT_PANEL),
    ] = None,
    save_keypoints: Annotated[
        Path | None,
        typer.Option("--save-keypoints", metavar="DIR", help="Also write the 2D keypoints as OpenPose BODY_25 JSON into DIR (new or empty; one subfolder per input when several).", show_default=False, rich_help_panel=DETECT_PANEL),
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
    scene_lines: SceneLinesOpt = True,
    focal_from_scene: FocalFromSceneOpt = None,
    in_place: InPlaceOpt = False,
    start: StartOpt = None,
    end: EndOpt = None,
    fps: Annotated[
        float | None,
        typer.Option("--fps", "--output-fps", metavar="N", help=OUTPUT_FPS_HELP, show_default=False,
                     rich_help_panel=EDIT_PANEL),
    ] = None,
    tpose_frame: TposeFrameOpt = False,
    weights: WeightsOpt = None,
    high_view: HighViewOpt = None,
    threads: ThreadsOpt = None,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Turn a video of one person into a 3D animation.

    Detects the person's 2D keypoints in every frame, lifts them to 3D joint rotations with MotioNet, stands the motion on the floor, pins the feet and writes each [bold]-o[/] output.
    """
    from .. import pipeline as P
    from .. import plan as PL

    quiet, debug = effective_flags(quiet, debug)
    # Cheap checks first: option values, then inputs, then every output path.
    edits = ExportEdits(start_s=start, end_s=end, fps=fps, in_place=in_place, tpose_frame=tpose_frame)
    options = pipeline_options(height, focal, units, foot_ik, camera_space, edits, camera_pitch, camera_roll,
                               scene_lines, focal_from_scene, floor_levels)
    every_person = person is not None and person.strip().lower() == "all"
    rank = None if every_person else parse_person(person)
    if every_person and detector is not DetectorName.blazepose:
        raise CliError("--person all works with the blazepose detector only")
    if choose_first and detector is not DetectorName.blazepose:
        raise CliError("--choose-first works with the blazepose detector only")
    check_threads(threads)
    if detect_fps is not None and not detect_fps > 0:
        raise CliError(f"--detect-fps must be positive, got {detect_fps}")
    if max_people is not None and max_people < 1:
        raise CliError(f"--max-people must be 1 or more, got {max_people}")
    if parallel_frames is not None and parallel_frames < 1:
        raise CliError(f"--parallel-frames must be 1 or more, got {parallel_frames}")
    if choose_every is not None and choose_every < 1:
        raise CliError(f"--choose-every must be 1 or more, got {choose_every}")
    if choose_every is not None and not (choose_first or every_person):
        raise CliError("--choose-every sets the choose pass of --choose-first or --person all; pass one of them")
    check_input_file(detector_model, "--detector-model")
    check_input_file(weights, "--weights")
    check_high_view(high_view)
    infos = [PL.check_video(p) for p in inputs]
    for info in infos:  # the container's length, before minutes of detection (again on the frames read)
        P.check_clip_edits(edits, int(getattr(info, "frame_count", 0) or 0), float(info.fps), info.path)
    jobs = PL.plan_jobs(inputs, output, keypoints_dir=save_keypoints, preview=preview, plots_dir=plots)
    P.set_threads(threads)

    det = P.DetectorOptions(name=detector.value, model_path=detector_model, person=rank, detect_fps=detect_fps,
                             max_people=max_people, parallel_frames=parallel_frames, every_person=every_person,
                             choose_every=choose_every)
    prepared = {job.input: (info, P.make_detector(det)) for job, info in zip(jobs, infos, strict=True)}

    def run_one(job: PL.Job, predictor: P.Predictor, reporter: Reporter) -> P.PipelineResult:
        info, made = prepared[job.input]
        if every_person:
            return P.run_video_people(job, info, made, predictor, options, reporter, det.detect_fps)
        return P.run_video(job, info, made, rank, predictor, options, reporter, det.detect_fps, choose_first)

    run_jobs(jobs, run_one, weights, quiet, refine, high_view, depth_mirror, smooth_keypoints)


def parse_person(text: str | None) -> int | None:
    """`--person N` as typed -> N (None when not given); CliError for anything but a count from 1."""
    if text is None:
        return None
    try:
        person = int(text)
    except ValueError:
        raise CliError(f"--person takes a number from 1 or 'all', got {text!r}") from None
    check_person(person)
    return person


def register(app: typer.Typer) -> None:
    app.command("video", epilog=EPILOG, no_args_is_help=True)(video)
