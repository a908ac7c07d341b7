"""`motionet rig FILE`: how the rig of a mocap file maps onto the project's 17 joints, its units,
up axis, frame rate, stature and length, and a check image; the way to find out what a
--joint-map must fix before training or evaluating on a new rig."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..errors import CliError
from . import DebugOpt, JointMapOpt, QuietOpt, check_input_file, effective_flags

EPILOG = """\
[bold]Examples[/]

  [green]motionet rig walk.bvh -o check.png[/]
      the mapping found, and an image of the rig with the 17 mapped joints marked

  [green]motionet rig walk.bvh --joint-map fix.toml[/]
      the same with your corrections (TOML: left_knee = "LeftShin"; units = "inch")
"""


def describe(mapped) -> list[str]:
    """The report lines of a `MappedClip` (what `motionet rig` prints)."""
    m = mapped.mapping
    seconds = mapped.num_frames / mapped.fps
    unit = m.unit + (" (inferred from stature)" if m.unit_inferred else "")
    lines = [
        f"{mapped.path}: {len(mapped.joint_names)} joints, {mapped.num_frames} frames, {mapped.fps:g} fps ({seconds:.1f} s)",
        f"units {unit}; up axis {m.up_axis}; stature {m.stature_m:.2f} m"
        + (f" (a character scaled x{m.scale:.2f}, used at {m.stature_m / m.scale:.2f} m)" if m.scale != 1.0 else "")
        + f"; left/right by {m.sides}",
    ]
    width = max(len(s.joint) for s in m.sources)
    for s in m.sources:
        what = s.rig if s.rig is not None else f"({s.how})"
        mark = "  [from joint map]" if s.how == "map" else "  [estimated]" if s.estimated else ""
        lines.append(f"  {s.joint:<{width}}  {what}{mark}")
    toes = ", ".join(t if t else "none" for t in m.toes)
    lines.append(f"  {'toes':<{width}}  {toes} (right, left)")
    lines += [f"note: {n}" for n in m.notes]
    return lines


def register(app: typer.Typer) -> None:
    @app.command(epilog=EPILOG, rich_help_panel="Training")
    def rig(
        file: Annotated[Path, typer.Argument(metavar="FILE", help="A .bvh, or an .amc with its .asf beside it.", show_default=False)],
        output: Annotated[Path | None, typer.Option("--output", "-o", metavar="PNG", help="Write a check image of the rig with the 17 mapped joints marked.", show_default=False)] = None,
        joint_map: JointMapOpt = None,
        frame: Annotated[int, typer.Option(help="Frame shown in the check image.")] = 0,
        fps: Annotated[float | None, typer.Option(help="Frame rate of an AMC when no manifest.csv gives it.", show_default=False)] = None,
        quiet: QuietOpt = False,
        debug: DebugOpt = False,
    ) -> None:
        """Show how a mocap file's rig maps onto the 17 joints (units, up axis, fps, stature)."""
        quiet, _ = effective_flags(quiet, debug)
        check_input_file(file, "FILE")
        if output is not None:
            if output.suffix.lower() != ".png":
                raise CliError("the check image must be a .png", output)
            if not output.parent.is_dir():
                raise CliError("output folder does not exist", output.parent)
        from model.mocap import map_rig, read_joint_map, read_mocap

        jm = read_joint_map(joint_map) if joint_map is not None else None
        mapped = map_rig(read_mocap(file, fps=fps), jm)
        if not 0 <= frame < mapped.num_frames:
            raise CliError(f"--frame must be in 0..{mapped.num_frames - 1}, got {frame}")
        if not quiet:
            typer.echo("\n".join(describe(mapped)))
        if output is not None:
            from ..render.rig_check import write_rig_check

            write_rig_check(mapped, output, frame)
            if not quiet:
                typer.echo(f"check image: {output}")
