"""`motionet train`: retrain MotioNet on your own mocap (BVH and/or ASF/AMC folders)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from model.library import SHARED_MOCAP

from ..errors import CliError
from . import DebugOpt, JointMapOpt, QuietOpt, StrictOpt, ThreadsOpt, check_joint_map, check_threads, effective_flags


EPILOG = """\
[bold]Examples[/]

  [green]motionet train --data ~/mocap --val ~/mocap_val --out runs/mine[/]
      train on every .bvh/.amc under ~/mocap, validate on ~/mocap_val

  [green]motionet train --out runs/mine --resume[/]
      continue exactly where the last run (or a kill) stopped

  [green]motionet train --data ~/mocap --init-from weights/motionet_default.pt --lr 2e-4 --epochs 50 --out runs/tuned[/]
      fine-tune the shipped network on your own mocap instead of training from scratch

  [green]motionet train --data ~/mocap --out runs/hour --epochs 5000 --minutes 55 --dropout 0[/]
      a schedule that ends on time: the learning rate anneals over 55 minutes of training,
      however fast this machine is (--epochs only caps it)

  [green]motionet train --data ~/mocap --joint-map mine.toml --out runs/mine[/]
      a rig the automatic mapping gets wrong: name its joints (see [bold]motionet rig[/]);
      files that cannot be read or mapped are skipped and named (--strict refuses instead)

  [green]motionet train --data ~/mocap --out runs/ddp --processes 2[/]
      two training processes of one thread each (DistributedDataParallel over gloo), 16 clips
      each per step; on two CPU cores about as fast as one process with two threads (1.02x)

  [green]torchrun --nproc_per_node 2 -m motionet_cli.app train --data ~/mocap --out runs/ddp[/]
      the same through torchrun yourself (any launcher option; nccl on GPUs)

Checkpoints: OUT/last.pt (every --checkpoint-every steps, on Ctrl-C and at the end) and
OUT/best.pt (best validation MPJPE). --export FILE writes small fp16 inference weights.
"""


def _parse_dilations(text: str) -> tuple[int, ...]:
    """'1,1,3' -> (1, 1, 3); a bad list is a usage error."""
    try:
        values = tuple(int(part) for part in text.split(","))
    except ValueError:
        values = ()
    if not values or min(values) < 1:
        raise CliError(f"--dilations must be a comma-separated list of integers >= 1, got {text!r}")
    return values


def relaunch_command(ctx: typer.Context, quiet: bool, debug: bool) -> list[str]:
    """The command line that reruns this `train` call as one worker of a distributed run (one
    thread per process). Rebuilt from the parsed options, not from sys.argv, so it is the same
    however the command was invoked."""
    args: list[str] = []
    for param in ctx.command.params:
        if param.param_type_name != "option" or param.name not in ctx.params or param.name in ("processes", "threads", "quiet", "debug"):
            continue
        value = ctx.params[param.name]
        flag = max(param.opts, key=len)  # the long spelling
        if param.is_flag:
            args += [flag] if value else []
        elif param.multiple:
            for item in value or ():
                args += [flag, str(item)]
        elif value is not None:
            args += [flag, str(value)]
    args += ["--threads", "1"] + (["--quiet"] if quiet else []) + (["--debug"] if debug else [])
    return [sys.executable, "-m", "motionet_cli.app", "train", *args]


def run_relaunched(command: list[str], processes: int) -> None:
    """Run `command` in `processes` workers; a failure's exit status becomes ours."""
    from ..launch import run_workers

    code = run_workers(command, processes)
    if code != 0:
        raise typer.Exit(code)


def _default_dir(name: str) -> list[Path]:
    folder = SHARED_MOCAP / name
    return [folder] if folder.is_dir() else []


