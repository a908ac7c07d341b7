"""motionet_cli.launch: local worker processes for distributed training, with the CLI's error
contract (one line, the failing worker's status, no worker left waiting)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from motionet_cli.launch import free_port, run_workers, worker_env


REPO = Path(__file__).resolve().parents[1]


def python(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def test_worker_env_is_what_torch_env_rendezvous_reads():
    env = worker_env(1, 3, 29512, base={"PATH": "/bin"})
    assert env == {"PATH": "/bin", "RANK": "1", "LOCAL_RANK": "1", "WORLD_SIZE": "3", "LOCAL_WORLD_SIZE": "3",
                   "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": "29512", "OMP_NUM_THREADS": "1"}
    assert 0 < free_port() < 65536


def test_every_rank_runs_once_with_its_own_rank(tmp_path):
    code = ("import os, pathlib; r = os.environ['RANK']; "
            f"pathlib.Path(r'{tmp_path}', 'rank' + r).write_text(os.environ['WORLD_SIZE'] + os.environ['MASTER_PORT'])")
    assert run_workers(python(code), 3, poll_s=0.01) == 0
    written = {p.name: p.read_text() for p in tmp_path.iterdir()}
    assert sorted(written) == ["rank0", "rank1", "rank2"]
    assert len(set(written.values())) == 1 and next(iter(written.values())).startswith("3")


def test_a_failing_rank_stops_the_others_and_its_last_error_line_is_shown(capsys):
    # Rank 0 would wait 60 s (as a worker blocked in an all-reduce would); rank 1 fails at once.
    code = ("import os, sys, time\n"
            "if os.environ['RANK'] == '1':\n"
            "    print('noise', file=sys.stderr); print('motionet: error: bad.bvh: no HIERARCHY', file=sys.stderr); sys.exit(2)\n"
            "time.sleep(60)\n")
    start = time.monotonic()
    status = run_workers(python(code), 2, poll_s=0.01)
    assert time.monotonic() - start < 20
    assert status == 2
    assert capsys.readouterr().err.strip().splitlines() == ["motionet: error: bad.bvh: no HIERARCHY"]


def test_rank_zero_failure_is_reported_by_rank_zero_alone(capfd):
    code = "import os, sys; print('motionet: error: rank ' + os.environ['RANK'], file=sys.stderr); sys.exit(3)"
    assert run_workers(python(code), 2, poll_s=0.01) == 3
    assert capfd.readouterr().err.strip().splitlines() == ["motionet: error: rank 0"]


def start_launcher(tmp_path) -> tuple[subprocess.Popen, list[int]]:
    """A launcher process running two workers that write their pids and then sleep for a minute."""
    worker = ("import os, pathlib, time; "
              f"pathlib.Path(r'{tmp_path}', 'pid' + os.environ['RANK']).write_text(str(os.getpid())); time.sleep(60)")
    launcher = ("import sys; from motionet_cli.launch import run_workers; "
                f"sys.exit(run_workers([sys.executable, '-c', {worker!r}], 2, poll_s=0.05))")
    proc = subprocess.Popen([sys.executable, "-c", launcher], cwd=REPO)
    deadline = time.monotonic() + 60
    while len(list(tmp_path.glob("pid*"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.2)  # the pid files are written; let the writes finish
    return proc, [int((tmp_path / f"pid{r}").read_text()) for r in range(2)]


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie still answers kill(0) until it is reaped; it is not running.
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (OSError, IndexError):
        return False


def wait_gone(pids: list[int], seconds: float = 20.0) -> bool:
    deadline = time.monotonic() + seconds
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return not any(alive(p) for p in pids)


def test_sigterm_to_the_launcher_stops_every_worker(tmp_path):
    proc, pids = start_launcher(tmp_path)
    assert all(alive(p) for p in pids)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 143
    assert wait_gone(pids)


def test_a_killed_launcher_leaves_no_worker_behind(tmp_path):
    proc, pids = start_launcher(tmp_path)
    proc.kill()  # SIGKILL: nothing runs in the launcher; the kernel tells the workers
    proc.wait(timeout=30)
    assert wait_gone(pids)
