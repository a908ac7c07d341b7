"""`motionet video` end to end against the bare detector loop on the same frames.

    python bench/bench_end_to_end.py [--video ../shared/data/video/sports2d_demo.mp4]
                                     [--runs 3] [--threads 2] [--weights FILE]
                                     [--json bench/results/end_to_end.json]

Each run starts fresh processes, alternating between
- `motionet video VIDEO -o OUT.bvh -q --threads N` (the installed CLI: interpreter start,
  imports, network load, decode + BlazePose + tracking, network, post-processing, BVH export);
- the detector alone in a process of its own (`--child detector`): the same decode
  (`detectors.video.iter_frames`, reader thread) and the same BlazePose detector with tracking,
  nothing else;
and reports the medians, frames/s and their ratio (target: pipeline <= 1.15 x detector only).
`motionet video ... --no-refine` runs too, in the same alternation, to show what the test-time
fit to the 2D keypoints (`model.refine`, on by default) costs.
`--detect-fps F ...` adds, in the same alternation, `motionet video ... --detect-fps F` runs
(detector on every k-th frame, `detectors.stride`), and every row says its real-time factor
(frames/s over the video's own frame rate; >= 1 is real time). `--max-people N ...` and
`--parallel-frames N ...` do the same for `motionet video ... --max-people N` (BlazePose people
tracked per tile, default 1) and `... --parallel-frames N` (frames BlazePose works on at once,
default 2); the detector-only runs use the defaults.
The split by stage comes from one in-process run of the same pipeline functions the CLI calls
(`motionet_cli.pipeline.run_video`: its StageTimings), plus a decode-only pass (`--child
decode`) to show what decoding alone costs (in the pipeline it overlaps detection).
CPU use = (user + sys CPU seconds) / wall seconds of each process: 2.0 = both cores busy.
Weights: --weights, else weights/motionet_default.pt, else runs/default/last.pt, else
random-init weights of the default size written to a temp file (same speed).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

TARGET_RATIO = 1.15


# ------------------------------------------------------------------------------ child modes


def child_detector(video: Path, threads: int) -> dict:
    from detectors.video import iter_frames
    from motionet_cli import pipeline as P
    from motionet_cli import plan as PL

    P.set_threads(threads)
    info = PL.check_video(video)
    detector = P.make_detector(P.DetectorOptions())
    t0 = time.perf_counter()
    kp = detector.detect(iter_frames(video), info)
    return {"frames": kp.num_frames, "detect_s": time.perf_counter() - t0}


def child_decode(video: Path, threads: int) -> dict:
    import cv2

    from detectors.video import iter_frames

    cv2.setNumThreads(threads)
    t0 = time.perf_counter()
    n = sum(1 for _ in iter_frames(video))
    decode_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for frame in iter_frames(video):
        cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    return {"frames": n, "decode_s": decode_s, "decode_and_rgb_s": time.perf_counter() - t0}


def child_pipeline(video: Path, threads: int, weights: Path, out_dir: Path) -> dict:
    """The `motionet video` steps, in-process, returning the pipeline's own StageTimings."""
    from motionet_cli import pipeline as P
    from motionet_cli import plan as PL
    from motionet_cli.progress import Reporter

    P.set_threads(threads)
    info = PL.check_video(video)
    (job,) = PL.plan_jobs([video], [str(out_dir / "pipeline.bvh")])
    detector = P.make_detector(P.DetectorOptions())
    t0 = time.perf_counter()
    predictor = P.load_predictor(weights)
    load_s = time.perf_counter() - t0
    result = P.run_video(job, info, detector, None, predictor, P.PipelineOptions(), Reporter())
    t = result.timings
    return {"frames": result.frames, "load_s": load_s, "keypoints_s": t.keypoints_s, "network_s": t.network_s,
            "postprocess_s": t.postprocess_s, "export_s": t.export_s,
            "total_s": t.keypoints_s + t.network_s + t.postprocess_s + t.export_s + load_s,
            "backend": getattr(predictor, "last_backend", "")}


