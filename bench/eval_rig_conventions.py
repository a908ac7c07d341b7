"""Real mocap converted to every rig convention of model/synthetic_rigs.py, scored by `evaluate`.

    python bench/eval_rig_conventions.py [--clips val/cmu_bvh_fbxconv/09/09_11.bvh ...]
                                         [--seconds 4] [--weights FILE] [--no-refine]
                                         [--json bench/results/rig_conventions.json]

Each source clip (paths under ../shared/data/mocap) is read, mapped to the 17 joints, cut to its
first --seconds, and rewritten in all 13 conventions (motion_from_positions: the clip's own bones
and rotations, so only the rig changes). The original and the 13 files each go through
`model.library.build_library` and `model.evaluate.evaluate` as `motionet evaluate FILE` does
(the same seeded camera and noise for every file, clean 2D and simulated detector noise). A convention that maps correctly
scores like the original; a swapped side or a wrong joint scores far worse (issue 19: no clip
worse than 120 mm P-MPJPE). Writes a table, and JSON with --json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DEFAULT_CLIPS = ("val/cmu_bvh_fbxconv/09/09_11.bvh", "val/hdm05_amc/tr/HDM_tr_walking_001_120.amc")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mocap", type=Path, default=REPO.parent / "shared" / "data" / "mocap")
    parser.add_argument("--clips", nargs="+", default=list(DEFAULT_CLIPS))
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--weights", type=Path, default=None)
    parser.add_argument("--no-refine", action="store_true")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    import numpy as np
    import torch

    from model.evaluate import evaluate
    from model.inference import load_predictor
    from model.library import build_library
    from model.mocap import map_rig, read_mocap
    from model.synthetic_rigs import CONVENTIONS, motion_from_positions, write_rig

    torch.set_num_threads(args.threads)
    folder = Path(tempfile.mkdtemp(prefix="rig_conventions."))
    rows = []
    for rel in args.clips:
        path = args.mocap / rel
        if not path.exists():  # the HDM05 clip names vary: the first walking clip of the folder
            path = sorted(path.parent.glob("*.amc"))[0]
        clip = read_mocap(path)
        frames = int(args.seconds * clip.fps)
        positions = map_rig(clip).positions[:frames]
        motion = motion_from_positions(positions, clip.fps)
        stem = path.stem
        original = folder / f"{stem}__original.bvh"
        original.write_text(write_rig(CONVENTIONS["motionbuilder_inches"], motion, fps=clip.fps, unit=0.01,
                                      newline="\n"))
        for name, conv in CONVENTIONS.items():
            (folder / f"{stem}__{name}.bvh").write_text(write_rig(conv, motion, fps=clip.fps))
        rows.append(stem)
    predictor = load_predictor(args.weights, refine=not args.no_refine)
    # One library per file: every file then gets the same seeded camera and noise (in one library
    # each clip draws its own camera, which would hide the rig behind the camera's luck).
    scores = {}
    for path in sorted(folder.glob("*.bvh")):
        report = evaluate(build_library([path]), predictor)
        (scores[path.stem],) = report.per_clip
    print(f"{len(scores)} files, weights {report.weights}, {'with' if report.refined else 'without'} the 2D fit")
    print(f"{'clip':60s} {'P-MPJPE clean':>14s} {'noisy':>8s}")
    for name in sorted(scores):
        c = scores[name]
        print(f"{name:60s} {c.pmpjpe_clean_mm:14.1f} {c.pmpjpe_noisy_mm:8.1f}")
    worst = max(max(c.pmpjpe_clean_mm, c.pmpjpe_noisy_mm) for c in scores.values())
    spread = {}
    for stem in rows:
        base = scores[f"{stem}__original"]
        spread[stem] = float(max(abs(c.pmpjpe_noisy_mm - base.pmpjpe_noisy_mm)
                                 for n, c in scores.items() if n.startswith(stem)))
    print(f"worst clip {worst:.1f} mm; largest difference from the original (noisy) per source: "
          + ", ".join(f"{k} {v:.1f} mm" for k, v in spread.items()))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        per_file = {n: {"clean_mm": c.pmpjpe_clean_mm, "noisy_mm": c.pmpjpe_noisy_mm, "frames": c.frames}
                    for n, c in scores.items()}
        args.json.write_text(json.dumps({"weights": report.weights, "refined": report.refined, "per_file": per_file,
                                         "worst_mm": worst, "spread_mm": spread}, indent=1))
    return 0 if worst <= 120.0 and np.isfinite(worst) else 1


if __name__ == "__main__":
    sys.exit(main())
