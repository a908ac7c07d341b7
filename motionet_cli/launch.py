"""Run one command in several local worker processes for DistributedDataParallel training.

Written here instead of calling torchrun because the CLI's error contract has to hold: torchrun
prints its own multi-line failure report (with a traceback) when a worker exits non-zero, and
every worker would print the same one-line error. Here only rank 0 writes to the terminal; a
failure of another rank alone shows its last stderr line; when one worker fails the others are
stopped within seconds (they would otherwise wait in an all-reduce for gloo's 30-minute timeout).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence


def free_port() -> int:
    """A TCP port on the loopback interface that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def worker_env(rank: int, world: int, port: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """What `torch.distributed.init_process_group` reads (env:// rendezvous) for one worker,
    with one OpenMP thread per process."""
    env = dict(os.environ if base is None else base)
    env.update({"RANK": str(rank), "LOCAL_RANK": str(rank), "WORLD_SIZE": str(world),
                "LOCAL_WORLD_SIZE": str(world), "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port),
                "OMP_NUM_THREADS": "1"})
    return env


def _die_with_parent() -> None:
    """preexec_fn: have the kernel send SIGTERM to this worker when the launcher dies, even by
    SIGKILL, so no orphaned worker keeps training (Linux prctl; elsewhere a no-op)."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_workers(command: Sequence[str], processes: int, poll_s: float = 0.2) -> int:
    """Run `command` as ranks 0..processes-1 on this machine and return the exit status: 0 when
    all succeed, else the first failure's (rank 0's if it failed). Ctrl-C is passed on to every
    worker (so each can save its checkpoint), waited for, and re-raised; SIGTERM is passed on
    too (the workers stop at once; their last checkpoint stays) and gives status 143."""
    port = free_port()
    with tempfile.TemporaryDirectory(prefix="motionet-workers-") as tmp:
        logs = [open(os.path.join(tmp, f"rank{r}.log"), "w+", encoding="utf-8") for r in range(1, processes)]
        procs = [subprocess.Popen(list(command), env=worker_env(0, processes, port), preexec_fn=_die_with_parent)]
        procs += [subprocess.Popen(list(command), env=worker_env(r, processes, port), stdout=subprocess.DEVNULL,
                                   stderr=logs[r - 1], preexec_fn=_die_with_parent) for r in range(1, processes)]

        def forward_sigterm(signum, frame):
            for proc in procs:
                if proc.poll() is None:
                    proc.terminate()

        try:
            previous = signal.signal(signal.SIGTERM, forward_sigterm)
        except ValueError:  # not the main thread: leave SIGTERM alone
            previous = None
        try:
            failed = _wait_all(procs, poll_s)
        except KeyboardInterrupt:
            for proc in procs:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)  # a no-op for those the terminal already told
            for proc in procs:
                proc.wait()
            raise
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            for log in logs:
                log.close()
        if failed is None:
            return 0
        rank, code = failed
        code = code if code > 0 else 128 - code  # killed by signal N: the shell's 128 + N
        if rank > 0:
            with open(os.path.join(tmp, f"rank{rank}.log"), encoding="utf-8", errors="replace") as f:
                lines = [line for line in f.read().splitlines() if line.strip()]
            print(lines[-1] if lines else f"motionet: error: training process {rank} exited with status {code}",
                  file=sys.stderr)
        return code


def _wait_all(procs: list[subprocess.Popen], poll_s: float, grace_s: float = 5.0) -> tuple[int, int] | None:
    """Wait until every worker has exited. After the first failure the others get `grace_s` to
    exit on their own (a bad input fails every rank, and rank 0 then prints the error itself),
    then are stopped. Returns (rank, status) of the failure to report, or None."""
    deadline = None
    while any(p.poll() is None for p in procs):
        if deadline is None and any(p.poll() not in (None, 0) for p in procs):
            deadline = time.monotonic() + grace_s
        if deadline is not None and time.monotonic() > deadline:
            for p in procs:
                if p.poll() is None:
                    p.terminate()
            for p in procs:
                p.wait()
            break
        time.sleep(poll_s)
    codes = [p.returncode for p in procs]
    bad = [(r, c) for r, c in enumerate(codes) if c != 0]
    if not bad:
        return None
    # A worker stopped by us (SIGTERM, negative status) is not the cause; report the one that failed.
    causes = [(r, c) for r, c in bad if c > 0] or bad
    return causes[0]
