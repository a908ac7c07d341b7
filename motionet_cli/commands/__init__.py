"""Subcommands of `motionet` and what they share: the global --quiet/--debug state, the
error guard every command runs under, and the post-processing/export options common to
`video` and `keypoints`."""

from __future__ import annotations

import enum
import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from model.motion_edit import ExportEdits, check_edits
from model.view_experts import HIGH_VIEW_MIN_PITCH_DEG

from ..errors import CliError, report_exception
from ..pipeline import Job, PipelineOptions, PipelineResult, Predictor
from ..progress import Reporter

F = TypeVar("F", bound=Callable[..., Any])

POST_PANEL = "Post-processing and export"
EDIT_PANEL = "Export options (every output format)"
RUN_PANEL = "Run"


@dataclass
class GlobalState:
    """Options given before the subcommand (`motionet --quiet video ...`); reset per invocation."""

    quiet: bool = False
    debug: bool = False


STATE = GlobalState()


def guard(func: F) -> F:
    """Run a command so that failures are one line on stderr (traceback only under --debug),
    InputError exits 2, Ctrl-C exits 130 and anything unexpected exits 1.

    Typer's own usage errors and exits pass through untouched.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (typer.Exit, typer.Abort, typer.TyperException):
            raise
        except (Exception, KeyboardInterrupt) as exc:
            debug = STATE.debug or bool(kwargs.get("debug"))
            raise typer.Exit(report_exception(exc, debug)) from None

    wrapper._motionet_guarded = True  # type: ignore[attr-defined]
    return wrapper  # type: ignore[return-value]


class Units(str, enum.Enum):
    cm = "cm"
    m = "m"


# Options shared by `video` and `keypoints` (typer's Annotated style, defaults on the parameters).
OutputOpt = Annotated[
    list[str],
    typer.Option(
        "--output",
        "-o",
        metavar="OUT",
        help="Output file: [bold].bvh[/], [bold].fbx[/], [bold].glb[/] or [bold].npz[/] (repeat -o for several), "
        "or a folder ending with [bold]/[/] to write FOLDER/<name>.bvh.",
        show_default=False,
    ),
]
HeightOpt = Annotated[
    float | None,
    typer.Option(
        "--height",
        metavar="METRES",
        help="Performer's standing height in metres; the skeleton is scaled to it "
        "(default: the model's standard stature, 1.75 m).",
        show_default=False,
        rich_help_panel=POST_PANEL,
    ),
]
FocalOpt = Annotated[
    str | None,
    typer.Option(
        "--focal",
        metavar="PX|MMmm",
        help="Camera focal length: pixels (e.g. 1390), or the 35 mm-equivalent length the maker "
        "quotes (e.g. 26mm for a phone's main camera, 13mm for its ultra-wide). Default: the image "
        "diagonal, a 53° diagonal field of view. With it, the scene's vertical edges also set the "
        "camera's pitch.",
        show_default=False,
        rich_help_panel=POST_PANEL,
    ),
]
UnitsOpt = Annotated[
    Units, typer.Option("--units", help="Length unit of BVH output (GLB and NPZ are always metres).", rich_help_panel=POST_PANEL)
]
FootIKOpt = Annotated[
    bool,
    typer.Option("--foot-ik/--no-foot-ik", help="Pin feet in contact with the floor (removes foot sliding).", rich_help_panel=POST_PANEL),
]
FloorLevelsOpt = Annotated[
    bool,
    typer.Option(
        "--floor-levels",
        help="Where the feet stand steadily at another level for half a second or more (stepped or jumped "
        "down off something, or up onto it), hold their contacts there instead of on the one floor. "
        "The levels are reported either way.",
        rich_help_panel=POST_PANEL,
    ),
]
CameraSpaceOpt = Annotated[
    bool,
    typer.Option(
        "--camera-space",
        help="Keep the network's camera frame instead of standing the motion on a floor at y = 0.",
        rich_help_panel=POST_PANEL,
    ),
]
CameraPitchOpt = Annotated[
    float | None,
    typer.Option(
        "--camera-pitch",
        metavar="DEG",
        help="The camera's known tilt in degrees, + looking down (e.g. 0 for a levelled tripod); "
        "replaces the estimated pitch for the floor and the choice of network.",
        show_default=False,
        rich_help_panel=POST_PANEL,
    ),
]
CameraRollOpt = Annotated[
    float | None,
    typer.Option(
        "--camera-roll",
        metavar="DEG",
        help="The camera's known roll about its view axis in degrees; replaces the estimated roll.",
        show_default=False,
        rich_help_panel=POST_PANEL,
    ),
]
SceneLinesOpt = Annotated[
    bool,
    typer.Option(
        "--scene-lines/--no-scene-lines",
        help="Read the camera's roll from the scene's vertical edges (walls, posts, door frames) where they "
        "settle it, and bound its pitch (with --focal: read the pitch too).",
        rich_help_panel=POST_PANEL,
    ),
]
FocalFromSceneOpt = Annotated[
    bool | None,
    typer.Option(
        "--focal-from-scene/--no-focal-from-scene",
        help="Without --focal, take the focal length from the scene's horizontal edges (two walls at right "
        "angles, with the vertical edges) where they give one (the default wherever the scene's edges are "
        "read); with --no-focal-from-scene it is only reported.",
        show_default=False,
        rich_help_panel=POST_PANEL,
    ),
]
RefineOpt = Annotated[
    bool,
    typer.Option(
        "--refine/--no-refine",
        help="Fit the network's 3D motion to the 2D keypoints (rotations, depth, bone proportions); "
        "--no-refine keeps the raw network output.",
        rich_help_panel=POST_PANEL,
    ),
]
DepthMirrorOpt = Annotated[
    bool,
    typer.Option(
        "--depth-mirror/--no-depth-mirror",
        help="Where a body seen from far above is fitted leaning away and its depth mirror (the same 2D) "
        "stands upright, fit it again from the mirror and keep that if it reprojects as well (the summary's "
        "'depth reading' line says where); --no-depth-mirror keeps the first fit.",
        rich_help_panel=POST_PANEL,
    ),
]
SmoothKeypointsOpt = Annotated[
    bool,
    typer.Option(
        "--smooth-keypoints/--no-smooth-keypoints",
        help="Smooth the 2D keypoints over 7 frames (0.23 s) before the network: real detectors shake "
        "2-3x more than the networks were trained on, and the motion would shake with them (the summary's "
        "'keypoint jitter' line says how much); --no-smooth-keypoints for keypoints that are already smooth.",
        rich_help_panel=POST_PANEL,
    ),
]
# The export edits (model.motion_edit), shared by `video` and `keypoints`. `keypoints` already
# has --fps for the input's rate, so the output rate is --output-fps there; `video` takes both.
InPlaceOpt = Annotated[
    bool,
    typer.Option(
        "--in-place",
        help="Remove the root's (hips') horizontal motion, world X and Z, keeping its height and "
        "every rotation: a walk on the spot, for game locomotion cycles.",
        rich_help_panel=EDIT_PANEL,
    ),
]
StartOpt = Annotated[
    float | None,
    typer.Option("--start", metavar="S", help="Keep the frames from S seconds on (default: the start).",
                 show_default=False, rich_help_panel=EDIT_PANEL),
]
EndOpt = Annotated[
    float | None,
    typer.Option("--end", metavar="S", help="Keep the frames before S seconds (default: to the end).",
                 show_default=False, rich_help_panel=EDIT_PANEL),
]
OUTPUT_FPS_HELP = ("Resample the output to N frames per second (rotations by quaternion slerp, the root "
                   "linearly, foot contacts from the nearest frame; default: the input's rate).")
TposeFrameOpt = Annotated[
    bool,
    typer.Option(
        "--tpose-frame",
        help="Add a T-pose frame 0 (the rest pose, standing on the floor) before the motion, as "
        "retargeting tools and MotionBuilder characterisation expect.",
        rich_help_panel=EDIT_PANEL,
    ),
]
WeightsOpt = Annotated[
    Path | None,
    typer.Option("--weights", metavar="FILE", help="Network weights (default: the weights shipped with motionet).", show_default=False, rich_help_panel=RUN_PANEL),
]
HighViewOpt = Annotated[
    str | None,
    typer.Option("--high-view", metavar="FILE|none", help=f"The network for clips whose estimated camera looks down more than {HIGH_VIEW_MIN_PITCH_DEG:.0f}° (default: the one shipped beside the default weights, none with --weights; none: always the main network).", show_default=False, rich_help_panel=RUN_PANEL),
]
ThreadsOpt = Annotated[
    int | None,
    typer.Option("--threads", metavar="N", help="CPU threads for torch and OpenCV (default: the libraries' choice).", show_default=False, rich_help_panel=RUN_PANEL),
]
JointMapOpt = Annotated[
    Path | None,
    typer.Option("--joint-map", metavar="FILE", help="TOML or JSON file naming rig joints for project joints "
                 "(e.g. left_knee = \"LeftShin\", units = \"inch\") where the automatic rig mapping is wrong; "
                 "see `motionet rig`.", show_default=False),
]
StrictOpt = Annotated[
    bool,
    typer.Option("--strict", help="Refuse on the first mocap file that cannot be read or mapped "
                 "(default: skip it and name it with its reason)."),
]
PERSON_HELP = (
    "Which person to follow when several are in view: 1 = the largest and most persistent "
    "(the default), 2 = the next, ..."
)
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress and no summary; errors only.", rich_help_panel=RUN_PANEL)]
DebugOpt = Annotated[bool, typer.Option("--debug", help="Show full tracebacks on errors.", rich_help_panel=RUN_PANEL)]


def effective_flags(quiet: bool, debug: bool) -> tuple[bool, bool]:
    """Combine the global and the per-command --quiet/--debug."""
    return quiet or STATE.quiet, debug or STATE.debug


def parse_focal(text: str | None) -> tuple[float | None, float | None]:
    """`--focal`'s value as (pixels, 35 mm-equivalent millimetres), at most one of them set:
    "1390" is pixels, "26mm" (or "26 mm") the length a phone or camera maker quotes. One-line
    CliError for anything else, or a length that is not positive."""
    if text is None:
        return None, None
    raw = text.strip().lower()
    mm = raw.endswith("mm")
    try:
        value = float(raw[:-2].strip() if mm else raw)
    except ValueError:
        raise CliError(f"--focal must be pixels (e.g. 1390) or a 35 mm-equivalent length (e.g. 26mm), got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise CliError(f"--focal must be a positive {'length' if mm else 'number of pixels'}, got {text!r}")
    return (None, value) if mm else (value, None)


def pipeline_options(
    height: float | None, focal: str | None, units: Units, foot_ik: bool, camera_space: bool,
    edits: ExportEdits | None = None, camera_pitch: float | None = None, camera_roll: float | None = None,
    scene_lines: bool = True, focal_from_scene: bool | None = False, floor_levels: bool = False,
) -> PipelineOptions:
    """Validate the shared option values (one-line CliError) and bundle them. `edits` are
    checked here for values no clip accepts, and against the clip once its length is known."""
    from model.camera_tilt import CameraTilt

    for flag, angle in (("--camera-pitch", {"pitch_deg": camera_pitch}), ("--camera-roll", {"roll_deg": camera_roll})):
        try:
            CameraTilt(**angle)
        except ValueError as exc:
            raise CliError(f"{flag}: {exc}") from None
    tilt = CameraTilt(camera_pitch, camera_roll)
    if camera_space and floor_levels:
        raise CliError("--floor-levels holds the feet on floors, which --camera-space does not have")
    if camera_space and tilt.given:
        raise CliError(f"--camera-{tilt.given[0]} sets the world frame's up, which --camera-space does not use")
    if height is not None:
        from model.postprocess.height import check_height

        if 50.0 <= height <= 250.0:
            raise CliError(f"--height is in metres, got {height:g} (did you mean {height / 100:g}?)")
        try:
            check_height(height)
        except ValueError as exc:
            raise CliError(f"--height: {exc}") from None
    focal_px, focal_35mm = parse_focal(focal)
    clash = ("--focal" if focal is not None else "--no-scene-lines" if not scene_lines else
             "--camera-space" if camera_space else "--camera-pitch with --camera-roll" if len(tilt.given) == 2
             else None)
    if focal_from_scene and clash:  # asked for in so many words: say why it cannot be
        raise CliError(f"--focal-from-scene reads the scene's edges, which {clash} leaves unread"
                       if clash != "--focal" else "--focal-from-scene and --focal both set the focal length")
    # Not asked either way: on wherever the scene's edges are read and no focal length is given
    # (bench/RESULTS.md 30).
    focal_from_scene = clash is None if focal_from_scene is None else focal_from_scene
    edits = edits or ExportEdits()
    try:
        check_edits(edits)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return PipelineOptions(
        height_m=height, focal_px=focal_px, focal_35mm=focal_35mm, units=units.value, foot_ik=foot_ik,
        camera_space=camera_space,
        edits=edits, camera_tilt=tilt, scene_lines=scene_lines, focal_from_scene=focal_from_scene,
        floor_levels=floor_levels,
    )


def check_threads(threads: int | None) -> None:
    if threads is not None and threads < 1:
        raise CliError(f"--threads must be at least 1, got {threads}")


def check_person(person: int | None) -> None:
    if person is not None and person < 1:
        raise CliError(f"--person counts from 1 (1 = the most prominent person), got {person}")


def check_input_file(path: Path | None, option: str) -> None:
    """An optional file option (--weights, --detector-model) must name an existing file."""
    if path is None:
        return
    if not path.exists():
        raise CliError(f"{option}: no such file", path)
    if not path.is_file():
        raise CliError(f"{option}: not a file", path)


def check_high_view(value: str | None) -> None:
    """--high-view: "none" or an existing file."""
    if value is not None and value.lower() != "none":
        check_input_file(Path(value), "--high-view")


def check_joint_map(path: Path | None) -> None:
    """Read a --joint-map early so a bad one is one line before any work starts."""
    if path is not None:
        from model.mocap.rig_mapper import read_joint_map

        read_joint_map(path)


def register(app: typer.Typer) -> None:
    """Add `video` and `keypoints`, then `train`/`evaluate`/`view`/`rig` where those modules exist."""
    import importlib

    from . import keypoints, video

    video.register(app)
    keypoints.register(app)
    for name in ("train", "evaluate", "view", "rig"):
        module_name = f"{__name__}.{name}"
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue  # not written (yet): the app works without it
            raise
        module.register(app)
    for info in app.registered_commands:
        if info.callback is not None and not getattr(info.callback, "_motionet_guarded", False):
            info.callback = guard(info.callback)


def run_jobs(
    jobs: list[Job],
    run_one: Callable[[Job, Predictor, Reporter], PipelineResult | list[PipelineResult]],
    weights: Path | None,
    quiet: bool,
    refine: bool = True,
    high_view: str | None = None,
    depth_mirror: bool = True,
    smooth_keypoints: bool = True,
) -> list[PipelineResult]:
    """Load the network once, run `run_one(job, predictor, reporter)` per job, print a summary
    after each. The model-load time is charged to the first job's timings. refine: fit the
    network's motion to the 2D keypoints (`model.refine`); high_view: --high-view;
    depth_mirror: False for --no-depth-mirror (`model.depth_mirror` off); smooth_keypoints:
    False for --no-smooth-keypoints (`Predictor.keypoint_window` 0)."""
    import dataclasses
    import time

    from ..pipeline import load_predictor
    from ..progress import make_reporter
    from ..summary import print_summary

    reporter = make_reporter(quiet)
    t0 = time.perf_counter()
    reporter.note("loading the network ...")
    predictor = load_predictor(weights, refine=refine, high_view=high_view)
    if not depth_mirror:
        predictor.depth_mirror = None  # Predictor.depth_mirror: None keeps the first fit
    if not smooth_keypoints:
        predictor.keypoint_window = 0
    load_s = time.perf_counter() - t0
    results = []
    for i, job in enumerate(jobs):
        produced = run_one(job, predictor, reporter)  # a list with --person all: one per person
        for k, result in enumerate(produced if isinstance(produced, list) else [produced]):
            if i == 0 and k == 0:
                result = dataclasses.replace(result, timings=dataclasses.replace(result.timings, load_s=load_s))
            results.append(result)
            if not quiet:
                print_summary(result)
    return results
