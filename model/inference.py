"""Inference: `Keypoints2D` -> camera-frame `Motion` with the shipped (or given) weights.

Long inputs run in overlapping windows that overlap by more than the receptive fields and keep
only each window's interior: E_S max-pools its features over all windows (one skeleton for the
whole clip), then E_Q runs window by window with that skeleton. The result equals a single pass
over the whole clip (no seams) while memory stays bounded.

After the network (and its mirrored twin) the clip is fitted to its own 2D keypoints
(`model.refine`, on by default, `refine=None` to skip): a test-time optimisation of rotations,
root depth and bone proportions that starts from, and is held near, the network's answer.

Backends: the two convolutional graphs (E_S body, E_Q) run in torch (the default) or, through
`model.onnx_backend`, in onnxruntime (same windows, same numbers to 1e-4); `backend=` or
`MOTIONET_BACKEND=torch|onnx|auto` chooses. On 2 CPU cores this windowed pass runs as fast in
torch as in onnxruntime (0.8-1.25x across runs) while importing onnxruntime and creating its
sessions costs ~0.15 s (plus a 1.5 s export per new set of weights), repaid at best beyond
~170,000 frames (bench/RESULTS.md). So torch is the default, and "auto" switches to
onnxruntime from ONNX_MIN_FRAMES model frames on (staying on torch if onnxruntime is unusable).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from . import camera as C
from . import checkpoint as CK
from . import skeleton as S
from .errors import InputError
from .contact_net import DEFAULT_CONTACT_WEIGHTS, ContactNet, estimate_contacts, load_contacts
from .camera_tilt import CameraTilt
from .gravity import (DEFAULT_GRAVITY_WEIGHTS, GravityEstimate, GravityNet, estimate_gravity, load_gravity,
                      with_known_tilt, with_scene_vertical)
from .preprocess import mirror_up, with_mirror_image
from .keypoint_smoothing import SMOOTH_ABOVE, WINDOW_FRAMES, smooth_if_shaky
from .keypoints import Keypoints2D
from .kinematics import expand_rotations
from .library import MODEL_FPS
from .motion import Motion, transform_motion
from .quaternion import np_qcontinuous
from .network import MotioNet, fold_batch_norm, receptive_field
from . import depth_mirror as DM
from .depth_mirror import MirrorSettings
from .refine import RefineConfig, RefinedMotion, camera_joints, frame_residuals, refine_to_keypoints
from .lens_distortion import LensDistortion, straightened, undistort
from .scene_focal import SceneFocal, scene_focal
from .scene_lines import LineSegments, SceneVertical, scene_vertical
from .view_experts import (DEFAULT_HIGH_VIEW_WEIGHTS, DEFAULT_NETWORK, HIGH_VIEW_NETWORK, HighViewNetwork,
                           load_high_view, network_for_pitch)

DEFAULT_HEIGHT_M = 1.75
DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "weights" / "motionet_default.pt"
WINDOW = 2048  # frames per E_Q pass
# Keypoints beyond this many focal lengths from the image centre (89.4 degrees off-axis) are
# treated as missing: no camera images them, and such values overflow float32 features.
MAX_NORMALISED = 100.0
MAX_MODEL_FRAMES = 1_000_000  # ~9 h at MODEL_FPS; a bad --fps must not allocate without bound
BACKENDS = ("auto", "torch", "onnx")
BACKEND_ENV = "MOTIONET_BACKEND"
DEFAULT_BACKEND = "torch"
ONNX_MIN_FRAMES = 170_000  # "auto": onnxruntime from here on (break-even, bench/RESULTS.md)


def resample_to_times(x: np.ndarray, src_fps: float, num_out: int, dst_fps: float) -> np.ndarray:
    """Linear resampling of `(T, ...)` at `num_out` frames of `dst_fps` (clamped at the ends)."""
    T = x.shape[0]
    t = np.clip(np.arange(num_out) * src_fps / dst_fps, 0, T - 1)
    i0 = np.floor(t).astype(int)
    i1 = np.clip(i0 + 1, 0, T - 1)
    a = (t - i0).reshape((-1,) + (1,) * (x.ndim - 1))
    return x[i0] * (1 - a) + x[i1] * a


def resample_quaternions(q: np.ndarray, src_fps: float, num_out: int, dst_fps: float) -> np.ndarray:
    """Normalised linear interpolation of continuous quaternions `(T, J, 4)` (nlerp: for the small
    steps between video frames it matches slerp to well under 0.1 degrees)."""
    q = np_qcontinuous(q, axis=0)
    out = resample_to_times(q, src_fps, num_out, dst_fps)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def average_with_mirrored(direct: tuple, mirrored: tuple) -> tuple:
    """Average network outputs `(bones, quats, depth, contacts)` with those for the mirrored
    input, mapped back: rotated joints swapped with their partners and (w, x, y, z) ->
    (w, x, -y, -z), contacts (right, left) swapped. Quaternions are sign-aligned, then
    averaged and renormalised (for two nearby rotations this is their midpoint to well
    under a degree)."""
    bones_a, quats_a, depth_a, contacts_a = direct
    bones_b, quats_b, depth_b, contacts_b = mirrored
    back = quats_b[:, list(S.ROTATED_MIRROR)] * S.MIRROR_QUATERNION_SIGNS
    back = np.where(np.sum(back * quats_a, axis=-1, keepdims=True) < 0, -back, back)
    quats = quats_a + back
    quats /= np.maximum(np.linalg.norm(quats, axis=-1, keepdims=True), 1e-12)
    return (0.5 * (bones_a + bones_b), quats, 0.5 * (depth_a + depth_b), 0.5 * (contacts_a + contacts_b[:, ::-1]))


DEFAULT_CONTACT_THRESHOLD = 0.5


def shift_contact_threshold(p: np.ndarray, threshold: float) -> np.ndarray:
    """Contact probabilities `(T, 2)` shifted in logit space so that `threshold` maps to 0.5:
    sigmoid(logit(p) - logit(threshold)), the correction for a different share of contacts
    than the training clips had (a prior shift). Order is kept; 0.5 returns `p` unchanged."""
    if threshold == 0.5:
        return p
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"contact threshold must lie strictly between 0 and 1, got {threshold}")
    q = np.clip(p, 1e-7, 1 - 1e-7)
    shift = np.log(threshold / (1 - threshold))
    return 1.0 / (1.0 + np.exp(-(np.log(q / (1 - q)) - shift)))


def _window_starts(frames: int) -> list[int]:
    """First frame of each E_Q window (at least one window, even for an empty clip)."""
    return list(range(0, frames, WINDOW)) or [0]


# Roll the virtual camera of `Predictor.level_roll` leaves alone: twice the spread of the
# training cameras' roll (`camera.CameraRanges.roll_std`, 4 degrees).
LEVEL_ROLL_KEEP_DEG = 8.0


class Predictor:
    """A loaded network plus what inference needs to know about it."""

    def __init__(self, net: MotioNet, source: str = "", metadata: dict | None = None,
                 backend: str | None = None, flip_average: bool = True,
                 refine: RefineConfig | None = RefineConfig(), gravity: GravityNet | None = None,
                 contact_net: ContactNet | None = None, high_view: HighViewNetwork | None = None):
        """backend: "torch", "onnx" or "auto"; None reads $MOTIONET_BACKEND (default "torch").
        flip_average: also run the mirrored clip and average (see `predict_normalised`).
        refine: fit the outputs to the input 2D (`model.refine`); None = network outputs only.
        gravity: a `model.gravity` network; `predict` then estimates each clip's world up
        (`last_gravity`), which world alignment uses when the feet give no floor.
        contact_net: a `model.contact_net` network; its contact probabilities then replace those
        of E_Q's head.
        high_view: a second MotioNet for clips whose estimated camera pitch lies above its
        threshold (`model.view_experts`); needs `gravity`. `last_network` names the one used."""
        self.net = net.eval()
        self.high_view = high_view
        self.last_network = DEFAULT_NETWORK
        self.gravity = gravity
        self.contact_net = contact_net
        # The probability that counts as a contact; every later step reads p > 0.5, so the
        # probabilities are shifted in logit space to put this value at 0.5 (0.5: as trained).
        # A weights file may name its own (`metadata["contact_threshold"]`): the shipped ones,
        # whose contact outputs were refitted to today's labels, pin only what they claim at
        # 0.7, which kept the pose that foot IK changes (bench/RESULTS.md section 20d).
        self.contact_threshold = float((metadata or {}).get("contact_threshold", DEFAULT_CONTACT_THRESHOLD))
        # Run MotioNet in a virtual camera that looks at the performer (the gravity network
        # always does). Off by default: on the validation subjects with the widened cameras it
        # measured no gain in torso lean (19.4 against 19.2 degrees) and 2 mm more P-MPJPE
        # (bench/bench_world.py, variant "virtual").
        self.rectify = False
        # Runs of frames read as their depth mirror when it stands more upright (model.depth_mirror);
        # None: off.
        self.depth_mirror: MirrorSettings | None = MirrorSettings()
        self.last_depth_mirror: list[tuple[int, int]] = []
        # Run MotioNet in a virtual camera turned about its optical axis so that the gravity
        # estimate's roll is at most `level_roll_keep_deg` (`camera.roll_levelling_turn`):
        # MotioNet was trained with a roll of ~4 degrees, and a camera rolled further shows an
        # upright body as a leaning one. Needs a gravity network; the result is turned back
        # into the real camera. keep 8 = twice the training roll's spread. Off by default: on
        # training subjects it lowered the torso lean in three runs of four and missed the
        # fourth by 0.001 degrees (bench/RESULTS.md section 17b; taking all the roll out: 0.5
        # degrees lower on CMU 02 + HDM05 bk, 0.03 higher on CMU 01 + HDM05 dg). With the
        # high-view network beside it, it again missed one run of four, by 0.006 (section 18).
        self.level_roll = False
        self.level_roll_keep_deg = LEVEL_ROLL_KEEP_DEG
        self.last_gravity: GravityEstimate | None = None  # the latest clip's, camera frame
        self.last_scene_vertical: SceneVertical | None = None  # what the scene's edges said, when given
        self.last_scene_focal: SceneFocal | None = None  # what their horizontal ones said of the focal length
        self.last_lens: LensDistortion | None = None  # the lens distortion their bent ones showed
        self.last_focal_px = float("nan")  # the focal length the latest clip was read with
        self.flip_average = flip_average
        self.refine = refine
        # Frames (at MODEL_FPS) of the Savitzky-Golay filter the model inputs get before any
        # network or the 2D fit reads them (`keypoint_smoothing`); 0 or 1: off.
        self.keypoint_window = WINDOW_FRAMES
        self.smooth_above = SMOOTH_ABOVE
        # The latest clip's model inputs: how much they shook (None: not measurable) and
        # whether they were smoothed (`keypoint_smoothing.smooth_if_shaky`).
        self.last_keypoint_jitter: float | None = None
        self.last_smoothed = False
        self.last_refinement: RefinedMotion | None = None  # what the latest clip's fit did
        self.source = source
        self.metadata = metadata or {}
        chosen = (backend or os.environ.get(BACKEND_ENV) or DEFAULT_BACKEND).strip().lower()
        if chosen not in BACKENDS:
            raise InputError(f"unknown network backend {chosen!r} (backend / ${BACKEND_ENV}); "
                             f"choose one of: {', '.join(BACKENDS)}")
        self.backend = chosen
        self.last_backend = ""  # what the latest predict_normalised ran on: "torch" or "onnx"
        self._onnx: dict[int, object] = {}  # id(network) -> its onnxruntime backend
        self._onnx_error: dict[int, Exception] = {}

    def _onnx_for(self, frames: int, net: MotioNet):
        """The onnxruntime backend of `net` when this clip should use it, else None (torch)."""
        if self.backend == "torch" or (self.backend == "auto" and frames < ONNX_MIN_FRAMES):
            return None
        key = id(net)
        if key not in self._onnx and key not in self._onnx_error:
            try:
                from .onnx_backend import load_backend

                self._onnx[key] = load_backend(net)
            except Exception as exc:  # noqa: BLE001  no onnxruntime, export or check failed
                self._onnx_error[key] = exc
        if key not in self._onnx and self.backend == "onnx":
            error = self._onnx_error[key]
            raise RuntimeError(f"the onnx backend is unavailable: {error}") from error
        return self._onnx.get(key)

    def network_for(self, uv: np.ndarray, confidence: np.ndarray,
                    gravity: GravityEstimate | None = None) -> MotioNet:
        """The network that runs this clip (`model.view_experts.network_for_pitch`), and its name
        in `last_network`. gravity: the clip's estimate in the real camera; None estimates it
        from uv `(T, 17, 2)` and confidence `(T, 17)` (real camera, MODEL_FPS) when a high-view
        network is loaded."""
        if self.high_view is not None and gravity is None and self.gravity is not None:
            gravity = estimate_gravity(self.gravity, uv, confidence)
        self.last_network = network_for_pitch(None if gravity is None else gravity.pitch_deg, self.high_view)
        return self.high_view.net if self.last_network == HIGH_VIEW_NETWORK else self.net

    def predict_normalised(self, uv: np.ndarray, confidence: np.ndarray,
                           progress: Callable[[int, int], None] | None = None,
                           gravity: GravityEstimate | None = None, view_up: np.ndarray | None = None):
        """Raw network outputs for one clip at MODEL_FPS: uv `(T, 17, 2)` normalised image
        coordinates, confidence `(T, 17)` -> bones `(10,)` units, quats `(T, 12, 4)`,
        depth `(T,)` units, contact probabilities `(T, 2)`. The network is chosen by
        `network_for` (gravity: the clip's estimate, if already made).

        With `flip_average` the clip is also run mirrored (u -> -u, left and right swapped) and
        the mirrored-back outputs are averaged with the direct ones: the network was trained on
        both, and the average cancels part of its left/right-asymmetric error (test-time flip
        augmentation, as in VideoPose3D). Both run as one batch of two clips.

        A network that reads the camera's up (feature version 3) is handed `view_up (3,)`, world
        up in the frame of the camera that `uv` belongs to, or else the gravity estimate's up
        (the real camera's).

        With `refine` the result is then fitted to `uv` (`model.refine.refine_to_keypoints`);
        progress counts the network's windows and then the fit's iterations."""
        if gravity is None and view_up is None and self.gravity is not None and self.net.reads_gravity:
            gravity = estimate_gravity(self.gravity, uv, confidence)
        net = self.network_for(uv, confidence, gravity)
        up = None
        if net.reads_gravity:
            if view_up is None and gravity is None:
                raise InputError("this network reads the camera's up, and no gravity network is installed")
            up = np.asarray(gravity.up if view_up is None else view_up, dtype=np.float64)
        fit = self.refine is not None and self.refine.iterations > 0
        steps = len(_window_starts(uv.shape[0]))
        total = steps + (self.refine.iterations if fit else 0)
        net_progress = (lambda done, _n: progress(done, total)) if progress else None
        if not self.flip_average:
            ups = None if up is None else up[None]
            outputs = tuple(a[0] for a in self._predict_batch(uv[None], confidence[None], net, net_progress, ups))
        else:  # one batch of two clips: the direct one and its mirror image
            ups = None if up is None else np.stack([up, mirror_up(up)])
            out = self._predict_batch(*with_mirror_image(uv, confidence), net, net_progress, ups)
            outputs = average_with_mirrored(tuple(a[0] for a in out), tuple(a[1] for a in out))
        self.last_refinement = None
        if not fit:
            return outputs
        bones, quats, depth, contacts = outputs
        fit_progress = (lambda done, _n: progress(steps + done, total)) if progress else None
        with torch.enable_grad():
            refined = refine_to_keypoints(bones, quats, depth, uv, confidence, self.refine, fit_progress)
        up = view_up if view_up is not None else None if gravity is None else gravity.up
        if self.depth_mirror is not None and up is not None:
            refined = self._read_depth_mirror((bones, quats, depth), refined, uv, confidence, up)
        self.last_refinement = refined
        return refined.bones, refined.quats, refined.depth, contacts

    def _read_depth_mirror(self, network: tuple, first: RefinedMotion, uv: np.ndarray, confidence: np.ndarray,
                           up: np.ndarray) -> RefinedMotion:
        """`first` fitted again from its depth mirror in the runs of frames `depth_mirror`
        finds (`model.depth_mirror`), where the second fit reprojects about as well over them
        (bench/RESULTS.md 33); else `first`. `last_depth_mirror`: the runs turned and kept,
        `[(start, end), ...]` frames at MODEL_FPS, [] when none."""
        self.last_depth_mirror = []
        fitted = camera_joints(first.bones, first.quats, first.depth, uv, confidence)
        runs = DM.mirror_runs(camera_joints(*network, uv, confidence), fitted, up, self.depth_mirror)
        if not runs:
            return first
        start = first.quats.copy()
        start[:, 0] = DM.mirrored(first.quats[:, 0], fitted, runs, self.depth_mirror.taper_frames)
        with torch.enable_grad():
            second = refine_to_keypoints(first.bones, start, first.depth, uv, confidence, self.refine)
        frames = np.concatenate([np.arange(s, e) for s, e in runs])
        before = np.nanmean(frame_residuals(fitted, uv, confidence)[frames])
        after = np.nanmean(frame_residuals(camera_joints(second.bones, second.quats, second.depth, uv, confidence),
                                           uv, confidence)[frames])
        if not after <= self.depth_mirror.max_residual_ratio * before:
            return first
        self.last_depth_mirror = runs
        return dataclasses.replace(second, reprojection_before=first.reprojection_before)  # from the network's outputs

    @torch.no_grad()
    def _predict_batch(self, uv: np.ndarray, confidence: np.ndarray, net: MotioNet,
                       progress: Callable[[int, int], None] | None = None, up: np.ndarray | None = None):
        """`predict_normalised` by `net` for B clips of equal length at once: `(B, T, 17, 2)`,
        `(B, T, 17)` (and, for a network that reads it, the camera's up `(B, 3)`) -> bones
        `(B, 10)`, quats `(B, T, 12, 4)`, depth `(B, T)`, contacts `(B, T, 2)`.
        Windows of WINDOW frames plus a receptive-field margin keep memory flat; the result
        equals one pass."""
        B, T = uv.shape[:2]
        margin = receptive_field(net.config) + 8
        uv_t = torch.tensor(uv, dtype=torch.float32)
        conf_t = torch.tensor(confidence, dtype=torch.float32)
        x = net.encode(uv_t, conf_t, None if up is None else torch.tensor(up, dtype=torch.float32))
        onnx = self._onnx_for(T, net)
        if onnx is None:
            body, rotation = net.skeleton.body, net.rotation
        else:  # the exported graphs take one clip at a time
            def body(xw: torch.Tensor) -> torch.Tensor:
                return torch.cat([torch.from_numpy(onnx.skeleton_body(xw[i : i + 1].numpy())) for i in range(B)])

            def rotation(xw: torch.Tensor, b: torch.Tensor):
                parts = [onnx.rotation(xw[i : i + 1].numpy(), b[i : i + 1].numpy()) for i in range(B)]
                return tuple(torch.cat([torch.from_numpy(p[k]) for p in parts]) for k in range(3))
        self.last_backend = "torch" if onnx is None else "onnx"
        starts = _window_starts(T)
        pooled = None
        for s in starts:  # max over windows of the interior = max over the whole clip
            e = min(T, s + WINDOW)
            lo, hi = max(0, s - margin), min(T, e + margin)
            h = body(x[:, :, lo:hi])[:, :, s - lo : e - lo].amax(dim=2)
            pooled = h if pooled is None else torch.maximum(pooled, h)
        bones = net.skeleton.bones_from_pooled(pooled)
        quats, depth, logits = [], [], []
        for n, s in enumerate(starts):
            e = min(T, s + WINDOW)
            lo, hi = max(0, s - margin), min(T, e + margin)
            q, d, c = rotation(x[:, :, lo:hi], bones)
            quats.append(q[:, s - lo : e - lo])
            depth.append(d[:, s - lo : e - lo])
            logits.append(c[:, s - lo : e - lo])
            if progress:
                progress(n + 1, len(starts))
        return (bones.numpy().astype(np.float64), torch.cat(quats, dim=1).numpy().astype(np.float64),
                torch.cat(depth, dim=1).numpy().astype(np.float64),
                torch.sigmoid(torch.cat(logits, dim=1)).numpy().astype(np.float64))

    def _model_inputs(self, kp: Keypoints2D, xy: np.ndarray, conf: np.ndarray, focal: float) -> tuple[np.ndarray, np.ndarray]:
        """Keypoints `xy (T, 17, 2)` pixels and confidences `conf (T, 17)` as the networks read
        them: normalised with `focal`, at `MODEL_FPS`, smoothed over `keypoint_window` frames
        where they shake more than `smooth_above` (`last_keypoint_jitter`, `last_smoothed`):
        uv `(T', 17, 2)`, confidence `(T', 17)`."""
        with np.errstate(over="ignore", invalid="ignore"):
            uv = C.pixels_to_normalised(xy, kp.image_size, focal)
        # A keypoint that far off-axis is no detection (and would overflow the float32 network).
        far = (conf > 0) & ~np.all(np.abs(uv) <= MAX_NORMALISED, axis=-1)
        if far.any():
            conf = np.where(far, 0.0, conf)
            if not np.any(conf > 0):
                raise InputError(f"every keypoint lies more than {MAX_NORMALISED:g} focal lengths off the image "
                                 f"centre (focal {focal:g} px, image {kp.image_size[0]}x{kp.image_size[1]}); "
                                 "check the keypoints, --focal and --image-size", kp.source or None)
        uv = np.where((conf > 0)[..., None], uv, 0.0)
        # Interpolating confidences would invent half-present joints: resample and then keep
        # a joint only where both neighbouring input frames had it.
        from .mocap.features import resample_positions  # the training data's resampling, reused

        uv_m = resample_positions(uv, kp.fps, MODEL_FPS)
        conf_m = resample_positions(conf, kp.fps, MODEL_FPS)
        present_m = resample_positions((conf > 0).astype(np.float64), kp.fps, MODEL_FPS) > 0.999
        conf_m = conf_m * present_m
        uv_m = uv_m * present_m[..., None]
        uv_m, self.last_keypoint_jitter, self.last_smoothed = smooth_if_shaky(uv_m, conf_m, self.keypoint_window,
                                                                              self.smooth_above)
        return uv_m, conf_m

    def predict(self, kp: Keypoints2D, focal_px: float | None = None, height_m: float = DEFAULT_HEIGHT_M,
                progress: Callable[[int, int], None] | None = None, estimate_up: bool = True,
                camera_tilt: CameraTilt | None = None, scene_lines: LineSegments | None = None,
                pitch_from_lines: bool = False, focal_from_scene: bool = False) -> Motion:
        """Camera-frame Motion (X right, Y up, Z toward the viewer; metres, stature `height_m`)
        at the keypoints' frame rate, one frame per input frame.

        With `rectify` the network runs in a virtual camera turned to look straight at the
        performer (`camera.rectify_to_subject`) and the result is turned back into the real
        camera; `last_gravity` is the clip's world up when a gravity network is loaded and
        `estimate_up` is on (off for output that stays in camera space, which has no use for it).
        camera_tilt: the camera's pitch and roll where the user knows them; they replace the
        estimate's (`gravity.with_known_tilt`), for world up and for the choice of network, and
        with both known the gravity network is not run.
        scene_lines: straight edges of the video's scene (`detectors.scene_lines`); where their
        vertical ones settle world up (`scene_lines.scene_vertical`, searched near the gravity
        network's estimate) they give the roll and bound the pitch, and with `pitch_from_lines`
        (a focal length the user knows) give the pitch too (`gravity.with_scene_vertical`);
        `last_scene_vertical` says what they gave. The user's `camera_tilt` still wins. The lens
        distortion the edges show is taken out of them and of the keypoints first
        (`lens_distortion.straightened`, in `last_lens`), so every network reads the person as
        a distortion-free camera would see them.
        Without `pitch_from_lines`, the scene's horizontal edges are searched for the focal
        length too (`scene_focal.scene_focal`, in `last_scene_focal`); with `focal_from_scene`
        one found replaces `focal_px` for every network and sets the pitch, as a focal length the
        user gave would. `last_focal_px` is the focal length the clip was read with."""
        if kp.num_frames == 0:
            raise InputError("no frames to process", kp.source or None)
        pts = np.asarray(kp.points, dtype=np.float64)
        if not np.all(np.isfinite(pts)):
            raise InputError("keypoints contain NaN or Inf", kp.source or None)
        conf = np.clip(pts[..., 2], 0.0, 1.0)
        if not np.any(conf > 0):
            raise InputError("no person was detected in any frame", kp.source or None)
        if not (np.isfinite(kp.fps) and (kp.num_frames - 1) * MODEL_FPS / kp.fps < MAX_MODEL_FRAMES):
            raise InputError(f"{kp.num_frames} frames at {kp.fps:g} fps would be more than {MAX_MODEL_FRAMES} "
                             f"frames at the model's {MODEL_FPS:g} fps; check the frame rate", kp.source or None)
        focal = float(focal_px) if focal_px else C.default_focal_px(kp.image_size)
        if not (np.isfinite(focal) and focal > 0):
            raise InputError(f"focal length must be a positive number of pixels, got {focal:g}", kp.source or None)
        tilt = camera_tilt or CameraTilt()
        self.last_scene_vertical = None
        self.last_scene_focal = None
        self.last_lens = None
        read_scene = estimate_up and scene_lines is not None and len(tilt.given) < 2
        xy = pts[..., :2]
        if read_scene:
            # A lens that bends the scene's straight edges bends the answers read from them, and
            # the person too: the distortion the bent edges show is taken out of both first.
            scene_lines, self.last_lens = straightened(scene_lines)
            if self.last_lens.found:
                xy = np.where((conf > 0)[..., None], undistort(xy, kp.image_size, self.last_lens.k1), 0.0)
        uv_m, conf_m = self._model_inputs(kp, xy, conf, focal)
        self.last_gravity = (estimate_gravity(self.gravity, uv_m, conf_m)
                             if self.gravity is not None and estimate_up and len(tilt.given) < 2 else None)
        if read_scene:
            prior = self.last_gravity.up if self.last_gravity is not None else np.array([0.0, 1.0, 0.0])
            vertical = scene_vertical(scene_lines, focal, prior)
            if vertical.found and not pitch_from_lines:
                # No focal length given: the scene's horizontal edges may give one. It is always
                # looked for, to report, and used with `focal_from_scene` (the command line's
                # default: for phone and webcam lenses it lowered every world number on
                # training subjects, bench/RESULTS.md 30).
                self.last_scene_focal = scene_focal(scene_lines, focal, vertical.up)
                if focal_from_scene and self.last_scene_focal.found:
                    vertical = vertical.read_with_focal_ratio(self.last_scene_focal.ratio)
                    pitch_from_lines = True
                    focal = self.last_scene_focal.focal_px
                    uv_m, conf_m = self._model_inputs(kp, xy, conf, focal)
            self.last_scene_vertical = vertical
            self.last_gravity = with_scene_vertical(self.last_gravity, vertical, focal_known=pitch_from_lines)
        self.last_focal_px = focal
        if estimate_up:
            self.last_gravity = with_known_tilt(self.last_gravity, tilt)
        view_contacts = None if self.contact_net is None else estimate_contacts(self.contact_net, uv_m, conf_m)
        uv_m, turn = C.rectify_to_subject(uv_m, conf_m) if self.rectify else (uv_m, np.eye(3))
        if self.level_roll and self.last_gravity is not None:
            level = C.roll_levelling_turn(turn.T @ self.last_gravity.up, self.level_roll_keep_deg)
            uv_m = np.where((conf_m > 0)[..., None], C.rotate_normalised(uv_m, level.T), 0.0)
            turn = turn @ level
        view_up = None if self.last_gravity is None else turn.T @ self.last_gravity.up  # in the frame uv_m is seen from
        bones_u, quats, depth, contacts = self.predict_normalised(uv_m, conf_m, progress, gravity=self.last_gravity,
                                                                  view_up=view_up)
        if view_contacts is not None:
            contacts = view_contacts
        contacts = shift_contact_threshold(contacts, self.contact_threshold)

        from .preprocess import fill_missing_root

        root_uv = fill_missing_root(torch.tensor(uv_m[None, :, 0]), torch.tensor(conf_m[None, :, 0] > 0))[0].numpy()
        root = np.concatenate([root_uv * depth[:, None], -depth[:, None]], axis=-1)
        scale = height_m / S.stature(bones_u)  # metres per skeleton unit
        n_out = kp.num_frames
        rot17 = expand_rotations(torch.tensor(quats)).numpy()
        virtual = Motion(
            bones=bones_u * scale,
            rotations=resample_quaternions(rot17, MODEL_FPS, n_out, kp.fps),
            root_positions=resample_to_times(root * scale, MODEL_FPS, n_out, kp.fps),
            contacts=resample_to_times(contacts, MODEL_FPS, n_out, kp.fps),
            fps=float(kp.fps),
            root_depth=resample_to_times(depth, MODEL_FPS, n_out, kp.fps),
        )
        if np.allclose(turn, np.eye(3)):
            return virtual
        from scipy.spatial.transform import Rotation

        return transform_motion(virtual, Rotation.from_matrix(turn), np.zeros(3))


def load_predictor(weights: Path | None = None, backend: str | None = None, refine: bool = True,
                   gravity_weights: Path | None = None, contact_weights: Path | None = None,
                   high_view_weights: Path | str | None = None) -> Predictor:
    """Load shipped weights (default) or any motionet checkpoint/weights file; `backend` as
    for `Predictor`; refine=False: network outputs only (no `model.refine` fit).
    gravity_weights, contact_weights: a `model.gravity` and a `model.contact_net` network
    (default: the shipped ones, when installed).
    high_view_weights: the network for high cameras (`model.view_experts`); None = the shipped
    one, but only beside the shipped main weights (a user's own network is not paired with a
    network trained for another skeleton); "none" = no high-view network."""
    path = Path(weights) if weights is not None else DEFAULT_WEIGHTS
    if weights is None and not path.exists():
        raise InputError("the default weights are missing from this installation (weights/); pass --weights", path)
    obj = CK.load_dict(path)
    net = fold_batch_norm(CK.network_from_dict(obj, path).eval())
    g_path = DEFAULT_GRAVITY_WEIGHTS if gravity_weights is None else Path(gravity_weights)
    gravity = load_gravity(g_path) if (gravity_weights is not None or g_path.exists()) else None
    if net.reads_gravity and gravity is None:
        raise InputError("this network reads the camera's up from the gravity estimate, and no gravity network "
                         "is installed", path)
    c_path = DEFAULT_CONTACT_WEIGHTS if contact_weights is None else Path(contact_weights)
    contact_net = load_contacts(c_path) if (contact_weights is not None or c_path.exists()) else None
    high_view = None
    if high_view_weights is None:
        if weights is None and DEFAULT_HIGH_VIEW_WEIGHTS.exists() and gravity is not None:
            high_view = load_high_view(DEFAULT_HIGH_VIEW_WEIGHTS, net)
    elif str(high_view_weights).lower() != "none":
        if gravity is None:
            raise InputError("a high-view network is chosen by the gravity estimate, and no gravity network is "
                             "installed", Path(high_view_weights))
        high_view = load_high_view(Path(high_view_weights), net)
    return Predictor(net, source=str(path), metadata=obj.get("metadata", {}), backend=backend,
                     refine=RefineConfig() if refine else None, gravity=gravity, contact_net=contact_net,
                     high_view=high_view)
