"""The one-screen summary printed after each input: what was read, what was assumed, how long
each stage took and where the results went."""

from __future__ import annotations

from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from model import skeleton as S
from model.view_experts import HIGH_VIEW_MIN_PITCH_DEG

from .pipeline import PipelineResult

# model.postprocess.world.GroundMethod -> words
_GROUND_METHODS = {
    "plane": "up from the floor fitted to the foot contacts",
    "line": "up from a line of foot contacts and the camera's up axis",
    "gravity": "up from the estimated gravity",
    "camera_up": "[yellow]no gravity estimate and too few foot contacts: up is the camera's up axis[/]",
}


def _focal_note(r) -> str:
    """Where the focal length came from, and what the scene's horizontal edges said of it
    (`MotionReport.scene_focal`, searched whenever the vertical edges settled up without
    --focal) or the file of its camera (`MotionReport.recorded_camera`)."""
    found = getattr(r, "scene_focal", None)
    camera = getattr(r, "recorded_camera", None)
    if getattr(r, "focal_from_scene", False):
        instead = "the one recorded in the file" if camera is not None and camera.focal_35mm else "the diagonal"
        return (f" (from the scene's horizontal edges, ±{100 * found.log_error:.0f}%; "
                f"--no-focal-from-scene for {instead})")
    if getattr(r, "focal_recorded", False):
        lens = camera.lens_model or camera.device
        return f" (recorded in the file: {r.focal_35mm:g} mm equivalent" + (f", {lens})" if lens else ")")
    if not r.focal_is_default:
        mm = getattr(r, "focal_35mm", None)
        return " (--focal)" if mm is None else f" (--focal {mm:g}mm, 35 mm equivalent)"
    if found is not None and found.found:
        return (f" (default: image diagonal; the scene's horizontal edges give {found.focal_px:.0f} px, "
                "which --focal-from-scene uses)")  # only with --no-focal-from-scene
    from model.camera import PHONE_MAIN_CAMERA_MM

    device = None if camera is None else camera.device
    if device:  # the file names its camera but not the lens: say which the suggestion is for
        return (f" (default: image diagonal; the file names its camera, {device}, but not the lens's focal length: "
                f"--focal {PHONE_MAIN_CAMERA_MM:g}mm for a phone's main camera)")
    return f" (default: image diagonal; pass --focal if known, e.g. --focal {PHONE_MAIN_CAMERA_MM:g}mm for a phone's main camera)"


# Labels stay this short so that the values keep most of an 80-column terminal (the summary's
# label column is as wide as its longest label); where a value came from goes in the value.
MAX_LABEL_CHARS = 25


def _angle_source(angle: str, given: tuple[str, ...], from_lines: tuple[str, ...], focal_known: bool) -> str:
    """Where the camera's "pitch" or "roll" came from: the user (--camera-pitch / --camera-roll),
    the scene's vertical edges (the pitch only with a known focal length; without one the edges
    bound the estimated pitch), or the gravity estimate."""
    if angle in given:
        return "given"
    if angle in from_lines:
        return "from the scene's edges" if angle == "roll" or focal_known else "bounded by the scene's edges"
    return "estimated"


def _camera_line(gravity, given: tuple[str, ...], from_lines: tuple[str, ...], focal_known: bool,
                 floor_angle_deg: float) -> str:
    """The camera row: each angle with its source, the fitted floor's angle to that up, and the
    flags for the angles the user may know better than the estimate (as for --focal)."""
    pitch = _angle_source("pitch", given, from_lines, focal_known)
    roll = _angle_source("roll", given, from_lines, focal_known)
    line = f"pitch {gravity.pitch_deg:+.1f}° (+ looks down; {pitch}), roll {gravity.roll_deg:+.1f}° ({roll})"
    if floor_angle_deg == floor_angle_deg:  # not NaN: a floor was fitted too
        line += f"; floor plane {floor_angle_deg:.1f}° from it"
    settled = given + tuple(a for a in from_lines if a == "roll" or focal_known)
    missing = [name for name in ("pitch", "roll") if name not in settled]
    if missing:
        line += f"; pass {' / '.join(f'--camera-{name}' for name in missing)} if known"
    return line


def _seconds(s: float) -> str:
    return f"{s:.2f} s" if s < 10 else f"{s:.1f} s"


def _source(result: PipelineResult) -> str:
    """The keypoint source without the person choice, which has its own row."""
    if result.person_choice:
        return result.source.replace(f": {result.person_choice}", "")
    return result.source


def _person(result: PipelineResult) -> str:
    asked = "the most prominent (default)" if result.person is None else f"#{result.person} (--person)"
    if result.person_choice:
        return f"{asked}: {escape(result.person_choice)}"
    return asked


