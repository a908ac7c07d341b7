"""BlazePose as `motionet video` runs it, against the ways it ran before, on the same frames.

    python bench/bench_detector.py [--video ../shared/data/video/sports2d_demo.mp4]
                                   [--frames 90] [--bounce 1] [--runs 2]
                                   [--json bench/results/detector.json]

The first --frames frames are decoded into memory first, so only detection and tracking are
timed (`detectors.blazepose.follow_person`, as the detector calls it). `--bounce K` plays them
forwards and backwards K times (motion stays continuous): `--frames 39 --bounce 4` gives 156
frames of the Sports2D clip before the second person walks in, i.e. one person in a wide
frame; `--crop-x 300 1294` keeps only the columns 300-1293 (a square around that person: one
tile, as for portrait or 4:3 video). Modes of `TasksPoseSource`, each from a fresh start (fresh landmarkers):
- `2 people/tile` (before 2026-12-13 20:00): one landmarker per tile tracking up to 2 people,
  every tile on every frame;
- `1 person/tile`: the same with one person per tile;
- `default`: one person per tile, PHASES landmarkers per tile on alternate frames, tiles run
  as `detectors.tile_schedule` says (tracking while they are the best view of someone, else
  searched on every SEARCH_EVERY-th frame, or on every frame where someone was lost).
`--shift-x N` moves every frame N px to the right (black on the left): `--shift-x 241` puts the
Sports2D man in the middle of the frame, across the two tiles, as in most filmed videos.
Reported per mode: wall ms per frame (median over --runs), CPU use (process CPU seconds / wall),
frames in which the followed person was found, the 2D distance of their keypoints from the
`1 person/tile` run (median and p90 px over joints both found), and jitter: the median and p95
length of the keypoints' frame-to-frame acceleration (px/frame^2; detector noise shows here).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

MODES = {  # TasksPoseSource keyword arguments
    "2 people/tile": {"max_people": 2, "phases": 1, "search_every": 1, "copy_search_every": 1},
    "1 person/tile": {"max_people": 1, "phases": 1, "search_every": 1, "copy_search_every": 1},
    "default": {},
}
REFERENCE = "1 person/tile"


def jitter(points: np.ndarray) -> tuple[float, float]:
    """Median and p95 acceleration length (px/frame^2) of `(T, 17, 3)` keypoints, over joints
    found in three consecutive frames."""
    found = points[..., 2] > 0
    acc = points[2:, :, :2] - 2 * points[1:-1, :, :2] + points[:-2, :, :2]
    norm = np.linalg.norm(acc, axis=-1)[found[2:] & found[1:-1] & found[:-2]]
    return float(np.median(norm)), float(np.percentile(norm, 95))


def run_mode(options: dict, frames: list[np.ndarray], info) -> tuple[float, float, np.ndarray, int]:
    """Wall seconds, CPU use, the followed person's `(T, 17, 3)` keypoints, frames found."""
    from detectors.blazepose import TasksPoseSource, follow_person

    source = TasksPoseSource(**options)
    try:
        cpu0, wall0 = os.times(), time.perf_counter()
        points, _, choice = follow_person(frames, info, source)
        wall = time.perf_counter() - wall0
        cpu1 = os.times()
    finally:
        source.close()
    return wall, ((cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)) / wall, points, choice.frames_found


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--video", type=Path, default=common.DEFAULT_VIDEO)
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--bounce", type=int, default=1, help="play the frames forwards and backwards K times")
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--crop-x", type=int, nargs=2, metavar=("X0", "X1"), default=None,
                    help="keep only pixel columns X0 .. X1-1 of every frame")
    ap.add_argument("--shift-x", type=int, default=0, metavar="N",
                    help="move every frame N px to the right, black on the left")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    from detectors.video import iter_frames, open_video

    machine = common.machine_info()
    info = open_video(args.video)
    clip = list(itertools.islice(iter_frames(args.video), args.frames))
    if args.crop_x:
        x0, x1 = args.crop_x
        clip = [np.ascontiguousarray(f[:, x0:x1]) for f in clip]
        info = dataclasses.replace(info, width=clip[0].shape[1])
    clip = common.shift_right(clip, args.shift_x)
    frames = [f for k in range(args.bounce) for f in (clip if k % 2 == 0 else clip[::-1])]
    results, points = {}, {}
    for run in range(args.runs):  # modes alternate within each run
        for mode, options in MODES.items():
            wall, cpu, pts, found = run_mode(options, frames, info)
            r = results.setdefault(mode, {"wall_s": [], "cpu_cores": [], "frames_found": found})
            r["wall_s"].append(wall)
            r["cpu_cores"].append(cpu)
            points[mode] = pts
    rows = []
    base = statistics.median(results[REFERENCE]["wall_s"])
    for mode, r in results.items():
        wall = statistics.median(r["wall_s"])
        both = (points[mode][..., 2] > 0) & (points[REFERENCE][..., 2] > 0)
        px = np.linalg.norm(points[mode][..., :2] - points[REFERENCE][..., :2], axis=-1)[both]
        r.update({"ms_per_frame": 1000 * wall / len(frames), "speedup_vs_reference": base / wall,
                  "px_from_reference_median": float(np.median(px)), "px_from_reference_p90": float(np.percentile(px, 90)),
                  "jitter_median": jitter(points[mode])[0], "jitter_p95": jitter(points[mode])[1]})
        rows.append([mode, r["ms_per_frame"], 1000 / r["ms_per_frame"], statistics.median(r["cpu_cores"]),
                     r["speedup_vs_reference"], f"{r['frames_found']}/{len(frames)}",
                     "" if mode == REFERENCE else f"{r['px_from_reference_median']:.1f} / {r['px_from_reference_p90']:.1f}",
                     f"{r['jitter_median']:.1f} / {r['jitter_p95']:.1f}"])
    title = (f"{args.video.name} ({info.width}x{info.height}{', cropped' if args.crop_x else ''}"
             f"{f', shifted {args.shift_x} px' if args.shift_x else ''}), first {len(clip)} frames"
             + (f" played back and forth {args.bounce}x ({len(frames)} frames)" if args.bounce > 1 else "")
             + f", {args.runs} runs")
    table = common.print_table(["BlazePose", "ms/frame", "frames/s", "CPU use (cores)", f"speed-up vs {REFERENCE}",
                                "person found", f"px from {REFERENCE} (med / p90)", "jitter px (med / p95)"],
                               rows, title=title)
    common.write_json(args.json, {"bench": "detector", "command": common.command_line(), "machine": machine,
                                  "video": str(args.video), "frames": len(frames), "results": results,
                                  "tables": [table]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
