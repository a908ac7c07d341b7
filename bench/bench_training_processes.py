"""Training throughput of `motionet train` configurations, alternating in one run: one process
of two threads against two processes of one thread each (`--compare processes`, the default),
or two processes in fp32 against bf16 (`--compare precision`), optionally with the same
command from another checkout of the code as the "before" (`--before DIR`, e.g. a
`git worktree` of an older commit).

    python bench/bench_training_processes.py [--compare processes|precision] [--before DIR]
                                             [--runs 2] [--epochs 6] [--steps-per-epoch 12]
                                             [--dropout 0] [--json bench/results/training_processes.json]

Each run is the real CLI in a fresh process on the shared training split (parsed-clip cache
`cache/mocap`, no validation set), with the TrainConfig network. Training frames/s is taken from
the run's own checkpoint history (frames and wall seconds per epoch); the first epoch is left
out (start-up and the first steps' allocation). One process with two threads takes 16 clips a
step; two processes take 16 each, so an epoch of the same steps is twice the frames.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

COMPARISONS = {
    "processes": (("1 process x 2 threads", ["--processes", "1", "--threads", "2"]),
                  ("2 processes x 1 thread (--processes 2)", ["--processes", "2"])),
    "precision": (("2 processes, fp32", ["--processes", "2", "--precision", "fp32"]),
                  ("2 processes, bf16 (--precision bf16)", ["--processes", "2", "--precision", "bf16"])),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=common.REPO.parent / "shared" / "data" / "mocap" / "train")
    ap.add_argument("--cache", type=Path, default=common.REPO / "cache" / "mocap")
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--steps-per-epoch", type=int, default=12)
    ap.add_argument("--dropout", type=float, default=0.0)
    ap.add_argument("--compare", choices=sorted(COMPARISONS), default="processes")
    ap.add_argument("--before", type=Path, default=None, metavar="DIR",
                    help="another checkout: its `motionet train` with two processes (fp32) runs first in each round")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    configs = [(name, options, None) for name, options in COMPARISONS[args.compare]]
    if args.before is not None:
        configs.insert(0, (f"2 processes, fp32, code of {args.before}", ["--processes", "2"], args.before.resolve()))
    if not args.data.is_dir():
        print(f"no training data at {args.data} (pass --data)", file=sys.stderr)
        return 2
    from model import checkpoint as CK

    machine = common.machine_info()
    results: dict[str, list[dict]] = {name: [] for name, _, _ in configs}
    for run in range(args.runs):
        for name, options, repo in configs:
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "run"
                cmd = [sys.executable, "-m", "motionet_cli.app", "train", "--data", str(args.data), "--val", str(args.data),
                       "--out", str(out), "--cache", str(args.cache), "--epochs", str(args.epochs),
                       "--steps-per-epoch", str(args.steps_per_epoch), "--dropout", str(args.dropout),
                       "--val-every", str(10 * args.epochs), "--checkpoint-every", "100000", "--quiet", *options]
                child = common.run_child(cmd, cwd=repo)  # `-m` imports from the working directory first
                if child.returncode != 0:
                    print(f"{name}: exit {child.returncode}\n{child.stderr_tail}", file=sys.stderr)
                    return 1
                history = CK.load_dict(out / "last.pt")["history"]
            epochs = history[1:]
            fps = [h["frames"] / h["seconds"] for h in epochs]
            results[name].append({"wall_s": child.wall_s, "cpu_s": child.cpu_s, "epoch_fps": fps,
                                  "epoch_s": [h["seconds"] for h in epochs], "median_fps": statistics.median(fps)})
            print(f"run {run + 1} {name}: {statistics.median(fps):,.0f} training frames/s", file=sys.stderr)
    base = statistics.median(r["median_fps"] for r in results[configs[0][0]])
    rows = []
    for name, _, _ in configs:
        runs = results[name]
        fps = statistics.median(r["median_fps"] for r in runs)
        rows.append([name, " / ".join(f"{r['median_fps']:,.0f}" for r in runs), f"{fps:,.0f}", f"{fps / base:.2f}",
                     f"{statistics.median(s for r in runs for s in r['epoch_s']):.1f}"])
    title = (f"motionet train, {args.epochs} epochs x {args.steps_per_epoch} steps, dropout {args.dropout:g}, "
             f"{args.runs} runs alternating")
    table = common.print_table(["configuration", "training frames/s per run", "median", "ratio", "epoch s (median)"],
                               rows, title=title)
    common.write_json(args.json, {
        "bench": "training_processes", "command": common.command_line(), "machine": machine,
        "config": {"epochs": args.epochs, "steps_per_epoch": args.steps_per_epoch, "dropout": args.dropout,
                   "compare": args.compare, "before": str(args.before) if args.before else None},
        "results": results, "tables": [table],
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
