"""BlazePose detection and tracking of this checkout against another checkout, on the same frames.

    git worktree add /tmp/before 602ae20
    python bench/bench_detector_versions.py --before /tmp/before [--runs 2]
                                            [--scenes wide centred two full]
                                            [--json bench/results/detector_versions.json]

Each run of each scene and checkout is a fresh process that imports `detectors` from that
checkout and runs `follow_person` (as the default detector does) on frames decoded into memory
first, the checkouts alternating within each run. Scenes, all from the Sports2D clip (1768 x 994):
- `wide`: frames 0-38 played back and forth 4 times (156 frames): one person, left of centre,
  whole inside the left image tile;
- `centred`: the same frames moved 241 px right (black on the left): the person in the middle,
  across both tiles, as in most filmed videos;
- `two`: the first 90 frames (a second person walks in);
- `full`: all 230 frames (three people, a flip, an occlusion).
Reported: wall ms per frame (median over runs), frames in which the followed person was found,
the number of tracks (people) found, and jitter: median and p95 length of the followed
person's keypoint acceleration (px/frame^2).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

SCENES = {"wide": (39, 4, 0), "centred": (39, 4, 241), "two": (90, 1, 0), "full": (230, 1, 0)}  # frames, bounce, shift

# Runs in a child with the checkout first on sys.path; prints one JSON line.
CHILD = r"""
import itertools, json, sys, time
from pathlib import Path
import numpy as np
root, bench, video = sys.argv[1], sys.argv[2], Path(sys.argv[3])
frames_n, bounce, shift = map(int, sys.argv[4:7])
sys.path.insert(0, root)
sys.path.append(bench)  # this checkout's bench/common.py, behind the checkout under test
import common
from detectors.blazepose import TasksPoseSource, follow_person
from detectors.video import iter_frames, open_video
info = open_video(video)
raw = list(itertools.islice(iter_frames(video), frames_n))
clip = common.shift_right(raw, shift)
frames = [f for k in range(bounce) for f in (clip if k % 2 == 0 else clip[::-1])]
source = TasksPoseSource()
try:
    t0 = time.perf_counter()
    points, _, choice = follow_person(frames, info, source)
    wall = time.perf_counter() - t0
finally:
    source.close()
found = points[..., 2] > 0
acc = points[2:, :, :2] - 2 * points[1:-1, :, :2] + points[:-2, :, :2]
norm = np.linalg.norm(acc, axis=-1)[found[2:] & found[1:-1] & found[:-2]]
print(json.dumps({"ms_per_frame": 1000 * wall / len(frames), "frames": len(frames),
                  "found": choice.frames_found, "tracks": choice.people,
                  "jitter": [float(np.median(norm)), float(np.percentile(norm, 95))]}))
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", type=Path, required=True, help="another checkout of this repository")
    ap.add_argument("--video", type=Path, default=common.DEFAULT_VIDEO)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--scenes", nargs="+", choices=list(SCENES), default=list(SCENES))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    machine = common.machine_info()
    checkouts = {"before": args.before.resolve(), "after": common.REPO}
    results: dict[str, dict[str, list[dict]]] = {}
    for _ in range(args.runs):
        for scene in args.scenes:
            for tag, root in checkouts.items():
                cmd = [sys.executable, "-c", CHILD, str(root), str(Path(__file__).resolve().parent), str(args.video),
                       *map(str, SCENES[scene])]
                done = subprocess.run(cmd, capture_output=True, text=True)
                if done.returncode != 0:
                    raise SystemExit(f"{tag} {scene} failed:\n{done.stderr[-2000:]}")
                results.setdefault(scene, {}).setdefault(tag, []).append(json.loads(done.stdout.strip().splitlines()[-1]))
    rows = []
    for scene, by_tag in results.items():
        for tag, runs in by_tag.items():
            last = runs[-1]
            rows.append([scene, tag, statistics.median(r["ms_per_frame"] for r in runs),
                         ", ".join(f"{r['ms_per_frame']:.1f}" for r in runs), f"{last['found']}/{last['frames']}",
                         last["tracks"], f"{last['jitter'][0]:.1f} / {last['jitter'][1]:.1f}"])
    table = common.print_table(["scene", "checkout", "ms/frame (median)", "runs", "person found", "tracks",
                                "jitter px (med / p95)"], rows,
                               title=f"{args.video.name}: before = {args.before}, after = this checkout, {args.runs} runs")
    common.write_json(args.json, {"bench": "detector_versions", "command": common.command_line(), "machine": machine,
                                  "before": str(args.before), "results": results, "tables": [table]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
