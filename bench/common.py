"""Shared helpers of the bench/ scripts: machine description, repeated timing with medians,
peak memory of child processes, small text tables and JSON output.

Every script records `machine_info()` with its numbers, so a table is never separated from the
machine (and the load on it) that produced it.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

DEFAULT_VIDEO = REPO.parent / "shared" / "data" / "video" / "sports2d_demo.mp4"
TRAIN_MARKER = REPO / "runs" / "default" / "train.done"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _mem_total_gb() -> float:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 1024**2, 1)
    except OSError:
        pass
    return float("nan")


def git_commit() -> str:
    """`git rev-parse HEAD` of the repository (read-only), plus '+dirty' when files changed."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "--no-optional-locks", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True).stdout.strip()
        return head + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def other_load() -> str:
    """Processes other than this one using noticeable CPU right now (ps), so a table says
    whether the machine was shared while it was measured."""
    try:
        out = subprocess.run(["ps", "-eo", "pid,pcpu,etime,args", "--sort=-pcpu"], capture_output=True,
                             text=True, check=True).stdout.splitlines()[1:]
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    mine = {os.getpid(), os.getppid()}
    busy = []
    for line in out:
        parts = line.split(None, 3)
        if len(parts) < 4 or int(parts[0]) in mine:
            continue
        if float(parts[1]) >= 20.0:
            busy.append(f"{parts[1]}% {parts[3][:80]}")
    return "; ".join(busy[:4]) or "idle"


