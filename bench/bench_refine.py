"""Throughput and memory of the test-time fit to the 2D keypoints (`model.refine`).

    python bench/bench_refine.py [--weights FILE] [--threads 1 2] [--lengths 300 3000 30000]
                                 [--runs 3] [--json bench/results/refine.json]

What is timed: `model.refine.refine_to_keypoints` with its defaults (100 Adam iterations over the
whole clip, or window by window beyond `FIT_WINDOW` frames) on the network's own outputs for
synthetic keypoints of T model frames (bench_network's input), in a fresh process per length and
thread count, so peak RSS is the fit's and not the previous length's. Frames/s = T / median
seconds. In `motionet video` this runs once per clip after the network; compare it with the
detector's ~10 frames/s (bench_end_to_end.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from bench_network import load, synthetic_input  # noqa: E402


def child(T: int, threads: int, runs: int, weights: Path | None) -> dict:
    import torch

    torch.set_num_threads(threads)
    from model import refine as R

    pred, source = load(weights, "torch")  # the network alone: the fit is timed below
    uv, conf = synthetic_input(T)
    bones, quats, depth, _ = pred.predict_normalised(uv, conf)
    before = common.peak_rss_mb_self()
    fits = []
    timing = common.time_runs(lambda: fits.append(R.refine_to_keypoints(bones, quats, depth, uv, conf)),
                              runs=runs, warmup=0)
    return {"frames": T, "threads": threads, "network": source, "fit": timing.to_dict(),
            "fps": T / timing.median, "rss_before_fit_mb": before, "peak_rss_mb": common.peak_rss_mb_self(),
            "windows": -(-T // R.FIT_WINDOW), "reprojection_before": fits[-1].reprojection_before,
            "reprojection_after": fits[-1].reprojection_after}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--lengths", type=int, nargs="+", default=[300, 3000, 30000])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--child", type=int, nargs=2, metavar=("T", "THREADS"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    weights = args.weights if args.weights is not None else common.default_weights()
    if args.child:
        print(json.dumps(child(args.child[0], args.child[1], args.runs, weights)))
        return 0

    machine = common.machine_info()
    rows, results = [], []
    for T in args.lengths:
        for threads in args.threads:
            cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(T), str(threads),
                   "--runs", str(args.runs if T <= 10_000 else max(1, args.runs - 1))]
            if weights is not None:
                cmd += ["--weights", str(weights)]
            t0 = time.perf_counter()
            run = common.run_child(cmd)
            if run.returncode != 0 or run.report is None:
                raise SystemExit(f"child T={T} threads={threads} failed:\n{run.stderr_tail}")
            r = run.report
            rows.append([T, threads, r["windows"], r["fit"]["median_s"], r["fps"],
                         r["peak_rss_mb"] - r["rss_before_fit_mb"], 100 * r["reprojection_before"],
                         100 * r["reprojection_after"]])
            results.append(r)
            print(f"T={T} threads={threads}: {r['fps']:.0f} fr/s ({time.perf_counter() - t0:.0f} s)", flush=True)
    table = common.print_table(
        ["frames T", "threads", "windows", "seconds (median)", "frames/s", "peak RSS above the network pass, MB", "reproj. before %",
         "after %"], rows, title=f"2D fit (model.refine defaults), {results[0]['network']}")
    common.write_json(args.json, {"bench": "refine", "command": common.command_line(), "machine": machine,
                                  "results": results, "tables": [table]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
