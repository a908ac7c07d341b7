"""Fit the detector-noise statistics (model/detector_noise.json) and measure layout offsets.

    python bench/fit_detector_noise.py [--shared ../shared] [--out model/detector_noise.json]
                                       [--no-write]

Data (from ../shared):
  (a) BlazePose (MediaPipe legacy Pose, model_complexity=1, video mode) on
      data/video/sports2d_demo.mp4. The video has several people and BlazePose follows one at a
      time; the main person is the best track of `link_tracks` (largest and most persistent:
      the person on the box). Frames between that track's first and last frame count; frames in
      that span where the person was not returned count as all joints missed. Confidence =
      landmark visibility.
  (b) OpenPose BODY_25 JSON data/openpose/motionet_example_0 (441 frames, one person).
Both are mapped to the 17 joints by detectors.layouts.to_skeleton17 (a derived joint's
confidence is the min of its sources'), then pooled with equal weight per source (each frame
weighted 1 / frames of its source), and fitted per joint by model.detector_noise.
fit_detector_noise (delta = fraction of zeros, (mu, sigma) = Gaussian MLE censored at 1).

It also prints the detector-vs-mocap proportions behind the constants in detectors/layouts.py
(mocap: rest pose of the training-split ASF skeletons, read with a minimal parser below).
"""

from __future__ import annotations

import argparse
import datetime
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from detectors import layouts as L  # noqa: E402
from detectors.openpose_json import link_tracks, read_openpose_raw, select_person  # noqa: E402
from model import detector_noise as DN  # noqa: E402
from model.atomic import write_text_atomic  # noqa: E402

VIDEO = "data/video/sports2d_demo.mp4"
OPENPOSE = "data/openpose/motionet_example_0"


# ------------------------------------------------------------------------------- detectors