class _RichTrainReporter:
    """Progress bar over steps with the latest loss terms, and one line per epoch."""

    def __init__(self, quiet: bool):
        from rich.console import Console

        self.quiet = quiet
        self.console = Console(stderr=True)
        self.progress = None
        self.task = None

    def start(self, total_steps: int, first_step: int, info: str) -> None:
        if self.quiet:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self.console.print(f"[bold]training[/] {info}")
        self.progress = Progress(
            TextColumn("[bold blue]train"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[losses]}"),
            TimeElapsedColumn(), TimeRemainingColumn(), console=self.console, transient=False,
            disable=not self.console.is_terminal,
        )
        self.progress.start()
        self.task = self.progress.add_task("train", total=total_steps, completed=first_step, losses="")

    def step(self, step: int, losses, frames_per_second: float) -> None:
        if self.progress is not None:
            text = f"pos {losses.position:.3f} adv {losses.adversarial:.3f} D {losses.discriminator:.3f} {frames_per_second:,.0f} fr/s"
            self.progress.update(self.task, completed=step, losses=text)

    def epoch(self, report) -> None:
        if self.quiet:
            return
        m = report.mean_losses
        val = f" val MPJPE {report.val_mpjpe_mm:.1f} mm (best {report.best_val_mpjpe_mm:.1f})" if report.val_mpjpe_mm is not None else ""
        self.console.print(
            f"epoch {report.epoch:4d} step {report.step:6d} {report.seconds:5.1f}s {report.frames_per_second:7,.0f} fr/s | "
            f"total {m.total:.3f} pos {m.position:.3f} skel {m.skeleton:.3f} adv {m.adversarial:.3f} "
            f"tpose {m.tpose:.4f} root {m.root:.3f} footvel {m.foot_velocity:.3f} contact {m.contact:.3f} "
            f"rot {m.rotation:.4f} D {m.discriminator:.3f}{val}",
            highlight=False,
        )

    def message(self, text: str) -> None:
        if not self.quiet:  # file paths in messages: no wrapping inside them, no markup
            self.console.print(text, soft_wrap=True, highlight=False, markup=False)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()


