"""What `--detect-fps` costs in accuracy and gains in time: BlazePose on every frame against
BlazePose on every k-th frame with the rest interpolated (`detectors.stride`).

    python bench/bench_detect_stride.py [--video ../shared/data/video/sports2d_demo.mp4]
                                        [--strides 2 3] [--threads 2] [--json FILE]

For each stride the detector runs over the whole video from a fresh start, through
`detectors.stride.detect_strided` as `motionet video --detect-fps` does (tracking limits
scaled to the stride). Against the every-frame run it reports, over the frames and joints
both runs found:
- 2D deviation in pixels and in % of the person's height (median and p90), on the
  interpolated frames only (what the stride changes most) and on all frames;
- 3D deviation: root-relative joint positions from the shipped network, mm (median, p90),
  after both motions are scaled to the same 1.75 m performer, with the default 2D fit and
  from the network alone (`--no-refine`);
- detection time (one run each; compare as ratios, the machine is shared).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402


def detect(video: Path, stride: int):
    from detectors import stride as ST
    from detectors.blazepose import BlazePoseDetector
    from detectors.video import iter_frames
    from motionet_cli import plan as PL

    info = PL.check_video(video)
    t0 = time.perf_counter()
    kp = ST.detect_strided(BlazePoseDetector(), iter_frames(video), info, stride)  # as run_video does
    return kp, time.perf_counter() - t0


def joints_3d(kp, predictor) -> np.ndarray:
    """Root-relative joint positions `(T, 17, 3)` metres of the network's camera-frame motion."""
    from model import kinematics as K

    motion = predictor.predict(kp, height_m=1.75)
    return K.np_forward_kinematics(motion.bones, motion.rotations)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--video", type=Path, default=common.DEFAULT_VIDEO)
    ap.add_argument("--strides", type=int, nargs="*", default=[2, 3])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if not args.video.is_file():
        print(f"no video at {args.video} (pass --video)", file=sys.stderr)
        return 2
    from motionet_cli import pipeline as P

    machine = common.machine_info()
    P.set_threads(args.threads)
    weights = args.weights or common.default_weights()
    predictors = {"fit": P.load_predictor(weights), "network": P.load_predictor(weights, refine=False)}
    full, full_s = detect(args.video, 1)
    full_3d = {name: joints_3d(full, p) for name, p in predictors.items()}
    T = full.num_frames
    height_px = np.median(np.ptp(np.where(full.confidence[..., None] > 0, full.xy, np.nan)[..., 1], axis=1)
                          [np.any(full.confidence > 0, axis=1)])
    rows, results = [["1 (every frame)", T, full_s, T / full_s, 1.0, "", "", "", "", "", ""]], []
    for k in args.strides:
        kp, seconds = detect(args.video, k)
        both = (kp.confidence > 0) & (full.confidence > 0)  # (T, 17)
        px = np.linalg.norm(kp.xy - full.xy, axis=-1)
        between = both & (np.arange(T) % k != 0)[:, None]
        frames_both = np.all(both, axis=1)  # frames where every joint is in both runs
        mm = {name: np.linalg.norm(joints_3d(kp, p) - full_3d[name], axis=-1)[frames_both] * 1000.0
              for name, p in predictors.items()}
        r = {"stride": k, "frames": T, "detect_s": seconds, "speedup": full_s / seconds,
             "px_between_median": float(np.median(px[between])), "px_between_p90": float(np.percentile(px[between], 90)),
             "px_all_median": float(np.median(px[both])), "px_all_p90": float(np.percentile(px[both], 90)),
             "height_px": float(height_px), "mm_3d_median": float(np.median(mm["fit"])), "mm_3d_p90": float(np.percentile(mm["fit"], 90)),
             "mm_3d_network_median": float(np.median(mm["network"])),
             "mm_3d_network_p90": float(np.percentile(mm["network"], 90)),
             "frames_compared_3d": int(frames_both.sum())}
        results.append(r)
        rows.append([f"{k}", T, seconds, T / seconds, r["speedup"],
                     f"{r['px_between_median']:.1f} / {r['px_between_p90']:.1f}",
                     f"{100 * r['px_between_median'] / height_px:.1f} / {100 * r['px_between_p90'] / height_px:.1f}",
                     f"{r['px_all_median']:.1f} / {r['px_all_p90']:.1f}",
                     f"{r['mm_3d_median']:.0f} / {r['mm_3d_p90']:.0f}",
                     f"{r['mm_3d_network_median']:.0f} / {r['mm_3d_network_p90']:.0f}", r["frames_compared_3d"]])
    table = common.print_table(
        ["stride", "frames", "detect s", "frames/s", "speed-up", "2D px between (med / p90)",
         "2D % height between", "2D px all frames", "3D mm with fit (med / p90)",
         "3D mm network only", "3D frames"],
        rows, title=f"{args.video.name}: detection on every k-th frame vs every frame ({args.threads} threads)")
    common.write_json(args.json, {"bench": "detect_stride", "command": common.command_line(), "machine": machine,
                                  "video": str(args.video), "threads": args.threads, "every_frame_s": full_s,
                                  "person_height_px": float(height_px), "strides": results, "tables": [table]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
