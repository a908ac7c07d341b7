"""Training throughput of the default configuration on the shared training split.

    python bench/bench_training.py [--steps 12] [--warmup 2] [--threads 2] [--batch-size 16]
                                   [--channels 128] [--stages 2] [--dropout 0.1]
                                   [--cache cache/mocap] [--json bench/results/training.json]

Builds the training library exactly as `motionet train` does (`model.library.build_library` on
../shared/data/mocap/train with the parsed-clip cache), makes a `model.train.Trainer` with the
TrainConfig defaults unless options say otherwise (channels 128, stages 2, batch 16, dropout
0.1; no validation set), computes the feature statistics, then times `Trainer.train_step` one step at a time: sampling with simulated
detector noise, E_S + E_Q forward and backward with every loss, the generator and
discriminator updates. Frames/s = batch x clip frames of that step / its seconds (medians over
steps); an epoch = the Trainer's steps_per_epoch (one pass over the library's frames).
If weights/README.md records how long training took to the shipped validation MPJPE, that
line is quoted, and the default run's log (runs/default/train.log) is summarised when present.
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402


def shipped_training_time() -> list[str]:
    """What weights/README.md says about the shipped training run: the line giving its wall
    time and the MPJPE row of its validation table."""
    readme = common.REPO / "weights" / "README.md"
    if not readme.is_file():
        return []
    lines = [line.strip() for line in readme.read_text(encoding="utf-8").splitlines()]
    wall = [line for line in lines if re.search(r"wall time", line, re.IGNORECASE)][:2]
    mpjpe = [line for line in lines if line.startswith("| MPJPE")][:1]
    return wall + mpjpe


def log_summary(log: Path) -> dict | None:
    """Epoch lines of a `motionet train` log: seconds and frames/s per epoch, best val MPJPE."""
    if not log.is_file():
        return None
    text = log.read_text(encoding="utf-8", errors="replace")
    epochs = [(int(e), float(s), float(f.replace(",", ""))) for e, s, f in
              re.findall(r"epoch\s+(\d+)\s+step\s+\d+\s+([\d.]+)s\s+([\d,]+) fr/s", text)]
    vals = [float(v) for v in re.findall(r"val MPJPE ([\d.]+) mm", text)]
    if not epochs:
        return None
    return {"epochs": len(epochs), "median_epoch_s": statistics.median(s for _, s, _ in epochs),
            "median_fps": statistics.median(f for _, _, f in epochs),
            "total_epoch_s": sum(s for _, s, _ in epochs), "best_val_mpjpe_mm": min(vals) if vals else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=common.REPO.parent / "shared" / "data" / "mocap" / "train")
    ap.add_argument("--cache", type=Path, default=common.REPO / "cache" / "mocap")
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    from model.train import TrainConfig

    ap.add_argument("--batch-size", type=int, default=TrainConfig.batch_size)
    ap.add_argument("--channels", type=int, default=TrainConfig.channels)
    ap.add_argument("--stages", type=int, default=TrainConfig.stages)
    ap.add_argument("--dropout", type=float, default=TrainConfig.dropout)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(args.threads)
    from model.library import build_library
    from model.train import Trainer, compute_feature_stats

    if not args.data.is_dir():
        print(f"no training data at {args.data} (pass --data)", file=sys.stderr)
        return 2
    machine = common.machine_info()
    t0 = time.perf_counter()
    library = build_library([args.data], cache_dir=args.cache)
    library_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as out:
        cfg = TrainConfig(data=(str(args.data),), out=out, batch_size=args.batch_size, channels=args.channels,
                          stages=args.stages, dropout=args.dropout, seed=0)
        trainer = Trainer(cfg, library=library)
        compute_feature_stats(trainer.net, trainer.sampler)
        trainer.net.train()
        for _ in range(args.warmup):
            trainer.train_step()
        seconds, frames = [], []
        for _ in range(args.steps):
            t = time.perf_counter()
            trainer.train_step()
            seconds.append(time.perf_counter() - t)
            frames.append(args.batch_size * trainer.sampler_last_frames())
    fps = [f / s for f, s in zip(frames, seconds)]
    step_s = statistics.median(seconds)
    epoch_s = trainer.steps_per_epoch * step_s
    rows = [
        ["library build (from cache)", f"{library_s:.1f} s", f"{len(library.clips)} clips, {library.num_frames:,} frames"],
        ["step (median)", f"{step_s:.2f} s", f"{statistics.median(frames):,.0f} frames/step"],
        ["training frames/s (median over steps)", f"{statistics.median(fps):,.0f}",
         f"min {min(fps):,.0f}, max {max(fps):,.0f}"],
        ["epoch wall time", f"{epoch_s:.1f} s", f"{trainer.steps_per_epoch} steps/epoch"],
    ]
    title = (f"Training, {args.channels} ch x {args.stages} stages, batch {args.batch_size}, dropout {args.dropout:g}, "
             f"{args.threads} threads, {args.steps} steps")
    table = common.print_table(["what", "value", "detail"], rows, title=title)
    quoted = shipped_training_time()
    if quoted:
        print("weights/README.md says:\n  " + "\n  ".join(quoted) + "\n")
    log = log_summary(common.REPO / "runs" / "default" / "train.log")
    if log:
        print(f"runs/default/train.log: {log['epochs']} epochs, median {log['median_epoch_s']:.1f} s/epoch, "
              f"median {log['median_fps']:,.0f} fr/s, {log['total_epoch_s'] / 60:.1f} min in epochs, "
              f"best val MPJPE {log['best_val_mpjpe_mm']} mm\n")
    common.write_json(args.json, {
        "bench": "training", "command": common.command_line(), "machine": machine,
        "config": {"channels": args.channels, "stages": args.stages, "batch_size": args.batch_size,
                   "threads": args.threads, "dropout": args.dropout},
        "library_s": library_s, "clips": len(library.clips), "library_frames": library.num_frames,
        "steps_per_epoch": trainer.steps_per_epoch, "step_s": seconds, "frames_per_step": frames,
        "median_fps": statistics.median(fps), "epoch_s": epoch_s,
        "weights_readme": quoted, "train_log": log, "tables": [table],
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
