"""The 2D fit on short clips, decided on training subjects only: how strongly should a clip of a
few dozen frames be allowed to move the skeleton's bone proportions?

On the validation subjects the fit made 2 of 57 clips worse, both very short (36 and 47
frames). The fit's reprojection term is a mean over frames, so a short clip pulls the
proportions as hard as a long one. `RefineConfig.short_clip_frames = N` grows the bone prior as
N / T below N frames. This script cuts the clips of the training subjects the fit's weights were
chosen on (CMU 02, HDM05 bk: the network has seen them, so the numbers are optimistic, but no
validation subject is touched) into segments of 36-120 frames and scores each setting of N
against no fit, with `model.evaluate`'s own code.

    python bench/short_clip_fit.py --data ../shared/data/mocap/train --cache cache/mocap \\
        [--subjects 02 bk] [--lengths 36 48 72 120] [--per-length 40] [--frames 0 90 180 360] \\
        --json bench/results/short_clip_fit.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from common import _cpu_model as cpu_name  # noqa: E402  (also puts the repository on sys.path)
from model.evaluate import evaluate  # noqa: E402
from model.inference import load_predictor  # noqa: E402
from model.library import LibraryClip, MotionLibrary, build_library  # noqa: E402
from model.refine import RefineConfig  # noqa: E402


def segments(library: MotionLibrary, subjects: list[str], length: int, count: int, seed: int) -> MotionLibrary:
    """Up to `count` non-overlapping `length`-frame pieces of the subjects' clips, a seeded pick."""
    pieces = []
    for clip in library.clips:
        if clip.subject not in subjects:
            continue
        for k, start in enumerate(range(0, clip.num_frames - length + 1, length)):
            window = slice(start, start + length)
            pieces.append(dataclasses.replace(clip, name=f"{clip.name}@{start}", rotations=clip.rotations[window],
                                              root_positions=clip.root_positions[window],
                                              contacts=clip.contacts[window]))
    rng = np.random.default_rng(seed)
    chosen = sorted(rng.choice(len(pieces), size=min(count, len(pieces)), replace=False))
    return MotionLibrary(clips=tuple(pieces[i] for i in chosen))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="../shared/data/mocap/train")
    ap.add_argument("--cache", default="cache/mocap")
    ap.add_argument("--weights", default=None)
    ap.add_argument("--subjects", nargs="+", default=["02", "bk"])
    ap.add_argument("--lengths", nargs="+", type=int, default=[36, 48, 72, 120])
    ap.add_argument("--per-length", type=int, default=40)
    ap.add_argument("--frames", nargs="+", type=int, default=[0, 90, 180, 360],
                    help="settings of RefineConfig.short_clip_frames to compare (0: the fit as shipped)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    lib = build_library([Path(a.data)], cache_dir=Path(a.cache) if a.cache else None)
    missing = sorted(set(a.subjects) - set(lib.subjects()))
    if missing:
        raise SystemExit(f"no clips of subjects {missing} in {a.data}")
    predictor = load_predictor(Path(a.weights) if a.weights else None)
    results = {"cpu": cpu_name(), "subjects": a.subjects, "weights": predictor.source, "lengths": {}}
    print("| frames | clips | fit | MPJPE clean / noisy | P-MPJPE clean / noisy | clips worse than no fit (P-MPJPE, clean / noisy) |")
    print("|---|---|---|---|---|---|")
    for length in a.lengths:
        part = segments(lib, a.subjects, length, a.per_length, a.seed)
        rows = {}
        settings = [("none", None)] + [(f"short_clip_frames={n}", dataclasses.replace(RefineConfig(), short_clip_frames=n))
                                       for n in a.frames]
        for name, config in settings:
            predictor.refine = config
            t0 = time.perf_counter()
            report = evaluate(part, predictor)
            rows[name] = {
                "mpjpe_clean": report.clean.mpjpe_mm, "mpjpe_noisy": report.noisy.mpjpe_mm,
                "pmpjpe_clean": report.clean.pmpjpe_mm, "pmpjpe_noisy": report.noisy.pmpjpe_mm,
                "per_clip": [(c.pmpjpe_clean_mm, c.pmpjpe_noisy_mm) for c in report.per_clip],
                "seconds": round(time.perf_counter() - t0, 1),
            }
        base = np.array(rows["none"]["per_clip"])
        for name, r in rows.items():
            per = np.array(r["per_clip"])
            worse = (per > base + 1e-9).sum(axis=0) if name != "none" else (0, 0)
            r["worse_clean"], r["worse_noisy"] = int(worse[0]), int(worse[1])
            print(f"| {length} | {len(part.clips)} | {name} | {r['mpjpe_clean']:.1f} / {r['mpjpe_noisy']:.1f} | "
                  f"{r['pmpjpe_clean']:.1f} / {r['pmpjpe_noisy']:.1f} | "
                  f"{'' if name == 'none' else f'{worse[0]} / {worse[1]}'} |", flush=True)
        results["lengths"][str(length)] = {"clips": len(part.clips), "rows": rows}
        if a.json:  # after every length, so a stopped run keeps what it measured
            Path(a.json).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
