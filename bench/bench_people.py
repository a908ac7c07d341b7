"""`motionet video` with people around, against the bare BlazePose loop, alternated in one run.

    python bench/bench_people.py [--video ../shared/data/video/sports2d_demo.mp4] [--bounce 4]
                                 [--runs 2] [--threads 2] [--modes default choose-first choose-first@15 all]
                                 [--weights FILE]
                                 [--json bench/results/people.json]

Clips (written to a temp folder with cv2.VideoWriter, mp4v, except the first):
- `demo`: the video itself (Sports2D: H.264, 230 frames, three people: the man on the box, the
  walking woman, a tiny far figure);
- `people`: the video played forwards and backwards --bounce times (motion stays continuous;
  4 gives the 920 frames of issue #21);
- `one person`: its frames 0-38 (the man alone, before the woman walks in) played forwards and
  backwards to the same length.
mp4v decodes faster than H.264, so a second reading of the clip (motionet's choose pass) costs
less on the written clips than on the original: the `demo` row is there to show it.

Each run times, one after the other, fresh processes:
- `bare`: OpenCV decode (cv2.VideoCapture.read) + `mp.solutions.pose.Pose(model_complexity=1)`
  on each full frame, nothing else (`--child bare`);
- `default`: `motionet video CLIP -o OUT.bvh -q --threads N` (one person out: one reading of
  the clip, every image tile tracking everyone, the choice made at the end);
- `choose-first`: the same with `--choose-first` (the choose pass over every 6th frame, then one
  tracker on the chosen person; this was `default` when RESULTS section 9 was measured);
- `choose-first@N`, `all@N`: the same with `--choose-every N` (the choose pass on every N-th frame);
- `all`: `motionet video CLIP -o OUT/ --person all -q --threads N` (every person found, one
  tracker each), on the clips with several people;
- `before` (with `--before DIR`, a checkout of an earlier commit, e.g. `git worktree add` or
  `git archive | tar -x`): that checkout's `motionet video CLIP -o OUT.bvh`, same options.
Reported: median wall seconds per clip and mode, and the ratio to the bare loop of the same run
(median over runs; targets from issue #21: people around <= 1.15; one person in view
<= 1.0; all with three people <= 3.2, for `default` and `choose-first`), and the same ratio of CPU seconds (user + sys of the
process). The machine may be shared: `machine.other_busy_processes` says with what, and only
ratios of the same run mean much then. Under load every thread gets a share of a core, so a
process with more threads than the single-threaded bare loop gets more CPU: the CPU ratio says
what the work costs, the wall ratio what it took on that machine then.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402
from bench_end_to_end import cli_command, random_weights  # noqa: E402

TARGETS = {("people", "default"): 1.15, ("demo", "default"): 1.15, ("one person", "default"): 1.0,
           ("people", "choose-first"): 1.15, ("demo", "choose-first"): 1.15, ("one person", "choose-first"): 1.0,
           ("people", "all"): 3.2, ("demo", "all"): 3.2}


def _mode(text: str) -> str:
    """A --modes entry: one of the modes, choose-first and all optionally with @N (--choose-every N)."""
    base, at, every = text.partition("@")
    if base not in ("default", "choose-first", "all", "before") or (at and (base not in ("choose-first", "all")
                                                                          or not every.isdigit() or int(every) < 1)):
        raise argparse.ArgumentTypeError(f"unknown mode {text!r}")
    return text


def child_bare(video: Path) -> dict:
    """Decode + legacy BlazePose on every full frame; the loop of issue #21."""
    import cv2
    import mediapipe as mp

    t0 = time.perf_counter()
    cap = cv2.VideoCapture(str(video))
    frames = found = 0
    with mp.solutions.pose.Pose(model_complexity=1) as pose:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            found += pose.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)).pose_landmarks is not None
            frames += 1
    cap.release()
    return {"frames": frames, "found": found, "loop_s": time.perf_counter() - t0}


def write_clip(frames: list, target: Path, fps: float) -> Path:
    import cv2

    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(target), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise RuntimeError("cv2.VideoWriter cannot write mp4v here")
    for f in frames:
        writer.write(f)
    writer.release()
    return target


