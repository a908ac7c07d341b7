"""motionet_cli.launch: local worker processes for distributed training, with the CLI's error
contract (one line, the failing worker's status, no worker left waiting)."""

from __future__ import annotations

import sys
import time

from motionet_cli.launch import free_port, run_workers, worker_env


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