def run_blazepose(video: Path) -> np.ndarray:
    """BlazePose landmarks `(T, 33, 3)`: px x, y and visibility; zeros where nobody was found."""
    import cv2
    import mediapipe as mp

    cap = cv2.VideoCapture(str(video))
    out = []
    with mp.solutions.pose.Pose(static_image_mode=False, model_complexity=1) as pose:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            h, w = frame.shape[:2]
            res = pose.process(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
            if res.pose_landmarks is None:
                out.append(np.zeros((33, 3)))
            else:
                out.append(np.array([[lm.x * w, lm.y * h, lm.visibility]
                                     for lm in res.pose_landmarks.landmark]))
    cap.release()
    return np.array(out)


def main_person_span(points: np.ndarray) -> tuple[np.ndarray, slice]:
    """Keep the best track of per-frame single detections `(T, K, 3)`; return it and its span."""
    frames = [[p] if np.any(p[:, 2] > 0) else [] for p in L.clean_points(points)]
    track = link_tracks(frames)[0]
    span = slice(min(track.members), max(track.members) + 1)
    kept = np.zeros_like(points)
    for t in track.members:
        kept[t] = points[t]
    return kept[span], span


# ------------------------------------------------------------------------------- mocap (ASF)

@dataclass(frozen=True)
class RestSkeleton:
    """Rest-pose points (m) of one ASF skeleton: bone name -> start and end positions."""

    start: dict[str, np.ndarray]
    end: dict[str, np.ndarray]


def read_asf_rest(path: Path) -> RestSkeleton:
    """Minimal ASF reader (bone directions, lengths, hierarchy) for measuring proportions only."""
    text = path.read_text(errors="replace")
    unit = float(re.search(r"length\s+(\S+)", text.split(":units")[1]).group(1))
    scale = 0.0254 / unit  # ASF lengths are inches / unit
    bones = {}
    for block in text.split(":bonedata")[1].split(":hierarchy")[0].split("begin")[1:]:
        name = re.search(r"name\s+(\S+)", block).group(1)
        direction = np.array(re.search(r"direction\s+(\S+)\s+(\S+)\s+(\S+)", block).groups(), float)
        length = float(re.search(r"length\s+(\S+)", block).group(1))
        bones[name] = direction * length * scale
    parent = {}
    for line in text.split(":hierarchy")[1].split("begin")[1].split("end")[0].strip().splitlines():
        head, *children = line.split()
        parent.update({c: head for c in children})
    start: dict[str, np.ndarray] = {}
    end: dict[str, np.ndarray] = {}

    def place(b: str) -> np.ndarray:
        if b not in end:
            start[b] = np.zeros(3) if parent[b] == "root" else place(parent[b])
            end[b] = start[b] + bones[b]
        return end[b]

    for b in bones:
        place(b)
    return RestSkeleton(start, end)


def mocap_proportions(shared: Path) -> dict[str, np.ndarray]:
    """Per-skeleton proportions of the training-split ASF skeletons (one value per skeleton)."""
    rows = []
    for asf in sorted((shared / "data/mocap/train").glob("*/*/*.asf")):
        r = read_asf_rest(asf)
        rh, lh = r.start["rfemur"], r.start["lfemur"]
        rs, ls = r.start["rhumerus"], r.start["lhumerus"]
        root, thorax = (rh + lh) / 2, (rs + ls) / 2
        torso = np.linalg.norm(thorax - root)
        up = (thorax - root) / torso
        thigh = (np.linalg.norm(r.end["rfemur"] - rh) + np.linalg.norm(r.end["lfemur"] - lh)) / 2
        shank = (np.linalg.norm(r.end["rtibia"] - r.start["rtibia"])
                 + np.linalg.norm(r.end["ltibia"] - r.start["ltibia"])) / 2
        rows.append({
            "hip_w/shoulder_w": np.linalg.norm(rh - lh) / np.linalg.norm(rs - ls),
            "torso/thigh": torso / thigh,
            "shoulder_w/shank": np.linalg.norm(rs - ls) / shank,
            "neck_height/torso": (r.start["head"] - thorax) @ up / torso,
            "head_height/torso": (r.end["head"] - thorax) @ up / torso,
        })
    return {k: np.array([row[k] for row in rows]) for k in rows[0]}


# ------------------------------------------------------------------------------- detector side

def detector_proportions(points: np.ndarray, layout: str, min_conf: float) -> dict[str, np.ndarray]:
    """Per-frame proportions over upright, straight-legged, arms-down frames of `(T, K, 3)`.

    Frames qualify when the needed keypoints (shoulders, hips, knees, ankles, wrists, both ears
    and eyes) have confidence >= min_conf, the torso is within 15 deg of vertical, both knees are
    straighter than 160 deg and both wrists are half a shank below their shoulders.
    """
    names = L.KEYPOINT_NAMES[layout]
    g = {n: points[:, names.index(n)] for n in names}
    mapped = L.to_skeleton17(points, layout)
    pelvis, thorax = mapped[:, 0], mapped[:, 8]  # root = the layout's pelvis point
    need = ["left_shoulder", "right_shoulder", "left_hip", "right_hip", "left_knee", "right_knee",
            "left_ankle", "right_ankle", "left_wrist", "right_wrist", "left_ear", "right_ear",
            "left_eye", "right_eye"]
    ok = np.min(np.stack([g[n][:, 2] for n in need]), axis=0) >= min_conf
    ok &= (pelvis[:, 2] > 0) & (thorax[:, 2] > 0)
    xy = {n: v[:, :2] for n, v in g.items()}
    dist = lambda a, b: np.linalg.norm(a - b, axis=-1)  # noqa: E731

    def angle(a, b, c):
        u, v = a - b, c - b
        cos = np.sum(u * v, -1) / np.maximum(dist(a, b) * dist(c, b), 1e-9)
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))

    torso_vec = thorax[:, :2] - pelvis[:, :2]
    torso = np.maximum(np.linalg.norm(torso_vec, axis=-1), 1e-9)
    up = torso_vec / torso[:, None]
    shank = (dist(xy["left_knee"], xy["left_ankle"]) + dist(xy["right_knee"], xy["right_ankle"])) / 2
    thigh = (dist(xy["left_hip"], xy["left_knee"]) + dist(xy["right_hip"], xy["right_knee"])) / 2
    tilt = np.degrees(np.arccos(np.clip(-up[:, 1], -1, 1)))  # image y points down
    knee = np.minimum(angle(xy["left_hip"], xy["left_knee"], xy["left_ankle"]),
                      angle(xy["right_hip"], xy["right_knee"], xy["right_ankle"]))
    arms_down = ((xy["left_wrist"][:, 1] > xy["left_shoulder"][:, 1] + 0.5 * shank)
                 & (xy["right_wrist"][:, 1] > xy["right_shoulder"][:, 1] + 0.5 * shank))
    ok &= (tilt < 15) & (knee > 160) & arms_down & (shank > 0) & (thigh > 0)
    xy = {n: v[ok] for n, v in xy.items()}
    thorax, torso, up, shank, thigh = thorax[ok], torso[ok], up[ok], shank[ok], thigh[ok]
    ears = (xy["left_ear"] + xy["right_ear"]) / 2
    eyes = (xy["left_eye"] + xy["right_eye"]) / 2
    height = lambda p: np.sum((p - thorax[:, :2]) * up, -1) / torso  # noqa: E731
    out = {
        "hip_w/shoulder_w": dist(xy["left_hip"], xy["right_hip"]) / dist(xy["left_shoulder"], xy["right_shoulder"]),
        "torso/thigh": torso / thigh,
        "shoulder_w/shank": dist(xy["left_shoulder"], xy["right_shoulder"]) / shank,
        "ear_height/torso": height(ears),
        "face_height/torso": height((ears + eyes) / 2),
    }
    return out