def _root(result: PipelineResult) -> str:
    """Where the exported root joint is and what its path means, for importers' root-motion
    settings (Unity's Humanoid "Root Transform Position", Unreal's root motion)."""
    edits = result.edit_report
    where = f"{S.EXPORT_NAMES[0]} (the root joint of every output)"
    if edits is not None and edits.in_place:
        held = "X = Z = 0" if result.report.world_aligned else "the first frame's X and Z"
        return f"{where}; in place (--in-place): held at {held}, height kept"
    if result.report.world_aligned:
        return f"{where}; carries the root motion: starts at X = Z = 0 facing +Z"
    return f"{where}; in the camera frame (--camera-space)"


def _jitter_note(jitter: float, window: int) -> str:
    """The keypoint-jitter row: the clip's shake (`detector_jitter.clip_jitter`) beside the
    training 2D's and the real clips', and whether the inputs were smoothed against it."""
    from model.detector_jitter import REAL_JITTER, TRAINING_JITTER
    from model.keypoint_smoothing import SMOOTH_ABOVE

    text = (f"{1000 * jitter:.1f}‰ of body height a frame (training 2D {1000 * TRAINING_JITTER:.1f}‰, "
            f"real detectors on the shared clips {1000 * REAL_JITTER[0]:.1f}–{1000 * REAL_JITTER[1]:.1f}‰)")
    if window > 1:
        text += f"; smoothed over {window} frames before the network"
    elif jitter <= SMOOTH_ABOVE:
        text += "; steady enough, not smoothed"
    else:
        text += "; not smoothed (--no-smooth-keypoints)"
    if jitter > 2 * REAL_JITTER[1]:
        text += " [yellow](very shaky keypoints: the motion will shake too)[/]"
    return text


def _edit_rows(result: PipelineResult) -> list[tuple[str, str]]:
    """The export options applied and, when they change it, the frames every output holds."""
    edits = result.edit_report
    if edits is None:
        return []
    rows = [("export options", "; ".join(edits.applied) if edits.applied else "none")]
    if (edits.frames_out, edits.fps_out) != (edits.frames_in, edits.fps_in):
        seconds = edits.frames_out / edits.fps_out
        rows.append(("output frames", f"{edits.frames_out} at {edits.fps_out:g} fps ({seconds:.2f} s)"))
    return rows


