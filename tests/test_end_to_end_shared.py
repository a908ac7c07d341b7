"""The main jobs on real footage with the shipped weights: the OpenPose example of the MotioNet
authors and the multi-person Sports2D clip. Checked with an independent BVH parser (bvhio)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from model import skeleton as S
from model.inference import DEFAULT_WEIGHTS
from test_export_bvh import bvhio_positions  # bvhio evaluates the file: not our own parser


def _run(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "motionet_cli.app", *args], capture_output=True, text=True, timeout=900)


def _check(bvh: Path, npz: Path, frames: int, upright_fraction: float) -> dict:
    pos = bvhio_positions(bvh, 100.0)  # default units: cm
    assert pos.shape[0] == frames  # one BVH frame per input frame
    idx = {n: i for i, n in enumerate(S.EXPORT_NAMES)}
    # bone lengths are constant in every frame (a rigid skeleton, not points)
    for j, p in enumerate(S.PARENTS):
        if p < 0:
            continue
        a, b = idx[S.EXPORT_NAMES[j]], idx[S.EXPORT_NAMES[p]]
        length = np.linalg.norm(pos[:, a] - pos[:, b], axis=-1)
        assert np.ptp(length) < 1e-3 * max(1.0, length.mean()), S.EXPORT_NAMES[j]
    head = pos[:, idx["Head"], 1]
    feet = np.maximum(pos[:, idx["LeftFoot"], 1], pos[:, idx["RightFoot"], 1])
    upright = np.mean(head > feet)
    assert upright >= upright_fraction
    data = np.load(npz)
    world = data["positions"]
    contact = data["contacts"] > 0.5
    ankle_height = S.ANKLE_HEIGHT_FRACTION * S.stature(data["bones"])
    feet_y = world[:, list(S.FEET), 1]
    if contact.any():
        # feet on the ground while in contact (ankle joint centre at its standing height)
        assert np.median(np.abs(feet_y[contact] - ankle_height)) < 0.03
    # Nothing sinks (`postprocess.sunk_feet`), read from the BVH: every stretch of frames with an
    # ankle more than 1 mm below its standing height goes deeper than 8 cm somewhere, so it is a
    # floor at another level (the flip off the shed), not a foot through this one.
    bvh_feet = pos[:, [idx[S.EXPORT_NAMES[j]] for j in S.FEET], 1]  # metres
    for k in range(2):
        below = np.concatenate([[False], bvh_feet[:, k] < ankle_height - 1e-3, [False]])
        edges = np.flatnonzero(np.diff(below.astype(int)))
        for start, end in zip(edges[::2], edges[1::2]):
            assert bvh_feet[start:end, k].min() < ankle_height - 0.08, (k, start, end)
    return {"upright": upright, "contact_frames": int(contact.sum()), "frames": frames}


@pytest.mark.slow
def test_openpose_example_to_bvh(shared_dir, tmp_path):
    if not DEFAULT_WEIGHTS.exists():
        pytest.skip("no shipped weights")
    folder = shared_dir / "data/openpose/motionet_example_0"
    bvh, npz = tmp_path / "ex.bvh", tmp_path / "ex.npz"
    proc = _run(["keypoints", str(folder), "-o", str(bvh), "-o", str(npz), "--fps", "30", "--height", "1.78", "--quiet"])
    assert proc.returncode == 0, proc.stderr
    frames = len(list(folder.glob("*_keypoints.json")))
    _check(bvh, npz, frames, upright_fraction=1.0)


@pytest.mark.slow
def test_sports2d_video_to_bvh(shared_dir, tmp_path):
    if not DEFAULT_WEIGHTS.exists():
        pytest.skip("no shipped weights")
    video = shared_dir / "data/video/sports2d_demo.mp4"
    bvh, npz = tmp_path / "s.bvh", tmp_path / "s.npz"
    proc = _run([str(video), "-o", str(bvh), "-o", str(npz), "--quiet"])
    assert proc.returncode == 0, proc.stderr
    # The default performer does a flip: a few frames are legitimately upside down.
    _check(bvh, npz, 230, upright_fraction=0.9)