def measure_offsets(shared: Path, bp: np.ndarray, op: np.ndarray) -> dict[str, float]:
    """Print the proportion table and return the constants it implies."""
    mocap = mocap_proportions(shared)
    det = {"blazepose": detector_proportions(bp, "blazepose33", 0.5),
           "openpose": detector_proportions(op, "body25", 0.3)}
    print(f"mocap: {len(next(iter(mocap.values())))} training-split ASF skeletons; detector frames: "
          + ", ".join(f"{k} {len(next(iter(v.values())))}" for k, v in det.items()))
    print(f"{'quantity':22s} {'mocap med':>9s} {'(sd)':>6s} {'BlazePose':>9s} {'OpenPose':>9s}")
    keys = list(dict.fromkeys(list(mocap) + list(det["blazepose"])))
    med = {}
    for k in keys:
        m = mocap.get(k)
        row = [np.median(m) if m is not None else np.nan, np.std(m) if m is not None else np.nan]
        row += [np.median(det[d][k]) if k in det[d] else np.nan for d in det]
        med[k] = row
        print(f"{k:22s} " + " ".join(f"{v:9.3f}" if i != 1 else f"{v:6.3f}" for i, v in enumerate(row)))
    pooled = lambda k: (med[k][2] + med[k][3]) / 2  # noqa: E731
    implied = {
        "HIP_WIDTH_FACTOR": med["hip_w/shoulder_w"][0] / pooled("hip_w/shoulder_w"),
        "NECK_FROM_EARS": med["neck_height/torso"][0] / pooled("ear_height/torso"),
        "HEAD_FROM_FACE": med["head_height/torso"][0] / pooled("face_height/torso"),
    }
    for k, v in implied.items():
        print(f"implied {k} = {v:.3f} (layouts.py uses {getattr(L, k)})")
    return implied


# ------------------------------------------------------------------------------- noise fit

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shared", type=Path, default=REPO.parent / "shared")
    ap.add_argument("--out", type=Path, default=REPO / "model" / "detector_noise.json")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)

    bp_all = run_blazepose(args.shared / VIDEO)
    bp, span = main_person_span(bp_all)
    raw = read_openpose_raw(args.shared / OPENPOSE)
    op = select_person(raw.frames, L.LAYOUTS[raw.layout])
    print(f"BlazePose: {len(bp_all)} video frames, main person frames {span.start}-{span.stop - 1}; "
          f"OpenPose: {len(op)} frames ({raw.layout})")
    measure_offsets(args.shared, bp, op)

    sources = {"blazepose": L.to_skeleton17(bp, "blazepose33")[..., 2],
               "openpose": L.to_skeleton17(op, raw.layout)[..., 2]}
    conf = np.concatenate(list(sources.values()))
    weights = np.concatenate([np.full(len(c), 1.0 / len(c)) for c in sources.values()])
    per_source = {k: DN.fit_detector_noise(c) for k, c in sources.items()}
    how = (f"Fitted {datetime.date.today().isoformat()} by bench/fit_detector_noise.py: "
           f"(a) BlazePose (MediaPipe Pose, model_complexity=1, visibility) on {VIDEO}, main person, "
           f"frames {span.start}-{span.stop - 1} ({len(bp)} frames); (b) OpenPose BODY_25 {OPENPOSE} "
           f"({len(op)} frames); mapped to 17 joints by detectors.layouts (derived joint = min of "
           f"sources), pooled with equal weight per source; delta = fraction of zeros, (mu, sigma) = "
           f"Gaussian MLE censored at 1. beta_px is the project default, not fitted.")
    noise = DN.fit_detector_noise(conf, weights, beta_px=6.0, source=how)

    print(f"{'joint':15s} " + " ".join(f"{k[:9]:>9s} d/mu/sd   " for k in [*sources, "pooled"]))
    for j, name in enumerate(noise.to_dict()["joints"]):
        cells = [per_source[k] for k in sources] + [noise]
        print(f"{name:15s} " + " ".join(f"{n.delta[j]:.3f}/{n.mu[j]:.3f}/{n.sigma[j]:.3f}  " for n in cells))
    if not args.no_write:
        doc = noise.to_dict()
        doc["per_source"] = {k: {f: v.to_dict()[f] for f in ("delta", "mu", "sigma")}
                             for k, v in per_source.items()}
        doc["frames"] = {"blazepose": len(bp), "openpose": len(op)}
        write_text_atomic(args.out, json.dumps(doc, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
