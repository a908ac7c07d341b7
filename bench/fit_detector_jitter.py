"""Fit a real detector's frame-to-frame jitter (model/detector_jitter.json) and compare it with
the simulated 2D the benchmarks use.

    python bench/fit_detector_jitter.py [--shared ../shared] [--cache cache/mocap] [--no-write]
                                        [--json bench/results/detector_jitter.json]

Real sources (from ../shared), each read as `motionet` reads it:
  (a) the shipped BlazePose detector (`detectors.blazepose.BlazePoseDetector`, the most
      prominent person) on data/video/sports2d_demo.mp4;
  (b) the OpenPose BODY_25 JSON data/openpose/motionet_example_0 (`read_openpose_dir`).
Simulated: the training subjects 02, bk, 01, dg (every third clip, the world bench's subset),
seen by the widened cameras with seed 2020, clean and with the paper's noise.

The statistic is `detector_jitter.second_difference_median` per joint (fraction of the body's
image height). The jitter is fitted from the real sources pooled with equal weight, with the
statistic of the paper's noisy 2D, which it is added to, taken out (`detector_jitter.fit_jitter`), and then checked: the
simulated noisy 2D with the fitted jitter added is measured again and printed beside the real.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from model import camera as C  # noqa: E402
from model import detector_jitter as DJ  # noqa: E402
from model import skeleton as S  # noqa: E402
from model.atomic import write_text_atomic  # noqa: E402
from model.library import MotionLibrary, build_library  # noqa: E402
from model.sampler import Sampler, SamplerConfig  # noqa: E402

VIDEO = "data/video/sports2d_demo.mp4"
OPENPOSE = "data/openpose/motionet_example_0"
SUBJECTS = ("02", "bk", "01", "dg")


def blazepose_statistic(video: Path) -> np.ndarray:
    """`second_difference_median` of the shipped detector's keypoints of the demo's main person."""
    from detectors.blazepose import BlazePoseDetector
    from detectors.video import VideoFrames, open_video

    kp = BlazePoseDetector().detect(VideoFrames(video), open_video(video))
    return DJ.second_difference_median(kp.points[..., :2], kp.points[..., 2])


def openpose_statistic(folder: Path) -> np.ndarray:
    """`second_difference_median` of the OpenPose example's main person."""
    from detectors.openpose_json import read_openpose_dir

    kp = read_openpose_dir(folder, fps=30.0)
    return DJ.second_difference_median(kp.points[..., :2], kp.points[..., 2])


def simulated_statistic(library: MotionLibrary, clean: bool, jitter: DJ.DetectorJitter | None = None) -> np.ndarray:
    """Median over clips of each clip's `second_difference_median` of the sampler's 2D."""
    cfg = SamplerConfig(own_skeleton_probability=1.0, bone_scale=(1.0, 1.0), mirror_probability=0.0,
                        camera=C.WIDE_CAMERAS, jitter=jitter)
    sampler = Sampler(library, cfg, seed=2020)
    rows = []
    for clip in library.clips:
        if clip.num_frames < 5:
            continue
        batch = sampler.sample_clip(clip, clean=clean)
        rows.append(DJ.second_difference_median(batch.uv[0].numpy(), batch.confidence[0].numpy()))
    return np.nanmedian(np.stack(rows), axis=0)


def per_mille(values: np.ndarray) -> dict:
    return {name: round(float(v) * 1000.0, 2) for name, v in zip(S.JOINT_NAMES, values)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default=str(REPO.parent / "shared"))
    ap.add_argument("--cache", default=str(REPO / "cache" / "mocap"))
    ap.add_argument("--no-write", action="store_true", help="print only; leave model/detector_jitter.json")
    ap.add_argument("--json", default=None, help="also write every statistic here")
    a = ap.parse_args()
    shared = Path(a.shared)
    real = {"blazepose": blazepose_statistic(shared / VIDEO), "openpose": openpose_statistic(shared / OPENPOSE)}
    lib = build_library([shared / "data/mocap/train"], cache_dir=Path(a.cache) if a.cache else None)
    lib = MotionLibrary(clips=tuple([c for c in lib.clips if c.subject in SUBJECTS][::3]))
    clean = simulated_statistic(lib, clean=True)
    noisy = simulated_statistic(lib, clean=False)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")
    jitter = DJ.fit_jitter(list(real.values()), noisy, source=(
        f"Fitted {stamp} by bench/fit_detector_jitter.py: white jitter whose second difference matches, per joint, "
        f"the mean of (a) the shipped BlazePose detector on {VIDEO} (main person) and (b) OpenPose BODY_25 {OPENPOSE}, "
        f"less in quadrature that of the paper's noisy 2D it is added to ({', '.join(SUBJECTS)}, every third clip, "
        f"widened cameras, seed 2020)."))
    shaken = simulated_statistic(lib, clean=False, jitter=jitter)
    rows = {**{f"real {k}": v for k, v in real.items()}, "simulated clean": clean, "simulated noisy (paper)": noisy,
            "simulated noisy + fitted jitter": shaken}
    print(f"median second difference, per mille of body height ({len(lib.clips)} mocap clips)")
    print(f"{'':34s} {'median':>7s} {'ankles':>13s} {'wrists':>13s} {'hips':>6s} {'head':>6s}")
    for name, v in rows.items():
        v = v * 1000.0
        print(f"{name:34s} {np.nanmedian(v):7.2f} {v[3]:6.2f} {v[6]:6.2f} {v[16]:6.2f} {v[13]:6.2f} {v[1]:6.2f} {v[10]:6.2f}")
    print("fitted sigma (per mille, per axis):", {k: v for k, v in per_mille(jitter.sigma).items()})
    if a.json:
        write_text_atomic(Path(a.json), json.dumps({k: per_mille(v) for k, v in rows.items()} | {
            "fitted_sigma": per_mille(jitter.sigma), "clips": len(lib.clips)}, indent=1) + "\n")
    if not a.no_write:
        DJ.save_jitter(jitter)
        print(f"wrote {DJ.DEFAULT_PATH}")


if __name__ == "__main__":
    main()