def register(app: typer.Typer) -> None:
    @app.command(epilog=EPILOG, rich_help_panel="Training")
    def train(
        ctx: typer.Context,
        out: Annotated[Path, typer.Option("--out", metavar="DIR", help="Folder for checkpoints (last.pt, best.pt).")],
        data: Annotated[list[Path] | None, typer.Option("--data", metavar="DIR", help="Training mocap folder or file (repeatable). Default: ../shared/data/mocap/train when present.", show_default=False)] = None,
        val: Annotated[list[Path] | None, typer.Option("--val", metavar="DIR", help="Validation mocap (repeatable). Default: ../shared/data/mocap/val when present.", show_default=False)] = None,
        epochs: Annotated[int, typer.Option(help="Epochs (one epoch ~ one pass over the library's frames).")] = 200,
        steps_per_epoch: Annotated[int, typer.Option(help="Steps per epoch (0: from the library size).")] = 0,
        batch_size: Annotated[int, typer.Option(help="Clips per step (each 60-200 frames).")] = 16,
        lr: Annotated[float, typer.Option(help="Initial learning rate (cosine decay).")] = 1e-3,
        channels: Annotated[int, typer.Option(help="Network width (128: best accuracy per CPU-minute measured here).")] = 128,
        stages: Annotated[int, typer.Option(help="E_Q stages of parallel k=5,3,1 blocks.")] = 2,
        dilation: Annotated[int, typer.Option(help="E_Q stage i dilates its kernels by DILATION**i (1: the paper's blocks; 3 with 3 stages sees 53 frames).")] = 1,
        dilations: Annotated[str | None, typer.Option(metavar="LIST", help="Per-stage dilations, e.g. 1,1,3 (overrides --dilation and sets --stages).", show_default=False)] = None,
        dropout: Annotated[float, typer.Option(help="Dropout after every conv block.")] = 0.1,
        ema: Annotated[float, typer.Option(metavar="DECAY", help="Keep a moving average of the weights with this decay per step, e.g. 0.999, and save, validate and export it (0: off).")] = 0.0,
        cameras: Annotated[str, typer.Option(metavar="default|wide|mixed|high", help="Random training cameras: default (elevation -10..30°, on the optical axis), wide (pitch -20..60°, roll ±15°, the performer anywhere in the frame: high and tilted cameras), mixed (each window one of the two, half and half), or high (wide's pitch 20..60° only: a high-view network).")] = "default",
        upper_body_swap: Annotated[float, typer.Option(metavar="P", help="Share of training windows whose spine, head and arms come from another window of the same length (new pose combinations; legs, root and contacts stay). 0: off.")] = 0.0,
        jitter: Annotated[float, typer.Option(metavar="X", min=0.0, help="Shake the noisy windows' 2D from frame to frame as a real detector does, X times the measured level (model/detector_jitter.json); 0: the paper's noise only.")] = 0.0,
        smooth_keypoints: Annotated[int, typer.Option("--smooth-keypoints", metavar="N", min=0, help="Smooth every window's 2D over N frames as `motionet video` smooths its keypoints (7), validation's too; 0: as drawn.")] = 0,
        gravity_input: Annotated[bool, typer.Option("--gravity-input", help="The network also reads the camera's up (input features version 3): in training the true up turned by a random error of about the gravity estimate's size, at inference the gravity network's estimate. --init-from a version-2 network starts from exactly its function.")] = False,
        precision: Annotated[str, typer.Option(metavar="fp32|bf16", help="Arithmetic of the training forward passes: bf16 autocasts the convolutions (weights, optimiser and losses stay fp32); faster on CPUs with AMX or AVX512-BF16 (1.2x over an hour measured); may be slower without.")] = "fp32",
        init_from: Annotated[Path | None, typer.Option("--init-from", metavar="FILE", help="Start from this checkpoint or weights file (fine-tune; with more --stages, grow it) instead of from scratch.", show_default=False)] = None,
        seed: Annotated[int, typer.Option(help="Random seed (fixed seed = reproducible run).")] = 0,
        resume: Annotated[bool, typer.Option("--resume", help="Continue from OUT/last.pt.")] = False,
        checkpoint_every: Annotated[int, typer.Option(help="Save OUT/last.pt every N steps.")] = 50,
        val_every: Annotated[int, typer.Option(help="Validate every N epochs.")] = 5,
        fps: Annotated[float | None, typer.Option(help="Frame rate of AMC files when no manifest.csv gives it.", show_default=False)] = None,
        minutes: Annotated[float | None, typer.Option(help="Anneal the learning rate over this many minutes of training (summed over --resume) and stop there; --epochs becomes an upper bound. Ends the schedule on time on any machine.", show_default=False)] = None,
        max_minutes: Annotated[float | None, typer.Option(help="Stop cleanly after this many minutes, wherever the schedule has got to.", show_default=False)] = None,
        cache: Annotated[Path | None, typer.Option(metavar="DIR", help="Cache of parsed clips (default: OUT/cache).", show_default=False)] = None,
        export: Annotated[Path | None, typer.Option("--export", metavar="FILE", help="At the end, write fp16 inference weights from the best checkpoint.", show_default=False)] = None,
        snapshot_every: Annotated[int, typer.Option(metavar="N", help="Also keep the network every N steps in OUT/snapshots/ (0: never), for --export-average.")] = 0,
        export_average: Annotated[bool, typer.Option("--export-average", help="--export the mean of the run's snapshots (BatchNorm statistics re-estimated on training samples) instead of the best checkpoint.")] = False,
        joint_map: JointMapOpt = None,
        strict: StrictOpt = False,
        processes: Annotated[int, typer.Option(help="Training processes of one thread each, --batch-size clips each per step (DistributedDataParallel).", rich_help_panel="Run")] = 1,
        threads: ThreadsOpt = None,
        quiet: QuietOpt = False,
        debug: DebugOpt = False,
    ) -> None:
        """Train MotioNet on motion capture projected to 2D from random cameras."""
        quiet, debug = effective_flags(quiet, debug)
        check_threads(threads)
        if processes < 1:
            raise CliError(f"--processes must be at least 1, got {processes}")
        if snapshot_every < 0:
            raise CliError(f"--snapshot-every must be 0 or more, got {snapshot_every}")
        if export_average and (export is None or snapshot_every == 0):
            raise CliError("--export-average needs --export FILE and --snapshot-every N")
        data_dirs = list(data or []) or _default_dir("train")
        if not data_dirs:
            raise CliError("no training data: pass --data DIR (a folder of .bvh and/or .amc files)")
        val_dirs = list(val or []) if val is not None else _default_dir("val")
        if epochs < 1 or batch_size < 1 or channels < 8 or dilation < 1:
            raise CliError("--epochs, --batch-size and --dilation must be at least 1, --channels at least 8")
        if not 0.0 <= dropout < 1.0:
            raise CliError(f"--dropout must be in [0, 1), got {dropout:g}")
        if not 0.0 <= ema < 1.0:
            raise CliError(f"--ema must be in [0, 1), got {ema:g}")
        for name, value in (("--minutes", minutes), ("--max-minutes", max_minutes)):
            if value is not None and not value > 0:
                raise CliError(f"{name} must be more than 0, got {value:g}")
        if precision not in ("fp32", "bf16"):
            raise CliError(f"--precision must be fp32 or bf16, got {precision!r}")
        if cameras not in ("default", "wide", "mixed", "high"):
            raise CliError(f"--cameras must be default, wide, mixed or high, got {cameras!r}")
        if not 0.0 <= upper_body_swap <= 1.0:
            raise CliError(f"--upper-body-swap must be in [0, 1], got {upper_body_swap:g}")
        if smooth_keypoints > 1 and (smooth_keypoints % 2 == 0 or smooth_keypoints < 3):
            raise CliError(f"--smooth-keypoints must be 0 or an odd number of frames of at least 3, got {smooth_keypoints}")
        stage_dilations = _parse_dilations(dilations) if dilations is not None else None
        if stage_dilations is not None:
            stages = len(stage_dilations)
        if init_from is not None and not init_from.is_file():
            raise CliError("no such file", init_from)
        check_joint_map(joint_map)
        if processes > 1 and "WORLD_SIZE" not in os.environ:  # not yet under a launcher: become one
            return run_relaunched(relaunch_command(ctx, quiet, debug), processes)
        # torch only now: a launcher that just waits for its workers need not load it.
        import torch

        from model.train import Trainer, TrainConfig

        if threads:
            torch.set_num_threads(threads)
        cfg = TrainConfig(
            data=tuple(str(p) for p in data_dirs), val=tuple(str(p) for p in val_dirs), out=str(out),
            epochs=epochs, steps_per_epoch=steps_per_epoch, batch_size=batch_size, lr=lr,
            channels=channels, stages=stages, dilation_growth=dilation, dilations=stage_dilations, dropout=dropout, ema=ema,
            precision=precision, cameras=cameras, upper_body_swap=upper_body_swap,
            jitter=jitter, smooth_window=smooth_keypoints,
            features=3 if gravity_input else 2, init_from=str(init_from) if init_from is not None else None, seed=seed, checkpoint_every=checkpoint_every,
            snapshot_every=snapshot_every,
            val_every=val_every, fps=fps, max_minutes=max_minutes, minutes=minutes,
            cache_dir=str(cache if cache is not None else out / "cache"),
            joint_map=str(joint_map) if joint_map is not None else None, strict=strict,
        )
        # In a distributed run only rank 0 reports, saves and exports (the others train the same
        # model in lock step).
        rank = int(os.environ.get("RANK", "0"))
        quiet = quiet or rank > 0
        reporter = _RichTrainReporter(quiet)
        try:
            trainer = Trainer(cfg, reporter)
            result = trainer.fit(resume=resume)
        except KeyboardInterrupt:
            reporter.close()
            if rank == 0:
                print(f"motionet: interrupted; checkpoint saved to {out / 'last.pt'} (continue with --resume)", file=sys.stderr)
            raise
        reporter.close()
        if export is not None and rank == 0:
            from model import checkpoint as CK

            if export_average:
                from model.weight_average import averaged_network, run_snapshots

                snapshots = run_snapshots(out)
                if not snapshots:
                    raise CliError(f"no snapshots to average in {out / 'snapshots'} (the run was shorter than --snapshot-every)")
                obj = averaged_network(snapshots, trainer.sampler, batch_size=cfg.batch_size)
                CK.export_weights(obj, export, metadata={**obj["metadata"], "train_config": cfg.to_dict()})
            else:
                source = result.best_checkpoint or result.last_checkpoint
                obj = CK.load_dict(source, expected=(CK.FORMAT,))
                CK.export_weights(obj, export, metadata={"val_mpjpe_mm": obj.get("best_val_mpjpe_mm"), "step": obj["step"],
                                                         "train_config": obj["train_config"]})
        if not quiet:
            best = f"{result.best_val_mpjpe_mm:.1f} mm" if result.best_val_mpjpe_mm is not None else "n/a"
            typer.echo(f"trained {result.steps} steps in {result.seconds / 60:.1f} min; best validation MPJPE {best}; "
                       f"checkpoints in {out}" + (f"; weights {export}" if export else ""), err=True)
            for skip in result.skipped:
                typer.echo(f"  skipped {skip.path}: {skip.reason}", err=True)
