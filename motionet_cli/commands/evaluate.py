"""`motionet evaluate`: accuracy on held-out mocap, in millimetres."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from model.library import SHARED_MOCAP

from ..errors import CliError
from . import (DebugOpt, HighViewOpt, JointMapOpt, QuietOpt, RefineOpt, SmoothKeypointsOpt, StrictOpt, ThreadsOpt, WeightsOpt, check_high_view, check_input_file,
               check_joint_map, check_threads, effective_flags)

EPILOG = """\
[bold]Examples[/]

  [green]motionet evaluate ~/mocap_test[/]
      the shipped weights on your own held-out BVH/AMC clips

  [green]motionet evaluate ../shared/data/mocap/val --weights runs/mine/best.pt --json[/]
      one JSON object with every metric, clean and with simulated detector noise

  [green]motionet evaluate ~/mocap_test --joint-map mine.toml --per-clip[/]
      a rig that needs a joint map; every clip's P-MPJPE, worst first

  [green]motionet evaluate ~/mocap_test --jitter 1[/]
      the noisy column shaken as much as real detectors shake (2-3x the paper's noise)

Clips are projected with fixed seeded cameras (--seed), so numbers are comparable across runs.
Files that cannot be read or mapped are skipped and named (--strict refuses instead).
"""

ROWS = (
    ("MPJPE (mm)", "mpjpe_mm", "{:.1f}"),
    ("P-MPJPE (mm)", "pmpjpe_mm", "{:.1f}"),
    ("bone length error (mm)", "bone_error_mm", "{:.1f}"),
    ("foot contact accuracy", "contact_accuracy", "{:.3f}"),
    ("foot contact F1 right / left", ("contact_f1_right", "contact_f1_left"), "{:.3f}"),
    ("foot skating in contact (mm/frame)", "foot_skating_mm", "{:.1f}"),
    ("  mocap's own (mm/frame)", "true_foot_skating_mm", "{:.1f}"),
    ("rotation velocity W1 (deg/frame)", "rotation_velocity_w1_deg", "{:.2f}"),
    ("acceleration error (mm/frame²)", "acceleration_error_mm", "{:.2f}"),
)
WORLD_ROWS = (
    ("torso lean error (deg)", "torso_lean_error_deg", "{:.1f}"),
    ("  lean from vertical, error (deg)", "lean_from_vertical_error_deg", "{:.1f}"),
    ("gravity-aligned MPJPE (mm)", "gravity_mpjpe_mm", "{:.1f}"),
    ("P-MPJPE, same run (mm)", "pmpjpe_mm", "{:.1f}"),
    ("world up error, mean / median (deg)", ("up_error_deg", "up_error_median_deg"), "{:.1f}"),
    ("camera pitch / roll error, median (deg)", ("pitch_error_median_deg", "roll_error_median_deg"), "{:.1f}"),
    ("foot contact F1 right / left", ("contact_f1_right", "contact_f1_left"), "{:.3f}"),
    ("  contact precision / recall", ("contact_precision", "contact_recall"), "{:.3f}"),
    ("floor error in contact (mm)", "floor_error_mm", "{:.1f}"),
    ("feet > 2 cm below the floor (share)", "sunk_share", "{:.3f}"),
    ("  mocap's own (share)", "sunk_share_truth", "{:.3f}"),
    ("foot skating in contact (mm/frame)", "foot_slide_mm", "{:.1f}"),
    ("  mocap's own (mm/frame)", "foot_slide_truth_mm", "{:.1f}"),
    ("root path error (mm)", "root_error_mm", "{:.0f}"),
    ("root acceleration error (mm/frame²)", "root_accel_error_mm", "{:.2f}"),
)


def _table(title: str, rows, clean, noisy, noisy_label: str = "detector noise"):
    """A rich table of `rows` (label, key or keys, format) for the clean and noisy metrics."""
    from rich.table import Table

    table = Table(title=title)
    table.add_column("metric")
    table.add_column("clean 2D", justify="right")
    table.add_column(noisy_label, justify="right")
    for label, key, fmt in rows:
        table.add_row(label, _cell(clean, key, fmt), _cell(noisy, key, fmt))
    return table


def _cell(metrics, key, fmt: str) -> str:
    keys = key if isinstance(key, tuple) else (key,)
    return " / ".join(fmt.format(getattr(metrics, k)) for k in keys)


SUBSET_LABELS = (
    ("short_clips", "short clips (<= {short} frames)"),
    ("long_clips", "longer clips"),
    ("non_upright", "non-upright (lying, bent over, squatting)"),
    ("upright", "upright frames"),
)


def _subset_table(report):
    """Short clips and non-upright poses apart (issue 20): MPJPE and P-MPJPE, clean / noisy."""
    from rich.table import Table

    from model.evaluate import SHORT_CLIP_FRAMES

    table = Table(title="by clip length and pose (mm, clean 2D / detector noise)")
    table.add_column("subset")
    for column in ("clips", "frames", "MPJPE", "P-MPJPE"):
        table.add_column(column, justify="right")
    for key, label in SUBSET_LABELS:
        clean, noisy = report.subsets_clean.get(key), report.subsets_noisy.get(key)
        if clean is None:
            continue
        pair = lambda a, b: "-" if a is None else f"{a:.1f} / {b:.1f}"  # noqa: E731
        table.add_row(label.format(short=SHORT_CLIP_FRAMES), str(clean.clips), str(clean.frames),
                      pair(clean.mpjpe_mm, noisy.mpjpe_mm), pair(clean.pmpjpe_mm, noisy.pmpjpe_mm))
    return table


def register(app: typer.Typer) -> None:
    @app.command(epilog=EPILOG, rich_help_panel="Training")
    def evaluate(
        data: Annotated[list[Path] | None, typer.Argument(metavar="DIR...", help="Held-out mocap folders or files (default: ../shared/data/mocap/val when present).", show_default=False)] = None,
        weights: WeightsOpt = None,
        high_view: HighViewOpt = None,
        refine: RefineOpt = True,
        smooth_keypoints: SmoothKeypointsOpt = True,
        as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of a table.")] = False,
        seed: Annotated[int, typer.Option(help="Seed of the fixed cameras and noise.")] = 2020,
        fps: Annotated[float | None, typer.Option(help="Frame rate of AMC files when no manifest.csv gives it.", show_default=False)] = None,
        cache: Annotated[Path | None, typer.Option(metavar="DIR", help="Cache of parsed clips.", show_default=False)] = None,
        world: Annotated[bool, typer.Option("--world/--no-world", help="Also the world-frame metrics (torso lean, gravity-aligned MPJPE, camera pitch/roll, contact F1, floor, foot skating, the root's path and jitter) through the whole video path on widened cameras; about doubles the time.")] = True,
        joint_map: JointMapOpt = None,
        strict: StrictOpt = False,
        per_clip: Annotated[bool, typer.Option("--per-clip", help="Also list every clip's P-MPJPE (worst first).")] = False,
        jitter: Annotated[float, typer.Option("--jitter", metavar="X", min=0.0, help="Also shake the noisy 2D from frame to frame as a real detector does, X times the level measured on real footage (model/detector_jitter.json; 1: as measured, 0: the paper's noise only).")] = 0.0,
        threads: ThreadsOpt = None,
        quiet: QuietOpt = False,
        debug: DebugOpt = False,
    ) -> None:
        """Report MPJPE, P-MPJPE, bone, contact, skating and rotation-velocity errors on held-out mocap."""
        import torch
        from rich.console import Console

        from model.detector_jitter import measured_jitter
        from model.evaluate import evaluate as run_evaluation
        from model.inference import load_predictor
        from model.library import build_library

        quiet, _ = effective_flags(quiet, debug)
        check_threads(threads)
        check_input_file(weights, "--weights")
        check_joint_map(joint_map)
        if threads:
            torch.set_num_threads(threads)
        dirs = list(data or [])
        if not dirs:
            default = SHARED_MOCAP / "val"
            if not default.is_dir():
                raise CliError("no evaluation data: pass DIR (a folder of .bvh and/or .amc files)")
            dirs = [default]
        check_high_view(high_view)
        predictor = load_predictor(weights, refine=refine, high_view_weights=high_view)
        if not smooth_keypoints:
            predictor.keypoint_window = 0
        from model.mocap.rig_mapper import read_joint_map

        library = build_library(dirs, fps=fps, cache_dir=cache, strict=strict,
                                joint_map=read_joint_map(joint_map) if joint_map is not None else None)
        console = Console(stderr=True)
        if not quiet:
            for skip in library.skipped:
                console.print(f"skipped {skip.path}: {skip.reason}", highlight=False, markup=False)
        from rich.progress import Progress

        with Progress(console=console, disable=quiet or as_json or not console.is_terminal, transient=True) as progress:
            task = progress.add_task("evaluating", total=(4 if world else 2) * len(library.clips))
            report = run_evaluation(library, predictor, seed=seed, world=world,
                                    progress=lambda d, t: progress.update(task, completed=d),
                                    jitter=measured_jitter(jitter))
        if as_json:
            typer.echo(json.dumps(report.to_dict(), indent=None, sort_keys=True))
            return
        fit = "with the 2D fit" if report.refined else "network only (--no-refine)"
        title = f"{report.clips} clips, {report.frames} frames at 30 fps, {fit} — {report.weights}"
        if report.high_view_weights:
            n = report.high_view_clips
            title += (f" + high-view {report.high_view_weights} "
                      f"({n.get('clean', 0)} / {n.get('noisy', 0)} clips clean / noisy)")
        noisy_label = f"detector noise + jitter ×{jitter:g}" if jitter > 0 else "detector noise"
        if report.keypoint_window > 1:
            title += f"; inputs smoothed over {report.keypoint_window} frames"
        Console().print(_table(title, ROWS, report.clean, report.noisy, noisy_label))
        Console().print(_subset_table(report))
        if report.world_clean is not None:
            title = "world frame, as imported: widened cameras (pitch -20..60°, roll ±15°, off-centre), the whole video path"
            Console().print(_table(title, WORLD_ROWS, report.world_clean, report.world_noisy, noisy_label))
        if per_clip:
            from rich.table import Table

            clips = Table(title="P-MPJPE per clip (mm), worst first")
            for column in ("clip", "frames", "clean 2D", noisy_label):
                clips.add_column(column, justify="left" if column == "clip" else "right")
            for c in sorted(report.per_clip, key=lambda c: -c.pmpjpe_noisy_mm):
                clips.add_row(c.name, str(c.frames), f"{c.pmpjpe_clean_mm:.1f}", f"{c.pmpjpe_noisy_mm:.1f}")
            Console().print(clips)
        if report.skipped:
            Console().print(f"{len(report.skipped)} file(s) skipped (named above)", highlight=False)
