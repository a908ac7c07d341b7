"""The 2D fit's weights against the network they start from, decided on training subjects only.

The fit's priors (`model.refine.RefineConfig`) were chosen on 2026-12-13 for a network that
scored 98.7 mm alone on those subjects; the shipped network is now much closer to the truth, so
how far the fit should be allowed to move it may have changed. This script scores fit settings
with `model.evaluate`'s own code (fixed seeded cameras, clean 2D and simulated detector noise)
on a few *training* subjects. The network has seen them, so its starting point is better there
than on unseen performers and stronger priors look better than they are: read a gain here as an
upper bound, and confirm it on a second pair of subjects before trusting it.

    python bench/fit_settings.py --data ../shared/data/mocap/train --cache cache/mocap \\
        --subjects 02,bk --max-clips 30 \\
        --variant shipped: --variant rot01:rotation_prior=0.01 --variant it200:iterations=200 \\
        --json bench/results/fit_settings.json

Each --variant is NAME:FIELD=VALUE,FIELD=VALUE (empty after the colon: the shipped settings).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402


def parse_variant(text: str):
    """'name:a=1,b=2' -> ('name', 'a=1,b=2', RefineConfig() with a=1, b=2)."""
    name, _, changes = text.partition(":")
    return name or changes, changes, common.refine_config(changes)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=common.REPO.parent / "shared" / "data" / "mocap" / "train")
    ap.add_argument("--cache", type=Path, default=common.REPO / "cache" / "mocap")
    ap.add_argument("--weights", type=Path, default=common.default_weights())
    ap.add_argument("--subjects", default="02,bk", help="comma-separated training subjects")
    ap.add_argument("--max-clips", type=int, default=30)
    ap.add_argument("--variant", action="append", default=[], help="NAME:FIELD=VALUE,... (repeatable)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(args.threads)
    from model.evaluate import evaluate
    from model.inference import load_predictor
    from model.library import MotionLibrary, build_library

    if not args.data.is_dir():
        print(f"no training data at {args.data} (pass --data)", file=sys.stderr)
        return 2
    variants = [parse_variant(v) for v in (args.variant or ["shipped:"])]
    library = build_library([args.data], cache_dir=args.cache)
    keep = set(args.subjects.split(","))
    library = MotionLibrary(tuple(c for c in library.clips if c.subject in keep)[:args.max_clips])
    if not library.clips:
        print(f"no clips of subjects {args.subjects} in {args.data}", file=sys.stderr)
        return 2
    predictor = load_predictor(args.weights, refine=False)
    runs = [{"variant": "network alone", "changes": None, **evaluate(library, predictor).to_dict()}]
    for name, changes, config in variants:
        t0 = time.perf_counter()
        predictor.refine = config
        report = evaluate(library, predictor).to_dict()
        runs.append({"variant": name, "changes": changes, "seconds": time.perf_counter() - t0, **report})
        print(f"{name}: {report['clean']['mpjpe_mm']:.2f} / {report['noisy']['mpjpe_mm']:.2f} mm, "
              f"P-MPJPE {report['clean']['pmpjpe_mm']:.2f} / {report['noisy']['pmpjpe_mm']:.2f}", file=sys.stderr)
    rows = [[r["variant"], r["changes"] or "-",
             f"{r['clean']['mpjpe_mm']:.1f} / {r['noisy']['mpjpe_mm']:.1f}",
             f"{r['clean']['pmpjpe_mm']:.1f} / {r['noisy']['pmpjpe_mm']:.1f}"] for r in runs]
    title = (f"The 2D fit's settings, training subjects {args.subjects} ({len(library.clips)} clips, "
             f"{library.num_frames:,} frames), {args.weights.name}, clean / noisy 2D")
    table = common.print_table(["variant", "changed from RefineConfig()", "MPJPE (mm)", "P-MPJPE (mm)"], rows,
                               title=title)
    common.write_json(args.json, {
        "bench": "fit_settings", "command": common.command_line(), "machine": common.machine_info(),
        "data": str(args.data), "subjects": args.subjects, "clips": len(library.clips),
        "frames": library.num_frames, "weights": str(args.weights), "runs": runs, "tables": [table],
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
