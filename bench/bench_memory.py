"""Peak memory of `motionet video` on long 720p videos, and of the stages after detection on
long keypoint sequences.

    python bench/bench_memory.py [--minutes 1 2] [--keypoint-minutes 1 5 10] [--threads 2]
                                 [--video ../shared/data/video/sports2d_demo.mp4] [--weights FILE]
                                 [--json bench/results/memory.json]

Video: the Sports2D clip resized to 1280 x 720 and looped back and forth (so motion stays
continuous) to each length in --minutes, written with cv2.VideoWriter (mp4v) to a temp folder,
then `motionet video LONG.mp4 -o OUT.bvh -q --threads N` runs in a child process. Peak RSS
comes from the kernel (os.wait4 ru_maxrss, what `/usr/bin/time -v` reports), and the child's
RSS is also sampled every second, so growth within one run shows as a slope (MB per minute
of video, fitted over the run's plateau, where detection runs).
BlazePose runs at a few frames/s on 2 cores, so 10 minutes of video (18,000 frames) takes
about an hour; the default measures 1 and 2 minutes and extrapolates to 10 from the slope.
`--detect-fps F` passes `--detect-fps F` to `motionet video` (the detector runs on every k-th
frame; decoding, tracking, interpolation, the network and export still see every frame), which
makes 5- and 10-minute runs affordable; the tables say when it was used. `--parallel-frames N`
passes that option on too, and `--source-frames N` loops only the first N frames of the video
(39 on the Sports2D clip: one person, before the second walks in); `--crop-x X0 X1` keeps
only those pixel columns (300 1294: a square around that person, one image tile), and
`--shift-x N` moves the frames N px to the right first, black on the left (241: that person in
the middle of the frame, across both image tiles, as in most filmed videos).
Keypoints: real OpenPose keypoints (../shared/data/openpose/motionet_example_0, looped back
and forth) of each length in --keypoint-minutes at 30 fps run through the same functions as
`motionet keypoints` (network, world alignment, foot IK, BVH export) in a child process.
Target (issue "Performance"): < 1.5 GB and flat in length.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

TARGET_MB = 1536.0
FPS = 30.0
OPENPOSE = common.REPO.parent / "shared" / "data" / "openpose" / "motionet_example_0"


def ping_pong(n: int, length: int) -> np.ndarray:
    """Indices 0, 1, ..., length-1, length-2, ..., 1, 0, 1, ... (n of them)."""
    period = max(1, 2 * length - 2)
    i = np.arange(n) % period
    return np.where(i < length, i, period - i)


def write_long_video(source: Path, target: Path, minutes: float, size: tuple[int, int] = (1280, 720),
                     source_frames: int | None = None, crop_x: tuple[int, int] | None = None,
                     shift_x: int = 0) -> int:
    """Loop `source` (resized to `size`; its first `source_frames` frames, None = all) back and
    forth to `minutes` at 30 fps; returns frames. `crop_x`: keep pixel columns x0 .. x1-1 first,
    then resize to 720 px high at that aspect; `shift_x`: move the frames that many px right
    (black on the left) before either."""
    import itertools

    import cv2

    from detectors.video import iter_frames

    frames = list(itertools.islice(iter_frames(source), source_frames))
    frames = common.shift_right(frames, shift_x)
    if crop_x:
        frames = [f[:, crop_x[0]:crop_x[1]] for f in frames]
        size = (2 * round(360 * frames[0].shape[1] / frames[0].shape[0]), 720)
    frames = [cv2.resize(f, size, interpolation=cv2.INTER_AREA) for f in frames]
    n = int(round(minutes * 60 * FPS))
    writer = cv2.VideoWriter(str(target), cv2.VideoWriter_fourcc(*"mp4v"), FPS, size)
    if not writer.isOpened():
        raise RuntimeError("cv2.VideoWriter cannot write mp4v here")
    for i in ping_pong(n, len(frames)):
        writer.write(frames[i])
    writer.release()
    return n


def child_keypoints(minutes: float, threads: int, weights: Path, out_dir: Path) -> dict:
    """Keypoints -> motion -> BVH for `minutes` of looped OpenPose keypoints; own memory figures."""
    from model.keypoints import Keypoints2D
    from detectors.openpose_json import read_openpose_dir
    from motionet_cli import pipeline as P
    from motionet_cli import plan as PL
    from motionet_cli.outputs import write_outputs
    from motionet_cli.progress import Reporter

    P.set_threads(threads)
    kp = read_openpose_dir(OPENPOSE, FPS)
    n = int(round(minutes * 60 * FPS))
    kp = Keypoints2D(kp.points[ping_pong(n, kp.num_frames)], FPS, kp.image_size, f"{OPENPOSE.name} looped")
    predictor = P.load_predictor(weights)
    import model.postprocess  # noqa: F401  (imports done before the baseline)
    from motionet_cli.export import export_motion  # noqa: F401

    before = common.peak_rss_mb_self()
    t0 = time.perf_counter()
    (job,) = PL.plan_jobs([Path("long.json")], [str(out_dir / f"kp_{minutes:g}min.bvh")])
    motion, _, net_s, post_s = P.estimate_motion(kp, predictor, P.PipelineOptions(), Reporter())
    t1 = time.perf_counter()
    (path,) = write_outputs(motion, job.outputs, "cm")
    export_s = time.perf_counter() - t1
    return {"frames": n, "peak_before_mb": before, "peak_mb": common.peak_rss_mb_self(), "network_s": net_s,
            "postprocess_s": post_s, "export_s": export_s, "total_s": time.perf_counter() - t0,
            "bvh_mb": path.stat().st_size / 1024**2, "backend": getattr(predictor, "last_backend", "")}


def trace_slope(trace: list[tuple[float, float]], wall_s: float, minutes: float) -> float:
    """MB per minute of video: least-squares slope of RSS over the plateau of the run (from the
    first sample within 3 % of the second half's median RSS, i.e. after the models have loaded,
    to 90 % of the run, before the network and export)."""
    if len(trace) < 6:
        return float("nan")
    t_all, mb_all = np.array(trace).T
    level = np.median(mb_all[len(mb_all) // 2:])
    start = t_all[np.argmax(mb_all >= 0.97 * level)]
    keep = (t_all >= start) & (t_all <= 0.9 * wall_s)
    if keep.sum() < 3:
        return float("nan")
    per_second = np.polyfit(t_all[keep], mb_all[keep], 1)[0]
    return float(per_second * wall_s / minutes)  # wall seconds per video minute = wall_s / minutes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--video", type=Path, default=common.DEFAULT_VIDEO)
    ap.add_argument("--minutes", type=float, nargs="*", default=[1.0, 2.0])
    ap.add_argument("--keypoint-minutes", type=float, nargs="*", default=[1.0, 5.0, 10.0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--detect-fps", type=float, default=None, help="pass --detect-fps to motionet video")
    ap.add_argument("--parallel-frames", type=int, default=None, help="pass --parallel-frames N to motionet video")
    ap.add_argument("--no-scene-lines", action="store_true", help="pass --no-scene-lines to motionet video")
    ap.add_argument("--source-frames", type=int, default=None,
                    help="loop only the first N frames of --video (39: Sports2D before a second person walks in)")
    ap.add_argument("--crop-x", type=int, nargs=2, metavar=("X0", "X1"), default=None,
                    help="keep only pixel columns X0 .. X1-1 of --video, then scale to 720 px high")
    ap.add_argument("--shift-x", type=int, default=0, metavar="N",
                    help="move the source frames N px to the right (black on the left)")
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--child", choices=["keypoints", "write-video"], help=argparse.SUPPRESS)
    ap.add_argument("--out-dir", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if args.child == "keypoints":
        print(json.dumps(child_keypoints(args.keypoint_minutes[0], args.threads, args.weights, args.out_dir)))
        return 0
    if args.child == "write-video":  # in a child, so this process stays small (see ChildRun)
        frames = write_long_video(args.video, args.out_dir / f"long_{args.minutes[0]:g}min.mp4", args.minutes[0],
                                  source_frames=args.source_frames, crop_x=args.crop_x, shift_x=args.shift_x)
        print(json.dumps({"frames": frames}))
        return 0

    machine = common.machine_info()
    tmp = Path(tempfile.mkdtemp(prefix="motionet-bench-mem-"))
    tables, kp_results, video_results = [], [], []
    try:
        from bench_end_to_end import cli_command, random_weights

        weights = args.weights or common.default_weights() or random_weights(tmp)
        print(f"weights {weights}; threads {args.threads}", flush=True)

        # Stages after detection, on long keypoint sequences.
        me = [sys.executable, str(Path(__file__).resolve())]
        for minutes in args.keypoint_minutes if OPENPOSE.is_dir() else []:
            run = common.run_child(me + ["--child", "keypoints", "--keypoint-minutes", str(minutes), "--threads",
                                         str(args.threads), "--weights", str(weights), "--out-dir", str(tmp)])
            if run.returncode != 0:
                raise SystemExit(f"keypoints child failed:\n{run.stderr_tail}")
            kp_results.append({"minutes": minutes, "wall_s": run.wall_s, "peak_rss_mb": run.peak_rss_mb, **run.report})
            print(f"keypoints {minutes:g} min: peak {run.peak_rss_mb:.0f} MB", flush=True)
        if kp_results:
            rows = [[f"{r['minutes']:g}", r["frames"], r["peak_before_mb"], r["peak_rss_mb"],
                     r["peak_rss_mb"] - r["peak_before_mb"], r["network_s"], r["postprocess_s"], r["export_s"],
                     r["bvh_mb"]] for r in kp_results]
            tables.append(common.print_table(
                ["minutes", "frames", "RSS after load MB", "peak RSS MB", "added by the run MB", "network s",
                 "post s", "export s", "BVH MB"], rows,
                title="Keypoints -> motion -> BVH (no detector), looped OpenPose keypoints, 30 fps"))

        # Whole CLI on long 720p videos.
        for minutes in args.minutes:
            video = tmp / f"long_{minutes:g}min.mp4"
            t0 = time.perf_counter()
            written = common.run_child(me + ["--child", "write-video", "--video", str(args.video), "--minutes",
                                             str(minutes), "--out-dir", str(tmp)]
                                       + (["--source-frames", str(args.source_frames)] if args.source_frames else [])
                                       + (["--crop-x", *map(str, args.crop_x)] if args.crop_x else [])
                                       + (["--shift-x", str(args.shift_x)] if args.shift_x else []))
            if written.returncode != 0:
                raise SystemExit(f"writing the long video failed:\n{written.stderr_tail}")
            frames = written.report["frames"]
            write_s = time.perf_counter() - t0
            cmd = cli_command() + ["video", str(video), "-o", str(tmp / f"long_{minutes:g}.bvh"), "-q",
                                   "--threads", str(args.threads), "--weights", str(weights)]
            if args.detect_fps is not None:
                cmd += ["--detect-fps", str(args.detect_fps)]
            if args.parallel_frames is not None:
                cmd += ["--parallel-frames", str(args.parallel_frames)]
            if args.no_scene_lines:
                cmd += ["--no-scene-lines"]
            run = common.run_child(cmd, sample_every_s=1.0)
            video.unlink()
            if run.returncode != 0:
                raise SystemExit(f"motionet video failed on {minutes:g} min:\n{run.stderr_tail}")
            slope = trace_slope(run.rss_trace, run.wall_s, minutes)
            video_results.append({"minutes": minutes, "frames": frames, "write_s": write_s, "wall_s": run.wall_s,
                                  "peak_rss_mb": run.peak_rss_mb, "peak_hwm_mb": run.peak_hwm_mb,
                                  "slope_mb_per_min": slope, "rss_trace": run.rss_trace})
            print(f"video {minutes:g} min: {frames} frames, {run.wall_s:.0f} s, peak {run.peak_rss_mb:.0f} MB, "
                  f"slope {slope:.1f} MB/min", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    if video_results:
        rows = [[f"{r['minutes']:g}", r["frames"], r["wall_s"], r["frames"] / r["wall_s"], r["peak_rss_mb"],
                 r["peak_hwm_mb"], r["slope_mb_per_min"]] for r in video_results]
        longest = max(video_results, key=lambda r: r["minutes"])
        if len(video_results) > 1:
            first = min(video_results, key=lambda r: r["minutes"])
            between = (longest["peak_rss_mb"] - first["peak_rss_mb"]) / (longest["minutes"] - first["minutes"])
        else:
            between = longest["slope_mb_per_min"]
        # The less favourable of the two estimates, and never below 0: a short run's RSS trace
        # can slope down (memory freed after loading), which must not extrapolate below its peak.
        slope = max(between, longest["slope_mb_per_min"], 0.0)
        extrapolated = longest["peak_rss_mb"] + slope * (10.0 - longest["minutes"])
        if longest["minutes"] < 10:
            rows.append(["10 (extrapolated)", int(10 * 60 * FPS), "", "", extrapolated, "", slope])
        tables.append(common.print_table(["minutes", "frames", "wall s", "frames/s", "peak RSS MB (wait4)",
                                          "peak VmHWM MB (sampled)", "growth MB per video minute"], rows,
                                         title=f"motionet video on a looped {'cropped, 720 px high' if args.crop_x else '1280x720'} clip, {args.threads} threads"
                                         + (f", --detect-fps {args.detect_fps:g}" if args.detect_fps else "")
                                         + (f", --parallel-frames {args.parallel_frames}" if args.parallel_frames else "")
                                         + (", --no-scene-lines" if args.no_scene_lines else "")
                                         + (f", first {args.source_frames} source frames" if args.source_frames else "")
                                         + (f", columns {args.crop_x[0]}-{args.crop_x[1] - 1}" if args.crop_x else "")
                                         + (f", shifted {args.shift_x} px" if args.shift_x else "")))
        verdict = "meets" if max(extrapolated, longest["peak_rss_mb"]) < TARGET_MB else "MISSES"
        line = (f"10-minute estimate {extrapolated:.0f} MB ({verdict} the < {TARGET_MB:.0f} MB target); "
                f"growth between runs {between:.1f} MB/min, within the longest run {longest['slope_mb_per_min']:.1f} MB/min")
        print(line + "\n")
        tables.append(line)
    common.write_json(args.json, {"bench": "memory", "command": common.command_line(), "machine": machine,
                                  "threads": args.threads, "detect_fps": args.detect_fps,
                                  "parallel_frames": args.parallel_frames, "no_scene_lines": args.no_scene_lines,
                                  "source_frames": args.source_frames,
                                  "crop_x": args.crop_x, "shift_x": args.shift_x, "keypoints": kp_results, "video": video_results,
                                  "target_mb": TARGET_MB, "tables": tables})
    return 0


if __name__ == "__main__":
    sys.exit(main())