def bounced(frames: list, length: int) -> list:
    """`frames` forwards, backwards, forwards ... cut to `length`."""
    out: list = []
    k = 0
    while len(out) < length:
        out += frames if k % 2 == 0 else frames[::-1]
        k += 1
    return out[:length]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--video", type=Path, default=common.DEFAULT_VIDEO)
    ap.add_argument("--bounce", type=int, default=4, help="people clip: the video forwards and backwards K times")
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--modes", nargs="+", default=["default", "all"], type=_mode,
                    help="default, choose-first, all, before; choose-first@N and all@N pass --choose-every N")
    ap.add_argument("--before", type=Path, default=None, help="a checkout of an earlier commit, for --modes before")
    ap.add_argument("--clips", nargs="+", default=["demo", "people", "one person"],
                    choices=["demo", "people", "one person"])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--child", choices=["bare"], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if args.child:
        import json

        print(json.dumps(child_bare(args.video)))
        return 0
    if not args.video.is_file():
        print(f"no video at {args.video} (pass --video)", file=sys.stderr)
        return 2

    from detectors.video import iter_frames

    machine = common.machine_info()
    tmp = Path(tempfile.mkdtemp(prefix="motionet-bench-people-"))
    try:
        fps = common.video_fps(args.video)
        frames = list(iter_frames(args.video))
        n = len(frames) * args.bounce
        clips = {"demo": args.video}
        if "people" in args.clips:
            clips["people"] = write_clip(bounced(frames, n), tmp / "people.mp4", fps)
        if "one person" in args.clips:
            clips["one person"] = write_clip(bounced(frames[:39], n), tmp / "one_person.mp4", fps)
        clips = {k: v for k, v in clips.items() if k in args.clips}
        del frames
        weights = args.weights or common.default_weights() or random_weights(tmp)
        me = [sys.executable, str(Path(__file__).resolve())]

        def command(clip: Path, mode: str) -> list[str]:
            if mode == "bare":
                return me + ["--video", str(clip), "--child", "bare"]
            base, _, every = mode.partition("@")
            out = [str(tmp / "all") + "/", "--person", "all"] if base == "all" else [str(tmp / "out.bvh")]
            if base == "choose-first":
                out.append("--choose-first")
            if every:
                out += ["--choose-every", every]
            return cli_command() + ["video", str(clip), "-o", *out, "-q", "--threads", str(args.threads),
                                    "--weights", str(weights)]

        def env(mode: str) -> dict | None:
            if mode != "before":
                return None
            if args.before is None:
                raise SystemExit("--modes before needs --before DIR")
            return {"PYTHONPATH": str(args.before.resolve()), "PYTHONDONTWRITEBYTECODE": "1"}

        plan = [(c, m) for c in clips for m in ["bare", *args.modes] if not (c == "one person" and m.startswith("all"))]
        walls: dict[tuple[str, str], list[float]] = {key: [] for key in plan}
        cpus: dict[tuple[str, str], list[float]] = {key: [] for key in plan}
        bare_found: dict[str, int] = {}
        print(f"clips {', '.join(f'{k} ({v.name})' for k, v in clips.items())}; {args.runs} runs; "
              f"threads {args.threads}; weights {weights}", flush=True)
        for run in range(args.runs):
            for clip, mode in plan:
                r = common.run_child(command(clips[clip], mode), env=env(mode))
                if r.returncode != 0:
                    raise SystemExit(f"{clip} / {mode} failed (exit {r.returncode}):\n{r.stderr_tail}")
                walls[(clip, mode)].append(r.wall_s)
                cpus[(clip, mode)].append(r.cpu_s)
                if mode == "bare":
                    bare_found[clip] = r.report["found"]
                print(f"run {run + 1}: {clip} / {mode} {r.wall_s:.1f} s wall, {r.cpu_s:.1f} s CPU", flush=True)
            shutil.rmtree(tmp / "all", ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    rows, ratios = [], {}
    for clip, mode in plan:
        wall = statistics.median(walls[(clip, mode)])
        cpu = statistics.median(cpus[(clip, mode)])
        if mode == "bare":
            rows.append([clip, mode, wall, cpu, "", "", ""])
            continue
        per_run = [w / b for w, b in zip(walls[(clip, mode)], walls[(clip, "bare")])]
        cpu_per_run = [w / b for w, b in zip(cpus[(clip, mode)], cpus[(clip, "bare")])]
        ratio, cpu_ratio = statistics.median(per_run), statistics.median(cpu_per_run)
        target = TARGETS.get((clip, mode.partition("@")[0]))
        ratios[f"{clip} / {mode}"] = {"ratio": ratio, "per_run": per_run, "cpu_ratio": cpu_ratio,
                                      "cpu_per_run": cpu_per_run, "target": target}
        rows.append([clip, mode, wall, cpu, f"{ratio:.3f} ({', '.join(f'{x:.2f}' for x in per_run)})",
                     f"{cpu_ratio:.3f} ({', '.join(f'{x:.2f}' for x in cpu_per_run)})",
                     "" if target is None else f"<= {target} {'met' if ratio <= target else 'MISSED'}"])
    table = common.print_table(["clip", "mode", "wall s (median)", "CPU s (median)",
                                "wall x bare loop, same run (median; runs)", "CPU x bare loop", "target (wall)"], rows,
                               title=f"{args.video.name} played back and forth {args.bounce}x ({n} frames), "
                                     f"{args.runs} runs, {args.threads} threads, {machine['cpu_model']}, "
                                     f"load {machine.get('loadavg_1min')}")
    common.write_json(args.json, {"bench": "people", "command": common.command_line(), "machine": machine,
                                  "video": str(args.video), "bounce": args.bounce, "frames": n,
                                  "threads": args.threads, "weights": str(weights),
                                  "wall_s": {f"{c} / {m}": w for (c, m), w in walls.items()},
                                  "cpu_s": {f"{c} / {m}": w for (c, m), w in cpus.items()},
                                  "before": None if args.before is None else str(args.before),
                                  "bare_frames_with_a_pose": bare_found, "ratios": ratios, "tables": [table]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
