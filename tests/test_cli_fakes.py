"""Small stand-ins for the heavy stages, shared by tests/test_cli*.py and tests/test_pipeline*.py
(this module holds no tests).

The fakes replace only what is slow or not shipped in a test checkout (network weights, video
decoding, MediaPipe); everything after them (post-processing, exporters, atomic writes) is the
real code.
"""

from __future__ import annotations

import json
import sys
import types
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.keypoints import Keypoints2D
from model import quaternion as Q
from model import skeleton as S
from model.motion import Motion

# A plausible adult skeleton (metres, order skeleton.BONE_NAMES).
BONES = np.array([0.10, 0.45, 0.42, 0.12, 0.25, 0.10, 0.15, 0.17, 0.29, 0.26])


class FakePredictor:
    """Returns a walking-in-place camera-frame Motion of kp.num_frames frames at kp.fps, with the
    skeleton at `height_m`; records its calls."""

    def __init__(self, raise_in_predict: BaseException | None = None):
        self.calls: list[dict] = []
        self.raise_in_predict = raise_in_predict

    def predict(self, kp: Keypoints2D, focal_px=None, height_m=1.75, progress=None, estimate_up=True,
                camera_tilt=None, scene_lines=None, pitch_from_lines=False, focal_from_scene=False) -> Motion:
        self.calls.append({"kp": kp, "frames": kp.num_frames, "focal_px": focal_px, "height_m": height_m, "fps": kp.fps,
                           "scene_lines": scene_lines, "pitch_from_lines": pitch_from_lines,
                           "focal_from_scene": focal_from_scene})
        if self.raise_in_predict is not None:
            raise self.raise_in_predict
        T = kp.num_frames
        bones = BONES * (height_m / S.stature(BONES))
        rot = np.tile(Q.np_qidentity(()), (T, S.NUM_JOINTS, 1))
        # Swing the hips a little so foot IK and world alignment have something to do.
        t = np.arange(T) / kp.fps
        angle = 0.3 * np.sin(2 * np.pi * t)
        for j, sign in ((S.JOINT_INDEX["right_hip"], 1.0), (S.JOINT_INDEX["left_hip"], -1.0)):
            rot[:, j, 0] = np.cos(0.5 * sign * angle)
            rot[:, j, 1] = np.sin(0.5 * sign * angle)
        root = np.stack([0.1 * t, np.full(T, 0.2), np.full(T, -4.0)], axis=-1)
        contacts = np.stack([(np.sin(2 * np.pi * t) > 0), (np.sin(2 * np.pi * t) <= 0)], axis=-1).astype(float)
        if progress is not None:
            progress(1, 1)
        return Motion(bones=bones, rotations=rot, root_positions=root, contacts=contacts, fps=float(kp.fps))


def fake_keypoints(T: int, fps: float = 30.0, size: tuple[int, int] = (640, 480), missing: int = 0) -> Keypoints2D:
    """A T-frame clip of a person standing mid-image; the last `missing` frames have no person."""
    pos = S.tpose_positions(BONES)  # (17, 3) metres, y up
    xy = np.stack([size[0] / 2 + 200 * pos[:, 0], size[1] / 2 - 200 * pos[:, 1]], axis=-1)
    pts = np.concatenate([np.tile(xy, (T, 1, 1)), np.full((T, S.NUM_JOINTS, 1), 0.9)], axis=-1)
    if missing:
        pts[T - missing :] = 0.0
    return Keypoints2D(points=pts, fps=fps, image_size=size, source="fake detector")


@dataclass(frozen=True)
class FakeVideoInfo:
    path: Path
    fps: float
    frame_count: int
    width: int
    height: int
    rotation_degrees: int = 0


def write_fake_video(path: Path, frames: int, recorded: dict | None = None) -> Path:
    """A file the fake video module accepts: a header line `FAKEVIDEO <frames>`. With
    `recorded` (QuickTime metadata name -> value, e.g. the focal length a phone records), the
    header sits in an MP4 `free` box after `ftyp`, and a movie whose video track holds those
    values follows, for the real `detectors.video_metadata` to read."""
    header = f"FAKEVIDEO {frames}\n".encode()
    if recorded is None:
        path.write_bytes(header)
        return path
    from mp4_boxes import box, mdta_meta, movie, trak

    path.write_bytes(movie(trak(b"vide", mdta_meta(recorded)), mdat=box(b"free", header)))
    return path


