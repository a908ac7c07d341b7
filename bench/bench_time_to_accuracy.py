"""Validation accuracy against training time: how long training takes to reach the shipped weights.

    python bench/bench_time_to_accuracy.py CHECKPOINT... [--reference weights/motionet_default.pt]
                                           [--val ../shared/data/mocap/val] [--cache cache/mocap]
                                           [--subjects 02,bk --max-clips 30]
                                           [--threads 2] [--json bench/results/time_to_accuracy.json]

Each CHECKPOINT is a `motionet train` checkpoint (copies of `last.pt` taken while a run went on,
or its final `last.pt`/`best.pt`). Its training time is the sum of the epoch wall times in its own
history (start-up, feature statistics and the fast validations are not counted). Every file, and
the reference, is scored with `model.evaluate.evaluate` exactly as `motionet evaluate` does
(fixed seeded cameras, clean 2D and simulated detector noise), network alone and with the 2D fit.
The table says which checkpoint first reaches the reference's MPJPE with the fit on clean 2D.

To choose between training recipes without looking at the validation subjects, point --val at
the training data and keep a few of its subjects (--subjects, --max-clips): the scores are then
on motion the networks were trained on, which is fine for ranking them and says nothing about
how well they generalise.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402


def training_minutes(path: Path) -> tuple[int, float]:
    """(step, minutes of epoch wall time) of a training checkpoint, from its history."""
    from model import checkpoint as CK

    obj = CK.load_dict(path, expected=(CK.FORMAT,))
    seconds = sum(float(h.get("seconds", 0.0)) for h in obj.get("history", []))
    return int(obj["step"]), seconds / 60.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoints", type=Path, nargs="+")
    ap.add_argument("--reference", type=Path, default=common.default_weights())
    ap.add_argument("--val", type=Path, default=common.REPO.parent / "shared" / "data" / "mocap" / "val")
    ap.add_argument("--cache", type=Path, default=common.REPO / "cache" / "mocap")
    ap.add_argument("--subjects", default=None, help="comma-separated subjects to keep (default: all)")
    ap.add_argument("--max-clips", type=int, default=None, help="keep the first N clips (after --subjects)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(args.threads)
    from model.evaluate import evaluate
    from model.inference import load_predictor
    from model.library import MotionLibrary, build_library

    if not args.val.is_dir():
        print(f"no validation data at {args.val} (pass --val)", file=sys.stderr)
        return 2
    missing = [p for p in [*args.checkpoints, args.reference] if p is None or not Path(p).is_file()]
    if missing:
        print(f"not a file: {missing[0]}", file=sys.stderr)
        return 2
    machine = common.machine_info()
    library = build_library([args.val], cache_dir=args.cache)
    if args.subjects:
        keep = set(args.subjects.split(","))
        library = MotionLibrary(tuple(c for c in library.clips if c.subject in keep))
    if args.max_clips:
        library = MotionLibrary(library.clips[:args.max_clips])
    if not library.clips:
        print(f"no clips left in {args.val} after --subjects/--max-clips", file=sys.stderr)
        return 2
    progress = {path: training_minutes(path) for path in args.checkpoints}  # (step, minutes), each file read once
    runs = []
    for path in [*sorted(args.checkpoints, key=lambda p: progress[p][1]), args.reference]:
        is_reference = path == args.reference
        step, minutes = (None, None) if is_reference else progress[path]
        scores = {}
        t0 = time.perf_counter()
        for refine in (False, True):
            report = evaluate(library, load_predictor(path, refine=refine))
            scores["fit" if refine else "network"] = report.to_dict()
        runs.append({"file": str(path), "reference": is_reference, "step": step, "minutes": minutes,
                     "evaluate_s": time.perf_counter() - t0, **scores})
        print(f"{path}: {scores['fit']['clean']['mpjpe_mm']:.1f} mm with the fit", file=sys.stderr)

    target = runs[-1]["fit"]["clean"]["mpjpe_mm"]
    reached = next((r for r in runs[:-1] if r["fit"]["clean"]["mpjpe_mm"] <= target), None)
    rows = []
    for r in runs:
        when = "reference" if r["reference"] else f"{r['minutes']:.1f} min, step {r['step']:,}"
        rows.append([Path(r["file"]).name, when,
                     f"{r['network']['clean']['mpjpe_mm']:.1f} / {r['network']['noisy']['mpjpe_mm']:.1f}",
                     f"{r['fit']['clean']['mpjpe_mm']:.1f} / {r['fit']['noisy']['mpjpe_mm']:.1f}",
                     f"{r['fit']['clean']['pmpjpe_mm']:.1f}", f"{r['fit']['clean']['contact_accuracy']:.3f}"])
    title = (f"MPJPE (mm, clean / noisy) on {args.val} against training time, {len(library.clips)} clips, "
             f"{library.num_frames:,} frames" + (f", subjects {args.subjects}" if args.subjects else ""))
    table = common.print_table(["file", "training", "network alone", "with the 2D fit", "P-MPJPE (fit, clean)",
                                "contact (fit, clean)"], rows, title=title)
    verdict = (f"first reaches the reference's {target:.1f} mm (fit, clean) at {reached['minutes']:.1f} min: {reached['file']}"
               if reached else f"no checkpoint reaches the reference's {target:.1f} mm (fit, clean)")
    print(verdict + "\n")
    common.write_json(args.json, {
        "bench": "time_to_accuracy", "command": common.command_line(), "machine": machine,
        "data": str(args.val), "subjects": args.subjects, "max_clips": args.max_clips,
        "clips": len(library.clips), "frames": library.num_frames, "runs": runs,
        "target_mpjpe_mm": target, "reached": reached["file"] if reached else None,
        "reached_minutes": reached["minutes"] if reached else None, "tables": [table], "verdict": verdict,
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
