"""One mocap clip seen by many random cameras, with and without the depth mirror
(`model/depth_mirror.py`): how often the mirror is turned, and what it does to the issue's torso
lean where it is (bench/RESULTS.md 33, "Thirty cameras of the one clip").

    python bench/depth_mirror_views.py ../shared/data/mocap/train/hdm05_amc/bk/HDM_bk_lieDownFloor_010_120.amc \
        --seeds 0-29 [--noisy] --json bench/results/depth_mirror_views.json

Each seed draws one camera of the widened range (`camera.WIDE_CAMERAS`) for the clip; both
predictors see the same 2D. Printed per seed: the camera's pitch, the runs turned (frames at
30 fps), the clip's issue lean with the mirror and without, and, in brackets, the median over its
last 100 frames.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import common  # noqa: F401  (puts the repository on sys.path)
from common import machine_info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("clip", type=Path, help="a mocap file the library reads (AMC, BVH)")
    ap.add_argument("--seeds", default="0-29", metavar="A-B", help="camera seeds, inclusive")
    ap.add_argument("--noisy", action="store_true", help="simulated detector noise instead of clean 2D")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()

    from model import camera as C
    from model.inference import load_predictor
    from model.library import MotionLibrary, build_library
    from model.sampler import Sampler, SamplerConfig
    from model.world_eval import clip_world_metrics

    clip = build_library([a.clip]).clips[0]
    cfg = SamplerConfig(own_skeleton_probability=1.0, bone_scale=(1.0, 1.0), mirror_probability=0.0,
                        camera=C.WIDE_CAMERAS)
    with_mirror, without = load_predictor(), load_predictor()
    without.depth_mirror = None
    lo, hi = (int(x) for x in a.seeds.split("-"))
    rows = []
    for seed in range(lo, hi + 1):
        leans = []
        for predictor in (with_mirror, without):
            batch = Sampler(MotionLibrary(clips=(clip,)), cfg, seed=seed).sample_clip(clip, clean=not a.noisy)
            r = clip_world_metrics(batch, predictor)
            leans.append((float(r["lean_from_vertical"].mean()), float(np.median(r["lean_from_vertical"][-100:]))))
        row = {"seed": seed, "camera_pitch_deg": round(r["camera_pitch"], 2), "runs": with_mirror.last_depth_mirror,
               "lean_with_deg": round(leans[0][0], 3), "lean_without_deg": round(leans[1][0], 3),
               "last100_with_deg": round(leans[0][1], 3), "last100_without_deg": round(leans[1][1], 3)}
        rows.append(row)
        print(f"seed {seed:3d} pitch {row['camera_pitch_deg']:6.1f} runs {row['runs']}: lean {row['lean_with_deg']:5.1f} "
              f"({row['last100_with_deg']:5.1f}) with, {row['lean_without_deg']:5.1f} ({row['last100_without_deg']:5.1f}) "
              "without", flush=True)
    turned = [r for r in rows if r["runs"]]
    print(f"turned on {len(turned)} of {len(rows)} cameras; mean lean {np.mean([r['lean_with_deg'] for r in rows]):.3f} "
          f"with, {np.mean([r['lean_without_deg'] for r in rows]):.3f} without")
    if a.json:
        a.json.write_text(json.dumps({"machine": machine_info(), "clip": str(a.clip), "clean": not a.noisy,
                                      "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
