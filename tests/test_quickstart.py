"""The README's quick start, as a new user meets it: a plain `git clone` with no `../shared`
beside it, then the README's own run command (parsed from README.md, so the two cannot drift).

What is and is not the user's path: the clone is a real `git clone` of this checkout's
committed HEAD into a temporary folder, so only tracked files are there (the demo clip
included, the weights, no `../shared`); the command runs the real CLI, BlazePose and the
network on the shipped clip. It reuses this test run's Python environment instead of the
README's `python3 -m venv .venv && pip install -e .` (a fresh install downloads about 1 GB);
PYTHONPATH points at the clone, so the clone's code and files are the ones used.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import bvhio
import pytest

from model import skeleton as S

REPO = Path(__file__).resolve().parents[1]


def quick_start_commands(readme: str) -> list[str]:
    """The shell commands of the first code block under '## Quick start', split at `&&`."""
    section = readme.split("## Quick start", 1)[1]
    block = re.search(r"```[^\n]*\n(.*?)```", section, flags=re.S)
    assert block is not None, "no code block under ## Quick start"
    return [part.strip() for part in block.group(1).strip().split("&&")]


def test_quick_start_command_uses_a_file_in_the_repository():
    """Cheap check that runs everywhere: the README's run command names a tracked file."""
    run_cmd = next(c for c in quick_start_commands((REPO / "README.md").read_text()) if c.startswith("motionet "))
    args = shlex.split(run_cmd)
    clip = args[1]
    assert not clip.startswith(".."), "the quick start must not need anything outside the clone"
    tracked = subprocess.run(["git", "ls-files", "--error-unmatch", clip], cwd=REPO, capture_output=True, text=True)
    if tracked.returncode == 128 and "not a git repository" in tracked.stderr:
        pytest.skip("not a git checkout")
    assert tracked.returncode == 0, f"{clip} is not tracked by git: {tracked.stderr.strip()}"
    assert (REPO / clip).stat().st_size < 2_000_000
    assert (REPO / clip).with_name("LICENSE-sports2d.txt").is_file()


@pytest.mark.slow
def test_readme_quick_start_runs_in_a_plain_clone(tmp_path):
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    clone = tmp_path / "motionet"
    subprocess.run(["git", "clone", "--quiet", str(REPO), str(clone)], check=True, capture_output=True)
    assert not (clone.parent / "shared").exists()  # nothing of ../shared beside the clone

    commands = quick_start_commands((clone / "README.md").read_text())
    assert any(c.startswith("pip install -e .") for c in commands)  # the install step is the README's
    run_cmd = next(c for c in commands if c.startswith("motionet "))
    args = shlex.split(run_cmd)[1:]
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST")}
    env["PYTHONPATH"] = str(clone)
    env["COLUMNS"] = "250"  # rich would fold the summary at 80 columns
    proc = subprocess.run([sys.executable, "-m", "motionet_cli.app", *args], cwd=clone, env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]

    out = clone / args[args.index("-o") + 1]
    bvh = bvhio.readAsBvh(str(out))
    assert bvh.FrameCount == 230  # every frame of the 7.7 s, 30 fps demo clip
    assert bvh.FrameTime == pytest.approx(1 / 30, abs=1e-6)
    root = bvhio.readAsHierarchy(str(out))
    assert {j.Name for j, _, _ in root.layout()} == set(S.EXPORT_NAMES)
    # The pipeline picked one of the several people and followed them through most of the clip
    # (217 of 230 frames when this clip was made; 216 from the original, uncompressed video).
    found = re.search(r"found in (\d+)/230 frames", proc.stdout)
    assert found is not None, proc.stdout
    assert int(found.group(1)) >= 180, proc.stdout
