"""The `motionet` command line: `main()` is the installed entry point.

`main()` rewrites `motionet clip.mp4 ...` to `motionet video clip.mp4 ...`, runs the typer
app and turns every failure into one line on stderr (exit 2 for bad input, 1 for a bug, 130
for Ctrl-C); `--debug` adds the traceback.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

import typer

from . import __version__
from .commands import STATE, register
from .errors import EXIT_FAILURE, EXIT_INTERRUPTED, report_exception
from .pipeline import VIDEO_SUFFIXES

EPILOG = """\
[bold]Examples[/]

  [green]motionet dance.mp4 -o dance.bvh[/]
      a video to a rig-ready BVH (short for [bold]motionet video[/])

  [green]motionet video dance.mp4 -o dance.glb -o dance.npz --height 1.68[/]
      several formats at once, skeleton scaled to the performer

  [green]motionet keypoints openpose_json/ -o walk.bvh --fps 30[/]
      start from OpenPose JSON keypoints instead of a video (a folder of JSON
      files as the first argument is short for [bold]motionet keypoints[/])

  [green]motionet video --help[/]
      all options of one command
"""

app = typer.Typer(
    name="motionet",
    help="Turn a monocular video of one person into a rig-ready 3D animation (BVH, GLB, NPZ) "
    "with MotioNet, on a CPU, offline.",
    epilog=EPILOG,
    rich_markup_mode="rich",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,  # errors are reported by `commands.guard` / `main`
    context_settings={"help_option_names": ["-h", "--help"]},
)

GLOBAL_FLAGS = ("-q", "--quiet", "--debug")


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"motionet {__version__}")
        raise typer.Exit()


@app.callback()
def _global_options(
    version: Annotated[
        bool | None,
        typer.Option("--version", callback=_print_version, is_eager=True, help="Show the version and exit."),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress and no summary; errors only.")] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show full tracebacks on errors.")] = False,
) -> None:
    STATE.quiet = quiet
    STATE.debug = debug


register(app)


def command_names() -> set[str]:
    """Names of the registered subcommands (what `motionet NAME` dispatches to)."""
    names = set()
    for info in app.registered_commands:
        if info.name:
            names.add(info.name)
        elif info.callback is not None:
            names.add(info.callback.__name__.replace("_", "-"))
    names.update(g.name for g in app.registered_groups if g.name)
    return names


def rewrite_argv(argv: Sequence[str], commands: set[str] | None = None) -> list[str]:
    """`[--quiet] clip.mp4 -o x.bvh` -> `[--quiet] video clip.mp4 -o x.bvh`, and
    `openpose_json/ --fps 30 -o x.bvh` -> `keypoints openpose_json/ --fps 30 -o x.bvh`.

    Applies when the first argument after the global flags is not a subcommand and is an
    existing file or has a video suffix (video), or an existing folder holding JSON files
    (keypoints); everything else is left for typer to parse.
    """
    argv = list(argv)
    commands = command_names() if commands is None else commands
    i = 0
    while i < len(argv) and argv[i] in GLOBAL_FLAGS:
        i += 1
    if i == len(argv):
        return argv
    first = argv[i]
    if first in commands or first.startswith("-"):
        return argv
    path = Path(first)
    if path.suffix.lower() in VIDEO_SUFFIXES or path.is_file():
        return argv[:i] + ["video"] + argv[i:]
    if path.is_dir() and next(path.glob("*.json"), None) is not None:
        return argv[:i] + ["keypoints"] + argv[i:]
    return argv


def _exit_code(code: object) -> int:
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    sys.stderr.write(f"{code}\n")
    return EXIT_FAILURE


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI on `argv` (default `sys.argv[1:]`) and return the exit code."""
    args = rewrite_argv(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    STATE.quiet = STATE.debug = False
    try:
        app(args=args, prog_name="motionet")
        code = 0
    except SystemExit as exc:
        code = _exit_code(exc.code)
    except (Exception, KeyboardInterrupt) as exc:  # outside a guarded command (e.g. import, group)
        code = report_exception(exc, debug)
    if code == EXIT_INTERRUPTED and argv is None:
        # The real process after Ctrl-C (outputs already cleaned up, checkpoints saved): leave
        # without the interpreter's teardown. That teardown destroys the BlazePose graphs while
        # their tracker threads may still be inside them, and the C++ runtime then aborts
        # ("terminate called without an active exception", signal 6) instead of exiting 130.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
