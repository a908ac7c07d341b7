"""World up from the scene's vertical edges (`model.scene_lines`), against known geometry, and
what reading the edges costs.

1. Accuracy: random cameras of the widened range (pitch -20..60, roll +-15, 0.5-3 m high), each
   over one random scene (`model.synthetic_scene`: posts, wall edges, clutter), drawn into
   1280x720 frames and written to an MJPG video, then read by the shipped path
   (`detectors.scene_lines.find_line_segments`: OpenCV's LSD on 8 frames) and solved from a
   prior that is off by a gravity estimate's typical error (Gaussian, 5 degrees in pitch, 3 in
   roll). Reported: how often the edges answer, and the up, pitch and roll errors with the true
   focal length and with the focal length off by the ratios of `--focal-ratios` (what a
   default focal does to a phone's lens), plus how often the true pitch lies in the range the
   answer allows (`SceneVertical.pitch_range_deg`).
2. Cost: seconds of `find_line_segments` on a real video (`--video`, e.g. the Sports2D demo),
   several runs, with its frames sought in the file and with them kept during one reading, and
   of solving its edges for up and for the focal length (`model.scene_focal`).
Where the vertical edges answer, the focal length from the horizontal ones is scored too: how
often it is found, its error against the true one, and the pitch error with it.
3. Lens distortion (`--distortions`): the same kind of scenes drawn through lenses with radial
   distortion, each edge a curve, read with the true focal length. Like `motionet video`, every
   part first takes out the distortion the edges show (`model.lens_distortion`, shipped since
   RESULTS 25); `--raw-edges` reads them as found, the path before it.

    python bench/bench_scene_lines.py --cameras 100 --video ../shared/data/video/sports2d_demo.mp4 \\
        --json bench/results/scene_lines.json
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

import common  # noqa: E402,F401  (puts the repository on sys.path)
from common import _cpu_model as cpu_name  # noqa: E402
from detectors.scene_lines import find_line_segments  # noqa: E402
from model import camera as C  # noqa: E402
from model.gravity import angle_deg  # noqa: E402
from model.keypoints import Keypoints2D  # noqa: E402
from model.lens_distortion import straightened  # noqa: E402
from model.scene_focal import scene_focal  # noqa: E402
from model.scene_lines import scene_vertical  # noqa: E402
from model.synthetic_scene import SceneCamera, draw_scene, scene_segments, write_scene_video  # noqa: E402


def accuracy(cameras: int, ratios: list[float], seed: int, verticals: int, clutter: int,
             straighten: bool = True) -> dict:
    rng = np.random.default_rng(seed)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(cameras):
            cam = SceneCamera(rng.uniform(-20, 60), rng.uniform(-15, 15), rng.uniform(0, 360), rng.uniform(0.5, 3.0))
            segs = scene_segments(cam, rng, verticals=verticals, horizontals=12, clutter=clutter, noise_px=0.0)
            path = Path(tmp) / f"scene{i}.avi"
            write_scene_video(draw_scene(segs), path)
            kp = Keypoints2D(np.zeros((24, 17, 3)), 30.0, cam.image_size)
            found_edges = find_line_segments(path, kp)
            if straighten:
                found_edges, _ = straightened(found_edges)
            prior = C.up_from_pitch_roll(cam.pitch_deg + rng.normal(0, 5), cam.roll_deg + rng.normal(0, 3))
            row = {"pitch": cam.pitch_deg, "roll": cam.roll_deg}
            for ratio in [1.0] + ratios:
                # Read with a focal `ratio` times the true one.
                sv = scene_vertical(found_edges, cam.focal_px * ratio, prior)
                key = f"x{ratio:g}"
                if not sv.found:
                    row[key] = None
                    continue
                lo, hi = sv.pitch_range_deg()
                sf = scene_focal(found_edges, cam.focal_px * ratio, sv.up)
                row[key] = {"up": float(angle_deg(sv.up, cam.up())), "pitch": sv.pitch_deg - cam.pitch_deg,
                            "roll": sv.roll_deg - cam.roll_deg, "in_range": bool(lo <= cam.pitch_deg <= hi),
                            "focal": None if not sf.found else {
                                "ratio_error": sf.focal_px / cam.focal_px - 1.0,
                                "pitch": float(C.pitch_roll_deg(sf.up)[0]) - cam.pitch_deg,
                                "up": float(angle_deg(sf.up, cam.up()))}}
            rows.append(row)
    out = {}
    for key in [f"x{r:g}" for r in [1.0] + ratios]:
        ok = [r[key] for r in rows if r[key] is not None]
        up = np.array([o["up"] for o in ok])
        out[key] = {
            "answered": len(ok), "of": len(rows),
            "up_error_median_deg": float(np.median(up)) if ok else None,
            "up_error_p95_deg": float(np.percentile(up, 95)) if ok else None,
            "up_error_max_deg": float(up.max()) if ok else None,
            "pitch_error_median_deg": float(np.median(np.abs([o["pitch"] for o in ok]))) if ok else None,
            "roll_error_median_deg": float(np.median(np.abs([o["roll"] for o in ok]))) if ok else None,
            "roll_error_max_deg": float(np.max(np.abs([o["roll"] for o in ok]))) if ok else None,
            "true_pitch_in_range": float(np.mean([o["in_range"] for o in ok])) if ok else None,
        }
        # The focal length from the horizontal edges (`model.scene_focal`), where it was found.
        fo = [o["focal"] for o in ok if o["focal"] is not None]
        ratio_err = np.abs([f["ratio_error"] for f in fo])
        pitch_err = np.abs([f["pitch"] for f in fo])
        out[key]["focal"] = {
            "found": len(fo),
            "ratio_error_median": float(np.median(ratio_err)) if fo else None,
            "ratio_error_p95": float(np.percentile(ratio_err, 95)) if fo else None,
            "ratio_error_max": float(ratio_err.max()) if fo else None,
            "pitch_error_median_deg": float(np.median(pitch_err)) if fo else None,
            "pitch_error_max_deg": float(pitch_err.max()) if fo else None,
            "up_error_max_deg": float(np.max([f["up"] for f in fo])) if fo else None,
        }
    return out


def distortion(cameras: int, k1s: list[float], seed: int, verticals: int, clutter: int,
               straighten: bool = True) -> dict:
    """The same scenes drawn through lenses with radial distortion `k1s`
    (`lens_distortion.distort`; the true focal length, the prior off as in `accuracy`):
    how often up is settled, its error, how many answers are more than 2 degrees off, the focal
    length from the horizontal edges; with `straighten` (the shipped path), the edges are first
    straightened by the distortion they show (`lens_distortion.straightened`, RESULTS 24 and 25)."""
    rng = np.random.default_rng(seed)
    rows: dict[float, list[dict]] = {k1: [] for k1 in k1s}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(cameras):
            cam = SceneCamera(rng.uniform(-20, 60), rng.uniform(-15, 15), rng.uniform(0, 360), rng.uniform(0.5, 3.0))
            segs = scene_segments(cam, rng, verticals=verticals, horizontals=12, clutter=clutter, noise_px=0.0)
            prior = C.up_from_pitch_roll(cam.pitch_deg + rng.normal(0, 5), cam.roll_deg + rng.normal(0, 3))
            for k1 in k1s:
                path = Path(tmp) / f"scene{i}_{k1:g}.avi"
                write_scene_video(draw_scene(segs, distortion_k1=k1), path)
                found = find_line_segments(path, Keypoints2D(np.zeros((24, 17, 3)), 30.0, cam.image_size))
                if straighten:
                    found, lens = straightened(found)
                sv = scene_vertical(found, cam.focal_px, prior)
                row: dict = {"k1": lens.k1 if straighten else 0.0}
                if sv.found:
                    row.update(up=float(angle_deg(sv.up, cam.up())), roll=abs(sv.roll_deg - cam.roll_deg))
                    sf = scene_focal(found, cam.focal_px, sv.up)
                    if sf.found:
                        row["focal"] = abs(sf.focal_px / cam.focal_px - 1.0)
                rows[k1].append(row)
    out = {}
    for k1, got in rows.items():
        up = np.array([r["up"] for r in got if "up" in r])
        roll = np.array([r["roll"] for r in got if "up" in r])
        focal = np.array([r["focal"] for r in got if "focal" in r])
        k1_found = np.array([r["k1"] for r in got])
        out[f"k1={k1:g}"] = {
            "answered": int(up.size), "of": len(got),
            "up_error_median_deg": float(np.median(up)) if up.size else None,
            "up_error_p95_deg": float(np.percentile(up, 95)) if up.size else None,
            "up_error_max_deg": float(up.max()) if up.size else None,
            "answers_over_2deg": int(np.sum(up > 2.0)),
            "roll_error_max_deg": float(roll.max()) if up.size else None,
            "focal_found": int(focal.size),
            "focal_error_median": float(np.median(focal)) if focal.size else None,
            "focal_error_max": float(focal.max()) if focal.size else None,
            "k1_found_median": float(np.median(k1_found)), "k1_found_nonzero": int(np.sum(k1_found != 0.0)),
        }
    return out


def cost(video: Path, runs: int) -> dict:
    """Seconds of `find_line_segments` on `video`: seeking its 8 frames in the file (as for
    `--choose-first` and `--person all`), and from frames a `FrameKeeper` kept while the video was
    read once (the default path; the keeping itself is timed apart)."""
    from detectors.scene_lines import FrameKeeper, frame_indices
    from detectors.video import iter_frames, open_video

    info = open_video(video)
    kp = Keypoints2D(np.zeros((info.frame_count, 17, 3)), info.fps, (info.width, info.height))
    seek, kept_s, keep_s, count = [], [], [], 0
    for _ in range(runs):
        t0 = time.perf_counter()
        count = find_line_segments(video, kp).count
        seek.append(time.perf_counter() - t0)
        plain_t = time.perf_counter()
        for _frame in iter_frames(video):
            pass
        plain = time.perf_counter() - plain_t
        keeper = FrameKeeper(iter_frames(video), frame_indices(info.frame_count))
        t1 = time.perf_counter()
        for _frame in keeper:
            pass
        keep_s.append(time.perf_counter() - t1 - plain)
        t2 = time.perf_counter()
        find_line_segments(video, kp, kept=keeper.kept)
        kept_s.append(time.perf_counter() - t2)
    # The solving, from the edges found: the lens distortion, the vertical vanishing point, then
    # the focal length.
    edges = find_line_segments(video, kp)
    focal = C.default_focal_px((info.width, info.height))
    solve_v, solve_f, solve_d = [], [], []
    for _ in range(runs):
        t5 = time.perf_counter()
        straight, lens = straightened(edges)
        solve_d.append(time.perf_counter() - t5)
        t3 = time.perf_counter()
        sv = scene_vertical(straight, focal, np.array([0.0, 1.0, 0.0]))
        solve_v.append(time.perf_counter() - t3)
        t4 = time.perf_counter()
        sf = scene_focal(straight, focal, sv.up) if sv.found else None
        solve_f.append(time.perf_counter() - t4)
    solved = {"distortion_seconds": [round(x, 3) for x in solve_d], "distortion_k1": lens.k1, "chains": lens.chains,
              "vertical_seconds": [round(x, 3) for x in solve_v], "focal_seconds": [round(x, 3) for x in solve_f],
              "vertical": sv.summary(), "focal": None if sf is None else sf.summary()}
    return {"video": str(video), "size": [info.width, info.height], "edges": count, "solve": solved,
            "seek_seconds": [round(s, 3) for s in seek], "seek_median_s": round(float(np.median(seek)), 3),
            "kept_seconds": [round(s, 3) for s in kept_s], "kept_median_s": round(float(np.median(kept_s)), 3),
            "keeping_extra_seconds": [round(s, 3) for s in keep_s]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cameras", type=int, default=100)
    ap.add_argument("--focal-ratios", default="0.8,1.25,1.59",
                    help="assumed focal / true focal, comma-separated (1.59: a phone's 0.63-diagonal lens read with the default)")
    ap.add_argument("--distortions", default=None,
                    help="radial distortion k1 values (e.g. 0,-0.02,-0.05,-0.1,0.05): score the edges through such lenses")
    ap.add_argument("--distortion-cameras", type=int, default=50)
    ap.add_argument("--raw-edges", action="store_true",
                    help="read the edges as found, without taking out the distortion they show (the path before RESULTS 25)")
    ap.add_argument("--verticals", type=int, default=12)
    ap.add_argument("--clutter", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--video", type=Path, default=None)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    results = {"cpu": cpu_name(), "cameras": a.cameras, "verticals": a.verticals,
               "clutter": a.clutter,
               "straightened": not a.raw_edges,
               "accuracy": accuracy(a.cameras, [float(r) for r in a.focal_ratios.split(",")], a.seed, a.verticals,
                                    a.clutter, straighten=not a.raw_edges)}
    if a.distortions:
        results["distortion"] = distortion(a.distortion_cameras, [float(k) for k in a.distortions.split(",")], a.seed,
                                           a.verticals, a.clutter, straighten=not a.raw_edges)
    if a.video is not None:
        results["cost"] = cost(a.video, a.runs)
    print(json.dumps(results, indent=1))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