def summary_rows(result: PipelineResult) -> list[tuple[str, str]]:
    """(label, value) rows, plain text with rich markup; separate from rendering so tests can
    check the content without parsing a table."""
    r = result.report
    t = result.timings
    rows: list[tuple[str, str]] = [
        ("input", f"{escape(str(result.input))} ({result.kind})"),
        ("keypoints", escape(_source(result))),
        ("frames", f"{result.frames} ({result.duration_s:.2f} s)"),
        ("fps", f"{result.input_fps:g} in, {result.output_fps:g} out"),
        ("image size", f"{result.image_size[0]}×{result.image_size[1]} px"
         + (" (estimated from the keypoints; pass --image-size)" if result.image_size_estimated else "")),
        ("person", _person(result)),
    ]
    pct = 100.0 * result.frames_missing / result.frames if result.frames else 0.0
    missing = f"{result.frames_missing} ({pct:.0f}%)"
    if result.frames_missing:
        missing += "; the motion there is the network's guess"
    rows.append(("frames without the person", missing))
    height = f"{r.height_m:.2f} m"
    height += " [yellow](default; pass --height for the real stature)[/]" if r.height_is_default else " (--height)"
    rows.append(("skeleton height", height))
    focal = f"{r.focal_px:.0f} px" + _focal_note(r)
    rows.append(("focal length", focal))
    gravity = getattr(r.world_alignment, "gravity", None)
    given = tuple(getattr(gravity, "given", ()))  # the camera angles the user gave (--camera-pitch/-roll)
    if r.world_aligned:
        method = getattr(r.world_alignment, "ground_method", None)
        how = _GROUND_METHODS.get(method, method)
        lines = tuple(getattr(gravity, "from_lines", ()))
        if method == "gravity" and given:
            how = "up from the given camera tilt" if len(given) == 2 else f"up from the given camera {given[0]} and the estimate"
        elif method == "gravity" and lines:
            how = "up from the scene's vertical edges" if len(lines) == 2 and r.focal_known else \
                "up from the estimated gravity and the scene's vertical edges"
        if method == "gravity":
            used = getattr(r.world_alignment, "contact_frames_used", 0)
            if used:
                how += ", level from the foot contacts"
            elif getattr(r.world_alignment, "level_from", None) == "still ankles":
                how += ", level from where a still foot stands (no contacts)"
            else:
                how += ", level from the lowest ankle (no contacts)"
        rows.append(("space", "world, floor at y = 0" + (f" ({how})" if how else "")))
        if gravity is not None:
            rows.append(("camera", _camera_line(gravity, given, tuple(getattr(gravity, "from_lines", ())), r.focal_known,
                                                getattr(r.world_alignment, "floor_gravity_angle_deg", float("nan")))))
        lens = getattr(r, "scene_lens", None)
        if lens is not None and lens.found:
            rows.append(("lens", lens.summary()))
        scene = getattr(r, "scene_vertical", None)
        if scene is not None:
            rows.append(("scene edges", scene.summary()))
        found = getattr(r, "scene_focal", None)
        if found is not None and not found.found:
            rows.append(("focal from the scene", found.summary()))
    else:
        rows.append(("space", "camera (--camera-space)"))
    if getattr(r, "network", "") == "high-view":
        rows.append(("network", f"the high-view network (camera {'given' if 'pitch' in given else 'estimated'} to look down "
                                f"more than {HIGH_VIEW_MIN_PITCH_DEG:.0f}°)"))
    contacts = getattr(r, "contact_report", None)
    if contacts is not None:
        rows.append(("foot contacts", f"{contacts.from_network} (frame, foot) from the network, "
                                      f"{contacts.added_from_motion} added from the motion (a foot still on the "
                                      "floor, or the lower foot carrying the body)"))
    planted = getattr(r, "planted_report", None)
    if planted is not None:
        rows.append(("feet on the floor", "no depth change needed" if planted.frames_slid == 0 else
                     f"body moved along the camera ray in {planted.frames_slid} frames "
                     f"(max {1000.0 * planted.max_slide_m:.0f} mm) to stand the planted feet on the floor"))
    own_floor = getattr(r, "own_floor_m", 0.0)
    if own_floor:  # --person all: this person's contacts stand on something above the shared floor
        rows.append(("own floor", f"{own_floor:+.2f} m from the shared floor (where this person's feet are in "
                                  "contact: a box, a stage, a roof); their feet are held there"))
    levels = tuple(getattr(r, "floor_levels_s", ()))
    if levels:  # model.postprocess.floor_levels: the feet stood at another level for a while
        spans = "; ".join(f"{height:+.2f} m from {start:.1f} to {end:.1f} s" for start, end, height in levels)
        held = ("contacts there are held on it" if getattr(r, "floor_levels_held", False)
                else "--floor-levels holds contacts there on it")
        rows.append(("floor levels", f"{spans}: the feet stood at another level there (stepped or jumped down "
                                     f"or up); {held}"))
    jitter = getattr(r, "keypoint_jitter", None)
    if jitter is not None:
        rows.append(("keypoint jitter", _jitter_note(jitter, int(getattr(r, "keypoint_window", 0)))))
    if r.reprojection is not None:
        before, after = (100.0 * x for x in r.reprojection)
        rows.append(("2D fit", f"reprojection {before:.1f}% → {after:.1f}% of body size"))
    mirrored = tuple(getattr(r, "depth_mirror_s", ()))
    if mirrored:  # model.depth_mirror: a body seen from far above, the fit's lean taken for its mirror
        spans = ", ".join(f"{start:.1f}–{end:.1f} s" for start, end in mirrored)
        rows.append(("depth reading", f"{sum(e - s for s, e in mirrored):.1f} s ({spans}) read as the upright "
                                      "mirror of the fit's reading: seen from far above, the 2D fits both"))
    if not r.foot_ik:
        rows.append(("foot IK", "off (--no-foot-ik)"))
    else:
        line = r.foot_ik_report.summary() if hasattr(r.foot_ik_report, "summary") else "on"
        rows.append(("foot IK", escape(line.removeprefix("foot IK: "))))
        sunk = getattr(r, "sunk_feet_report", None)
        if sunk is not None and sunk.lifted:  # postprocess.sunk_feet: feet the contacts missed
            rows.append(("feet below the floor", sunk.summary()))
    rows.append(("root", _root(result)))
    rows.extend(_edit_rows(result))
    stages = [
        ("detect" if result.kind == "video" else "read", t.keypoints_s),
        ("network", t.network_s),
        ("post", t.postprocess_s),
        ("export", t.export_s),
    ]
    if t.load_s > 0:
        # The order things ran in: video loads the network first, keypoints reads JSON first.
        stages.insert(0 if result.kind == "video" else 1, ("load model", t.load_s))
    rows.append(("time", ", ".join(f"{name} {_seconds(s)}" for name, s in stages)))
    rows.append(("total", f"{_seconds(t.total_s)} ({result.end_to_end_fps:.1f} frames/s end to end)"))
    for i, out in enumerate(result.outputs):
        rows.append(("output" if i == 0 else "", f"[bold]{escape(str(out))}[/]"))
    if result.keypoints_dir is not None:
        rows.append(("keypoints saved", escape(str(result.keypoints_dir))))
    return rows


def render_summary(result: PipelineResult) -> Table:
    """The summary as a two-column rich table."""
    table = Table(
        title=f"motionet: {escape(result.input.name)}",
        box=box.SIMPLE,
        show_header=False,
        title_justify="left",
        pad_edge=False,
    )
    table.add_column(style="cyan", no_wrap=True)
    table.add_column(overflow="fold")
    for label, value in summary_rows(result):
        table.add_row(label, value)
    return table


def print_summary(result: PipelineResult, console: Console | None = None) -> None:
    """Print the summary table (stdout by default; the progress display is on stderr)."""
    (console or Console()).print(render_summary(result))