def install_fake_video_stack(monkeypatch, predictor: FakePredictor, on_frame: Callable[[int], None] | None = None) -> None:
    """Replace video decoding, the detector and the network weights with the fakes above.

    `on_frame(i)` runs as the detector consumes frame i (e.g. to raise KeyboardInterrupt).
    """
    from model.errors import InputError

    def open_video(path):
        path = Path(path)
        head = path.read_bytes()[:64]
        at = head.find(b"FAKEVIDEO")  # at the start, or in the `free` box of `write_fake_video(recorded=)`
        if at < 0:
            raise InputError("not a video file (no decodable video stream)", path)
        return FakeVideoInfo(path, 30.0, int(head[at:].split()[1]), 640, 480)

    def iter_frames(path):
        n = open_video(path).frame_count
        for _ in range(n):
            yield np.zeros((4, 4, 3), np.uint8)

    def read_frames_at(path, indices):  # blank frames: the scene has no edges
        info = open_video(path)
        for i in sorted({int(i) for i in indices if 0 <= int(i) < info.frame_count}):
            yield i, np.zeros((info.height, info.width, 3), np.uint8)

    class VideoFrames:  # detectors.video.VideoFrames: read afresh on each iteration
        def __init__(self, path, k=1):
            self.path = path

        def __iter__(self):
            return iter_frames(self.path)

    class Detector:
        made: list[dict] = []  # the make_detector arguments of every detector made
        rereadable: list[bool] = []  # per detect(_all) call: could its frames be read twice?

        def __init__(self, person):
            self.person = person

        def detect_all(self, frames, info, progress):
            """Two people: the fake keypoints, and a copy of them (BlazePoseDetector.detect_all)."""
            one = self.detect(frames, info, progress)
            return [one, fake_keypoints(one.num_frames, fps=info.fps, size=(info.width, info.height))]

        def detect(self, frames, info, progress):
            from detectors.stride import can_reread

            Detector.rereadable.append(can_reread(frames))
            n = 0
            for n, _ in enumerate(frames, start=1):
                if on_frame is not None:
                    on_frame(n - 1)
                progress(n)  # detectors.base.Detector: frames done so far
            return fake_keypoints(n, fps=info.fps, size=(info.width, info.height))

    def make_detector(name, model_path=None, person=None, max_people=None, parallel_frames=None, choose_every=None):
        Detector.made.append({"name": name, "person": person, "max_people": max_people,
                              "parallel_frames": parallel_frames, "choose_every": choose_every})
        return Detector(person)

    video_mod = types.ModuleType("detectors.video")
    video_mod.open_video = open_video
    video_mod.iter_frames = iter_frames
    video_mod.VideoFrames = VideoFrames
    video_mod.read_frames_at = read_frames_at
    base_mod = types.ModuleType("detectors.base")
    base_mod.make_detector = make_detector
    base_mod.made = Detector.made
    base_mod.rereadable = Detector.rereadable
    monkeypatch.setitem(sys.modules, "detectors.video", video_mod)
    monkeypatch.setitem(sys.modules, "detectors.base", base_mod)
    install_fake_predictor(monkeypatch, predictor)


def install_fake_predictor(monkeypatch, predictor: FakePredictor) -> None:
    import motionet_cli.pipeline as P

    monkeypatch.setattr(P, "load_predictor", lambda weights, refine=True, high_view=None: predictor)


def write_openpose_folder(folder: Path, frames: int, second_person: bool = False) -> Path:
    """OpenPose BODY_25 JSON, one `clip_<frame>_keypoints.json` per frame: one person about
    330 px tall around x = 320, and with `second_person` a half-size one around x = 560."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    # BODY_25 order: nose, neck, r shoulder/elbow/wrist, l shoulder/elbow/wrist, mid hip,
    # r hip/knee/ankle, l hip/knee/ankle, r eye, l eye, r ear, l ear, feet (6).
    base = np.array([
        [320, 100], [320, 140], [290, 140], [270, 190], [260, 240], [350, 140], [370, 190], [380, 240],
        [320, 250], [300, 250], [300, 330], [300, 410], [340, 250], [340, 330], [340, 410],
        [312, 92], [328, 92], [305, 96], [335, 96], [345, 425], [350, 425], [340, 420], [295, 425], [290, 425], [300, 420],
    ], dtype=float)
    for i in range(frames):
        xy = base + rng.normal(0, 1.0, base.shape)
        flat = np.concatenate([xy, np.full((25, 1), 0.8)], axis=1).ravel().round(3).tolist()
        people = [{"person_id": [-1], "pose_keypoints_2d": flat}]
        if second_person:
            small = np.concatenate([0.5 * (xy - 320) + [560, 200], np.full((25, 1), 0.8)], axis=1)
            people.append({"person_id": [-1], "pose_keypoints_2d": small.ravel().round(3).tolist()})
        doc = {"version": 1.3, "people": people}
        (folder / f"clip_{i:012d}_keypoints.json").write_text(json.dumps(doc))
    return folder


def make_tiny_weights(path: Path, seed: int = 0) -> Path:
    """A real motionet weights file of a tiny random network (the real loader and predictor run;
    the motion is meaningless but has the right shape)."""
    import torch

    from model import checkpoint as CK
    from model.network import MotioNet, NetworkConfig

    torch.manual_seed(seed)
    cfg = NetworkConfig(channels=16, stages=1, skeleton_layers=1, disc_channels=8)
    CK.export_weights({"model": MotioNet(cfg).state_dict(), "network_config": cfg.to_dict()}, path, half=False)
    return path