def machine_info() -> dict:
    """What produced the numbers: CPU, cores, memory, versions, commit, date, load."""
    import numpy

    info = {
        "date_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "git_commit": git_commit(),
        "nproc": os.cpu_count(),
        "cpu_model": _cpu_model(),
        "memory_gb": _mem_total_gb(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "loadavg_1min": round(os.getloadavg()[0], 2),
        "other_busy_processes": other_load(),
        "training_done_marker": TRAIN_MARKER.exists(),
    }
    for name in ("torch", "onnxruntime", "cv2", "mediapipe"):
        try:
            module = __import__(name)
            info[name] = getattr(module, "__version__", "?")
        except Exception:  # noqa: BLE001  optional
            info[name] = "absent"
    return info


@dataclass
class Timing:
    """Seconds of repeated runs; `median` is what tables report."""

    runs: list[float] = field(default_factory=list)

    @property
    def median(self) -> float:
        return statistics.median(self.runs) if self.runs else float("nan")

    @property
    def spread(self) -> float:
        """(max - min) / median: how noisy the runs were."""
        return (max(self.runs) - min(self.runs)) / self.median if len(self.runs) > 1 else 0.0

    def to_dict(self) -> dict:
        return {"median_s": self.median, "runs_s": self.runs, "spread": round(self.spread, 3)}


def time_runs(fn: Callable[[], object], runs: int = 5, warmup: int = 1) -> Timing:
    """Call `fn` `warmup` times untimed, then `runs` times timed (perf_counter)."""
    for _ in range(warmup):
        fn()
    t = Timing()
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        t.runs.append(time.perf_counter() - t0)
    return t


@dataclass(frozen=True)
class ChildRun:
    """One child process: wall seconds, peak RSS (MB), CPU seconds, the last stdout line parsed
    as JSON (children report their own numbers that way), and an RSS trace
    `[(seconds since start, MB), ...]` when sampled.

    peak_rss_mb is the kernel's ru_maxrss from os.wait4 (what `/usr/bin/time -v` reports). It
    also counts the pages the child shared with this process between fork and exec, so keep the
    parent small (heavy work in children); with sampling, `peak_hwm_mb` is the child's own VmHWM
    (reset at exec) at the last sample, which misses at most the last sampling interval."""

    wall_s: float
    peak_rss_mb: float
    cpu_s: float
    returncode: int
    report: dict | None
    rss_trace: list[tuple[float, float]]
    stderr_tail: str
    peak_hwm_mb: float | None = None


def _status_mb(pid: int, field: str) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    return None


def run_child(cmd: Sequence[str], sample_every_s: float | None = None, env: dict | None = None,
              timeout_s: float | None = None, cwd: Path | None = None) -> ChildRun:
    """Run `cmd` (in `cwd`, default this one), measuring wall time and (via os.wait4) its peak
    RSS and CPU time; optionally sample its RSS and VmHWM every `sample_every_s` seconds (the
    process itself, not its children)."""
    full_env = dict(os.environ, **(env or {}))
    t0 = time.perf_counter()
    proc = subprocess.Popen(list(cmd), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=full_env, cwd=cwd)
    trace: list[tuple[float, float]] = []
    hwm: list[float] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(sample_every_s):
            mb = _status_mb(proc.pid, "VmRSS")
            peak = _status_mb(proc.pid, "VmHWM")
            if mb is not None:
                trace.append((round(time.perf_counter() - t0, 2), round(mb, 1)))
            if peak is not None:
                hwm.append(peak)

    sampler = threading.Thread(target=sample, daemon=True) if sample_every_s else None
    if sampler:
        sampler.start()
    out_chunks: list[str] = []
    err_chunks: list[str] = []
    readers = [threading.Thread(target=lambda s=s, c=c: c.append(s.read()), daemon=True)
               for s, c in ((proc.stdout, out_chunks), (proc.stderr, err_chunks))]
    for r in readers:
        r.start()
    deadline = None if timeout_s is None else t0 + timeout_s
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if deadline is not None and time.perf_counter() > deadline:
            proc.kill()
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    stop.set()
    if sampler:
        sampler.join()
    for r in readers:
        r.join()
    proc.returncode = os.waitstatus_to_exitcode(status)
    report = None
    for line in reversed("".join(out_chunks).strip().splitlines()):
        try:
            report = json.loads(line)
            break
        except json.JSONDecodeError:
            continue
    return ChildRun(wall_s=wall, peak_rss_mb=usage.ru_maxrss / 1024.0, cpu_s=usage.ru_utime + usage.ru_stime,
                    returncode=proc.returncode, report=report, rss_trace=trace,
                    stderr_tail="".join(err_chunks)[-2000:], peak_hwm_mb=max(hwm) if hwm else None)


def peak_rss_mb_self() -> float:
    """This process's peak RSS so far (VmHWM), MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def print_table(headers: Sequence[str], rows: Sequence[Sequence[object]], title: str | None = None) -> str:
    """Print (and return) a Markdown table, so it can be pasted into bench/RESULTS.md."""
    def cell(v: object) -> str:
        if isinstance(v, float):
            return f"{v:,.0f}" if abs(v) >= 1000 else (f"{v:.3g}" if abs(v) < 10 else f"{v:.1f}")
        return str(v)

    lines = ([f"### {title}", ""] if title else []) + [
        "| " + " | ".join(headers) + " |",
        "|" + "|".join("---" for _ in headers) + "|",
    ]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    text = "\n".join(lines)
    print(text + "\n", flush=True)
    return text


def write_json(path: Path | None, payload: dict) -> None:
    """Write `payload` (with indentation) atomically to `path`; nothing when path is None."""
    if path is None:
        return
    from model.atomic import write_text_atomic

    path = Path(path)
    payload = dict(payload, machine_end={"loadavg_1min": round(os.getloadavg()[0], 2),
                                         "other_busy_processes": other_load()})
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(payload, indent=2, default=str) + "\n")
    print(f"wrote {path}")


def default_weights() -> Path | None:
    """The shipped weights if present, else the default training run's last checkpoint, else
    None (callers then use a random-init network of the default size: same speed)."""
    for p in (REPO / "weights" / "motionet_default.pt", REPO / "runs" / "default" / "last.pt"):
        if p.is_file():
            return p
    return None


def command_line() -> str:
    """How this script was invoked, relative to the repository root (for RESULTS.md)."""
    script = Path(sys.argv[0]).resolve()
    shown = script.relative_to(REPO) if script.is_relative_to(REPO) else script
    return " ".join(["python", str(shown), *sys.argv[1:]])


def video_fps(path: Path) -> float:
    """The frame rate the video file declares (what "real time" is measured against)."""
    import cv2

    capture = cv2.VideoCapture(str(path))
    try:
        return float(capture.get(cv2.CAP_PROP_FPS)) or 30.0
    finally:
        capture.release()


def shift_right(frames, pixels: int) -> list:
    """Frames `(H, W, 3)` moved `pixels` px to the right, black on the left, same size
    (`--shift-x`: 241 puts the Sports2D man in the middle of the frame, across both tiles)."""
    import numpy as np

    if pixels <= 0:
        return list(frames)
    return [np.concatenate([np.zeros_like(f[:, :pixels]), f[:, :f.shape[1] - pixels]], axis=1) for f in frames]


def refine_config(changes: str):
    """`model.refine.RefineConfig()` with 'FIELD=VALUE,FIELD=VALUE' applied (empty: the defaults)."""
    import dataclasses

    from model.refine import RefineConfig

    known = {f.name: f.type for f in dataclasses.fields(RefineConfig)}
    values: dict[str, float] = {}
    for item in filter(None, changes.split(",")):
        key, _, value = item.partition("=")
        if key not in known:
            raise SystemExit(f"{changes!r}: {key!r} is not a RefineConfig field ({', '.join(known)})")
        values[key] = int(value) if known[key] in (int, "int") else float(value)
    return dataclasses.replace(RefineConfig(), **values)