# ------------------------------------------------------------------------------------ parent


def random_weights(folder: Path) -> Path:
    import torch

    from model.checkpoint import export_weights
    from model.network import MotioNet, NetworkConfig

    torch.manual_seed(0)
    cfg = NetworkConfig(channels=256, stages=2)
    path = folder / "random_init.pt"
    export_weights({"model": MotioNet(cfg).state_dict(), "network_config": cfg.to_dict()}, path)
    return path


def cli_command() -> list[str]:
    exe = Path(sys.executable).parent / "motionet"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "motionet_cli.app"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--video", type=Path, default=common.DEFAULT_VIDEO)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--detect-fps", type=float, nargs="*", default=[],
                    help="also time motionet video with --detect-fps F (each F)")
    ap.add_argument("--max-people", type=int, nargs="*", default=[],
                    help="also time motionet video with --max-people N (each N)")
    ap.add_argument("--parallel-frames", type=int, nargs="*", default=[],
                    help="also time motionet video with --parallel-frames N (each N)")
    ap.add_argument("--child", choices=["detector", "decode", "pipeline"], help=argparse.SUPPRESS)
    ap.add_argument("--out-dir", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if args.child:
        if args.child == "detector":
            report = child_detector(args.video, args.threads)
        elif args.child == "decode":
            report = child_decode(args.video, args.threads)
        else:
            report = child_pipeline(args.video, args.threads, args.weights, args.out_dir)
        print(json.dumps(report))
        return 0

    if not args.video.is_file():
        print(f"no video at {args.video} (pass --video)", file=sys.stderr)
        return 2
    machine = common.machine_info()
    tmp = Path(tempfile.mkdtemp(prefix="motionet-bench-e2e-"))
    try:
        weights = args.weights or common.default_weights() or random_weights(tmp)
        me = [sys.executable, str(Path(__file__).resolve())]
        base = ["--video", str(args.video), "--threads", str(args.threads)]
        cli = cli_command() + ["video", str(args.video), "-o", str(tmp / "out.bvh"), "-q",
                               "--threads", str(args.threads), "--weights", str(weights)]
        print(f"video {args.video.name}; weights {weights}; threads {args.threads}; {args.runs} runs", flush=True)

        def checked(run: common.ChildRun, what: str) -> common.ChildRun:
            if run.returncode != 0:
                raise SystemExit(f"{what} failed (exit {run.returncode}):\n{run.stderr_tail}")
            return run

        pipe_runs, det_runs, raw_runs = [], [], []
        # Extra `motionet video` variants, timed in the same alternation: label -> CLI options.
        variants = {f"--detect-fps {f:g}": ["--detect-fps", str(f)] for f in args.detect_fps}
        variants |= {f"--max-people {n}": ["--max-people", str(n)] for n in args.max_people}
        variants |= {f"--parallel-frames {n}": ["--parallel-frames", str(n)] for n in args.parallel_frames}
        variant_runs: dict[str, list[common.ChildRun]] = {v: [] for v in variants}
        for i in range(args.runs):
            pipe_runs.append(checked(common.run_child(cli), "motionet video"))
            det_runs.append(checked(common.run_child(me + base + ["--child", "detector"]), "detector child"))
            raw_runs.append(checked(common.run_child(cli + ["--no-refine"]), "--no-refine"))
            for label, options in variants.items():
                variant_runs[label].append(checked(common.run_child(cli + options), label))
            extra = "".join(f", {label} {r[-1].wall_s:.1f} s" for label, r in variant_runs.items())
            print(f"run {i + 1}: motionet video {pipe_runs[-1].wall_s:.1f} s, detector only {det_runs[-1].wall_s:.1f} s, "
                  f"--no-refine {raw_runs[-1].wall_s:.1f} s{extra}",
                  flush=True)
        decode = checked(common.run_child(me + base + ["--child", "decode"]), "decode child")
        split = checked(common.run_child(me + base + ["--child", "pipeline", "--weights", str(weights),
                                                     "--out-dir", str(tmp)]), "pipeline child")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    frames = det_runs[0].report["frames"]
    pipe_wall = statistics.median(r.wall_s for r in pipe_runs)
    det_wall = statistics.median(r.wall_s for r in det_runs)
    det_inner = statistics.median(r.report["detect_s"] for r in det_runs)
    ratio = pipe_wall / det_wall
    video_fps = common.video_fps(args.video)

    def row(what: str, runs: list[common.ChildRun]) -> list:
        wall = statistics.median(r.wall_s for r in runs)
        return [what, wall, frames / wall, frames / wall / video_fps,
                statistics.median(r.cpu_s / r.wall_s for r in runs), statistics.median(r.peak_rss_mb for r in runs)]

    rows = [row("motionet video (whole process)", pipe_runs), row("detector only (whole process)", det_runs),
            ["detector only (detect() call alone)", det_inner, frames / det_inner, frames / det_inner / video_fps, "", ""],
            row("motionet video --no-refine (whole process)", raw_runs)]
    rows += [row(f"motionet video {label} (whole process)", r) for label, r in variant_runs.items()]
    table = common.print_table(["what", "wall s (median)", "frames/s", "x real time", "CPU use (cores)", "peak RSS MB"], rows,
                               title=f"{args.video.name}: {frames} frames, {args.threads} threads, {args.runs} runs")
    verdict = "meets" if ratio <= TARGET_RATIO else "MISSES"
    line = f"ratio motionet video / detector only = {ratio:.3f} ({verdict} the <= {TARGET_RATIO} target)"
    print(line + "\n")

    s = split.report
    pipe_extra = pipe_wall - s["total_s"]
    split_rows = [
        ["decode alone (separate pass; overlaps detection in the pipeline)", decode.report["decode_s"],
         decode.report["decode_s"] / pipe_wall],
        ["keypoints: decode + BlazePose + tracking", s["keypoints_s"], s["keypoints_s"] / pipe_wall],
        ["network load", s["load_s"], s["load_s"] / pipe_wall],
        [f"network ({s['backend']}) + 2D fit", s["network_s"], s["network_s"] / pipe_wall],
        ["post-processing (world, foot IK)", s["postprocess_s"], s["postprocess_s"] / pipe_wall],
        ["export (BVH)", s["export_s"], s["export_s"] / pipe_wall],
        ["process start + imports (CLI wall - in-process total)", pipe_extra, pipe_extra / pipe_wall],
    ]
    split_table = common.print_table(["stage (one in-process run)", "seconds", "share of CLI wall"], split_rows)

    common.write_json(args.json, {
        "bench": "end_to_end", "command": common.command_line(), "machine": machine, "video": str(args.video),
        "frames": frames, "threads": args.threads, "weights": str(weights),
        "pipeline_wall_s": [r.wall_s for r in pipe_runs], "detector_wall_s": [r.wall_s for r in det_runs],
        "detector_detect_s": [r.report["detect_s"] for r in det_runs],
        "no_refine_wall_s": [r.wall_s for r in raw_runs],
        "pipeline_cpu_s": [r.cpu_s for r in pipe_runs], "detector_cpu_s": [r.cpu_s for r in det_runs],
        "video_fps": video_fps,
        "detect_fps_wall_s": {str(f): [r.wall_s for r in variant_runs[f"--detect-fps {f:g}"]] for f in args.detect_fps},
        "max_people_wall_s": {str(n): [r.wall_s for r in variant_runs[f"--max-people {n}"]] for n in args.max_people},
        "parallel_frames_wall_s": {str(n): [r.wall_s for r in variant_runs[f"--parallel-frames {n}"]]
                                   for n in args.parallel_frames},
        "ratio": ratio, "target_ratio": TARGET_RATIO, "decode": decode.report, "split": s,
        "tables": [table, line, split_table],
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
