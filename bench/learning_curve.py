"""Learning curve (issue 20): the same MotioNet training recipe on a random share of the
training clips, to tell whether more data or a better model is the lever.

    python bench/learning_curve.py --fraction 0.25 --out runs/lc25 [--minutes 60] [--epochs 240]
                                   [--seed 0] [--resume]

The recipe is `motionet train`'s, with the options of the one-hour single-process run it is
compared with (`RECIPE`; the 100 % point is that command on all clips):

    motionet train --out runs/eq_motionet --epochs 5000 --minutes 60 --dropout 0 --lr 1e-3 \\
        --channels 128 --stages 2 --batch-size 16 --cache cache/mocap --val-every 25 \\
        --checkpoint-every 50 --ema 0.999 --threads 1

The share is drawn by clip with a seeded generator (`subset_library`), so a `--resume` trains
on the same clips. Epochs are the full library's (23 steps), so validation and checkpoints fall
at the same steps as the full run's. The cosine ends at `--minutes` of training or `--epochs`,
whichever comes first: pass the full run's epoch count (240 for its 5,520 steps) so that a share
trained on a quieter machine gets the same number of steps, not more. Score the checkpoints with `bench/position_lifter.py evaluate
--motionet runs/lc25/last.pt ...`, which uses `motionet evaluate`'s code.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

import numpy as np  # noqa: E402

from model.library import SHARED_MOCAP  # noqa: E402

RECIPE = dict(epochs=5000, dropout=0.0, lr=1e-3, channels=128, stages=2, batch_size=16,
              checkpoint_every=50, ema=0.999)
FULL_VAL_EVERY = 25  # epochs of the full library


def subset_library(library, fraction: float, seed: int):
    """A `MotionLibrary` with `round(fraction * clips)` of `library`'s clips, drawn at random."""
    from dataclasses import replace

    rng = np.random.default_rng(seed)
    n = max(1, int(round(fraction * len(library.clips))))
    keep = np.sort(rng.choice(len(library.clips), size=n, replace=False))
    return replace(library, clips=tuple(library.clips[i] for i in keep))


class _PrintReporter:
    def start(self, total_steps, first_step, info):
        print(f"training {info}", flush=True)

    def step(self, step, losses, frames_per_second):
        pass

    def epoch(self, report):
        val = f"  val MPJPE {report.val_mpjpe_mm:.1f} mm" if report.val_mpjpe_mm is not None else ""
        print(f"epoch {report.epoch:5d} step {report.step:6d} {report.seconds:5.1f}s "
              f"{report.frames_per_second:8,.0f} fr/s pos {report.mean_losses.position:.3f}{val}", flush=True)

    def message(self, text):
        print(text, flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fraction", type=float, required=True, help="share of the training clips, e.g. 0.25")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--data", type=Path, default=SHARED_MOCAP / "train")
    ap.add_argument("--val", type=Path, default=SHARED_MOCAP / "val")
    ap.add_argument("--cache", type=Path, default=common.REPO / "cache" / "mocap")
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--epochs", type=int, default=RECIPE["epochs"],
                    help="upper bound in epochs of 23 steps: give the full run's to match its steps when this "
                         "machine is faster now than then")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0, help="training seed; the clip draw uses it too")
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args(argv)
    if not 0.0 < args.fraction <= 1.0:
        ap.error("--fraction must be in (0, 1]")

    import torch

    from model.library import build_library
    from model.train import Trainer, TrainConfig, steps_per_epoch

    torch.set_num_threads(args.threads)
    full = build_library([args.data], cache_dir=args.cache)
    library = subset_library(full, args.fraction, args.seed)
    # Epochs of the full library's size (its steps per epoch, as `Trainer` computes them), so
    # every share validates and checkpoints at the same steps as the full run.
    full_steps = steps_per_epoch(full.num_frames, RECIPE["batch_size"])
    cfg = TrainConfig(data=(str(args.data),), val=(str(args.val),), out=str(args.out), minutes=args.minutes,
                      seed=args.seed, cache_dir=str(args.cache), val_every=FULL_VAL_EVERY,
                      steps_per_epoch=full_steps, **{**RECIPE, "epochs": args.epochs})
    trainer = Trainer(cfg, _PrintReporter(), library=library)
    print(f"learning curve: {len(library.clips)}/{len(full.clips)} clips ({args.fraction:.0%}), "
          f"{library.num_frames:,}/{full.num_frames:,} frames, {len(library.subjects())} subjects, "
          f"{len(library.skeleton_bank())} real skeletons; epochs of {full_steps} steps (the full library's)",
          flush=True)
    result = trainer.fit(resume=args.resume)
    print(f"done: {result.steps} steps, {result.seconds / 60:.1f} min, best validation MPJPE "
          f"{result.best_val_mpjpe_mm} mm -> {result.last_checkpoint}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
