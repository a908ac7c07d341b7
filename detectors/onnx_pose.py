"""A user-supplied top-down COCO-17 pose model (ONNX, run with onnxruntime) on person crops.

`--detector onnx --detector-model FILE.onnx`: people are found and tracked with BlazePose
(detectors.blazepose); each person's box is cropped, normalised and fed to the model, whose
17 COCO keypoints are mapped to the 17 joints by detectors.layouts ("coco17").

What the model must look like (checked on load, InputError naming the file otherwise):
- one image input `(N, 3, H, W)` float32, RGB. A fixed H, W is used as is; a dynamic one gets
  `OnnxPoseConfig.input_size` (default 192 x 256, RTMPose's). A fixed batch of 1 is run crop by
  crop.
- outputs, told apart by their shapes on a trial run:
  - SimCC (RTMPose): two outputs `(N, 17, Wx)` and `(N, 17, Wy)` with Wx = r W, Wy = r H
    (r, the split ratio, read from the shapes: 2.0 for RTMPose). Keypoint = argmax / r;
    confidence = min of the two maxima.
  - heatmaps (SimpleBaseline, HRNet, ViTPose): one output `(N, 17, h, w)`. Keypoint = argmax
    refined to sub-pixel by a parabola through the log of the peak and its neighbours (exact
    for the Gaussian peaks these models are trained to produce), times the stride W / w;
    confidence = peak value.
- normalisation (not stored in ONNX files, so assumed): (RGB 0-255 - mean) / std with the
  ImageNet mean (123.675, 116.28, 103.53) and std (58.395, 57.12, 57.375), as MMPose's RTMPose
  and heatmap models use; other values can be passed in `OnnxPoseConfig`.
- crop: the person box (BlazePose landmarks' extent), widened to the input's aspect ratio and
  enlarged by `padding` (1.25, MMPose's default), warped without rotation.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from detectors import layouts
from detectors import tracking as tr
from model.keypoints import Keypoints2D
from detectors.video import VideoInfo
from model.errors import InputError

NUM_COCO = 17
IMAGENET_MEAN = (123.675, 116.28, 103.53)
IMAGENET_STD = (58.395, 57.12, 57.375)
DEFAULT_INPUT_SIZE = (192, 256)  # (width, height), RTMPose-m/l body models


@dataclass(frozen=True)
class OnnxPoseConfig:
    """Pre-processing assumptions (see module docstring). input_size (w, h) is used only when
    the model's own input size is dynamic."""

    input_size: tuple[int, int] = DEFAULT_INPUT_SIZE
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD
    padding: float = 1.25


DEFAULT_CONFIG = OnnxPoseConfig()


@dataclass(frozen=True)
class OutputSpec:
    """How to read the model's outputs: `kind` "simcc" (outputs[x_index], outputs[y_index],
    `simcc_ratio` bins per input pixel) or "heatmap" (outputs[x_index] only)."""

    kind: str
    x_index: int
    y_index: int = -1
    simcc_ratio: float = 0.0


# ---------------------------------------------------------------------------------------------
# Pure geometry and decoding
# ---------------------------------------------------------------------------------------------

def crop_region(box: np.ndarray, input_size: tuple[int, int], padding: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre `(2,)` and size `(2,)` px of the crop for a box `(4,)` x0, y0, x1, y1: the box
    grown to the input's aspect ratio (w / h) along its short side, then scaled by `padding`."""
    box = np.asarray(box, dtype=np.float64)
    centre = 0.5 * (box[:2] + box[2:])
    w, h = max(box[2] - box[0], 1.0), max(box[3] - box[1], 1.0)
    aspect = input_size[0] / input_size[1]
    if w > aspect * h:
        h = w / aspect
    else:
        w = h * aspect
    return centre, np.array([w, h]) * padding


def image_to_crop(centre: np.ndarray, size: np.ndarray, input_size: tuple[int, int]) -> np.ndarray:
    """`(2, 3)` affine taking image px to model-input px: the region `centre +- size / 2`
    onto `[0, W] x [0, H]`."""
    scale = np.asarray(input_size, dtype=np.float64) / np.asarray(size, dtype=np.float64)
    origin = np.asarray(centre, dtype=np.float64) - np.asarray(size, dtype=np.float64) / 2
    return np.array([[scale[0], 0.0, -scale[0] * origin[0]], [0.0, scale[1], -scale[1] * origin[1]]])


def crop_to_image(points: np.ndarray, centre: np.ndarray, size: np.ndarray,
                  input_size: tuple[int, int]) -> np.ndarray:
    """Inverse of `image_to_crop` on points `(..., 2)` model-input px -> image px."""
    size = np.asarray(size, dtype=np.float64)
    return np.asarray(centre) - size / 2 + np.asarray(points) * size / np.asarray(input_size, dtype=np.float64)


def decode_simcc(simcc_x: np.ndarray, simcc_y: np.ndarray, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """SimCC vectors `(N, K, Wx)`, `(N, K, Wy)` -> keypoints `(N, K, 2)` in input px (bin /
    ratio) and confidence `(N, K)` = min of the two peak values, clipped to [0, 1]."""
    x = np.argmax(simcc_x, axis=-1)
    y = np.argmax(simcc_y, axis=-1)
    conf = np.minimum(np.max(simcc_x, axis=-1), np.max(simcc_y, axis=-1))
    return np.stack([x, y], axis=-1).astype(np.float64) / ratio, np.clip(conf, 0.0, 1.0)


def _peak_offset(left: np.ndarray, centre: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Sub-bin offset in [-0.5, 0.5] of the vertex of the parabola through three samples at
    -1, 0, 1; on the log of the samples when all are positive (exact for a Gaussian)."""
    positive = (left > 0) & (centre > 0) & (right > 0)
    l, c, r = (np.where(positive, np.log(np.where(positive, v, 1.0)), v) for v in (left, centre, right))
    denom = l - 2 * c + r
    offset = np.where(denom < 0, 0.5 * (l - r) / np.where(denom < 0, denom, -1.0), 0.0)
    return np.clip(offset, -0.5, 0.5)


def decode_heatmaps(heatmaps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heatmaps `(N, K, h, w)` -> peak `(N, K, 2)` in heatmap px (x = column, y = row, refined
    to sub-pixel) and confidence `(N, K)` = peak value clipped to [0, 1]."""
    n, k, h, w = heatmaps.shape
    flat = heatmaps.reshape(n, k, -1)
    idx = np.argmax(flat, axis=-1)
    y, x = np.divmod(idx, w)
    conf = np.take_along_axis(flat, idx[..., None], axis=-1)[..., 0]
    hm = heatmaps.astype(np.float64)
    nn, kk = np.meshgrid(np.arange(n), np.arange(k), indexing="ij")
    xl, xr = np.clip(x - 1, 0, w - 1), np.clip(x + 1, 0, w - 1)
    yu, yd = np.clip(y - 1, 0, h - 1), np.clip(y + 1, 0, h - 1)
    c = hm[nn, kk, y, x]
    dx = _peak_offset(hm[nn, kk, y, xl], c, hm[nn, kk, y, xr])
    dy = _peak_offset(hm[nn, kk, yu, x], c, hm[nn, kk, yd, x])
    # no refinement against the border (the missing neighbour is not a sample)
    dx = np.where((x > 0) & (x < w - 1), dx, 0.0)
    dy = np.where((y > 0) & (y < h - 1), dy, 0.0)
    return np.stack([x + dx, y + dy], axis=-1), np.clip(conf, 0.0, 1.0)


def classify_outputs(shapes: list[tuple[int, ...]], names: list[str],
                     input_size: tuple[int, int]) -> OutputSpec | None:
    """Which decoding the output `shapes` (from a trial run on a batch of 1) call for, or None
    when they match neither SimCC nor heatmaps of 17 keypoints."""
    w, h = input_size
    three = [i for i, s in enumerate(shapes) if len(s) == 3 and s[1] == NUM_COCO]
    four = [i for i, s in enumerate(shapes) if len(s) == 4 and s[1] == NUM_COCO]
    if len(shapes) == 2 and len(three) == 2:
        a, b = three
        la, lb = shapes[a][2], shapes[b][2]
        fits = lambda lx, ly: abs(lx / w - ly / h) < 1e-6
        if fits(la, lb) and not fits(lb, la):
            order = (a, b)
        elif fits(lb, la) and not fits(la, lb):
            order = (b, a)
        elif fits(la, lb):  # square input: go by name, else RTMPose's order (x first)
            order = (b, a) if ("y" in names[a].lower() and "x" in names[b].lower()
                               and "x" not in names[a].lower()) else (a, b)
        else:
            return None
        return OutputSpec("simcc", order[0], order[1], shapes[order[0]][2] / w)
    if len(four) >= 1 and not three:
        return OutputSpec("heatmap", four[0])
    return None


# ---------------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------------

class OnnxPoseModel:
    """A loaded, validated ONNX pose model; `model(frame_bgr, boxes (N, 4))` -> `(N, 17, 3)`
    COCO-17 keypoints in image px + confidence."""

    def __init__(self, path: str | Path, config: OnnxPoseConfig = DEFAULT_CONFIG):
        import onnxruntime as ort

        self.path = Path(path)
        self.config = config
        if not self.path.is_file():
            raise InputError("ONNX pose model not found", self.path)
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1  # crops are small; BlazePose uses the other core
        options.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises several types for unreadable models
            raise InputError(f"not a readable ONNX model ({type(exc).__name__}: {exc})", self.path) from exc
        self._check_input()
        self.output_names = [o.name for o in self.session.get_outputs()]
        trial = self._run(np.zeros((1, 3, self.input_size[1], self.input_size[0]), np.float32))
        spec = classify_outputs([tuple(o.shape) for o in trial], self.output_names, self.input_size)
        if spec is None:
            shapes = ", ".join(f"{n} {tuple(o.shape)}" for n, o in zip(self.output_names, trial))
            raise InputError(
                f"unsupported pose model outputs: {shapes} for input {self.input_size[0]}x"
                f"{self.input_size[1]}; expected SimCC (N, 17, r*W) and (N, 17, r*H), or heatmaps"
                " (N, 17, h, w) of the 17 COCO keypoints", self.path)
        self.spec = spec

    def _check_input(self) -> None:
        inputs = self.session.get_inputs()
        if len(inputs) != 1:
            raise InputError(f"pose model must have one image input, has {len(inputs)}: "
                             f"{', '.join(i.name for i in inputs)}", self.path)
        inp = inputs[0]
        shape = list(inp.shape)
        if inp.type != "tensor(float)" or len(shape) != 4 or shape[1] != 3:
            raise InputError(f"pose model input {inp.name!r} is {inp.type} {shape}; expected a "
                             "float32 image (N, 3, H, W)", self.path)
        fixed = lambda d: isinstance(d, int) and d > 0
        self.input_name = inp.name
        self.input_size = (int(shape[3]) if fixed(shape[3]) else self.config.input_size[0],
                           int(shape[2]) if fixed(shape[2]) else self.config.input_size[1])
        self.batch_one = fixed(shape[0]) and shape[0] == 1

    def _run(self, batch: np.ndarray) -> list[np.ndarray]:
        try:
            return [np.asarray(o) for o in self.session.run(None, {self.input_name: batch})]
        except Exception as exc:
            raise InputError(f"pose model failed on a {tuple(batch.shape)} input "
                             f"({type(exc).__name__}: {exc})", self.path) from exc

    def preprocess(self, frame_bgr: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Crops `(N, 3, H, W)` float32 normalised, with each crop's centre and size `(N, 2)`."""
        w, h = self.input_size
        rgb = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2RGB)
        mean = np.asarray(self.config.mean, np.float32)
        std = np.asarray(self.config.std, np.float32)
        crops, centres, sizes = [], [], []
        for box in np.asarray(boxes, dtype=np.float64).reshape(-1, 4):
            centre, size = crop_region(box, self.input_size, self.config.padding)
            m = image_to_crop(centre, size, self.input_size)
            crop = cv2.warpAffine(rgb, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            crops.append(((crop.astype(np.float32) - mean) / std).transpose(2, 0, 1))
            centres.append(centre)
            sizes.append(size)
        return np.stack(crops), np.array(centres), np.array(sizes)

    def decode(self, outputs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Model outputs -> keypoints `(N, 17, 2)` in input px and confidence `(N, 17)`."""
        if self.spec.kind == "simcc":
            return decode_simcc(outputs[self.spec.x_index], outputs[self.spec.y_index], self.spec.simcc_ratio)
        heat = outputs[self.spec.x_index]
        xy, conf = decode_heatmaps(heat)
        stride = np.array([self.input_size[0] / heat.shape[3], self.input_size[1] / heat.shape[2]])
        return xy * stride, conf

    def __call__(self, frame_bgr: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        if len(boxes) == 0:
            return np.zeros((0, NUM_COCO, 3))
        batch, centres, sizes = self.preprocess(frame_bgr, boxes)
        if self.batch_one:
            outs = [self._run(batch[i:i + 1]) for i in range(len(batch))]
            outputs = [np.concatenate([o[j] for o in outs]) for j in range(len(outs[0]))]
        else:
            outputs = self._run(batch)
        xy, conf = self.decode(outputs)
        image_xy = crop_to_image(xy, centres[:, None, :], sizes[:, None, :], self.input_size)
        return np.concatenate([image_xy, conf[..., None]], axis=-1)


class OnnxPoseDetector:
    """Detector "onnx": BlazePose finds and tracks people; the ONNX model gives the keypoints.

    The model runs on every person candidate of every frame (a clip is read once, and which
    person is followed is decided at the end); frames without the chosen person get
    confidence 0. After `detect`, `last_choice` says whom it followed and `last_landmarks`
    holds their `(T, 33, 3)` BlazePose landmarks (whose extent gave the crop boxes).
    """

    name = "onnx"

    def __init__(self, model_path: Path, person: int | None = None,
                 config: OnnxPoseConfig = DEFAULT_CONFIG, params: tr.TrackingParams = tr.DEFAULT_PARAMS,
                 quiet: bool = True, max_people: int | None = None, phases: int | None = None):
        """max_people: people BlazePose tracks per tile (detectors.blazepose.people_per_tile);
        phases: frames BlazePose works on at once (None = detectors.blazepose.PHASES)."""
        from detectors.blazepose import PHASES, people_per_tile

        self.model = OnnxPoseModel(model_path, config)
        self.person = person
        self.max_people = people_per_tile(person, max_people)
        self.phases = PHASES if phases is None else int(phases)
        self.params = params
        self.quiet = quiet
        self.last_choice = None
        self.last_landmarks: np.ndarray | None = None

    def _per_person(self, frame: np.ndarray, landmarks: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        return layouts.to_skeleton17(self.model(frame, boxes), "coco17")

    def detect(self, frames: Iterable[np.ndarray], info: VideoInfo,
               progress: Callable[[int], None] | None = None) -> Keypoints2D:
        from detectors.blazepose import follow_person, make_pose_source

        source = make_pose_source(self.max_people, quiet=self.quiet, phases=self.phases)
        try:
            points, landmarks, choice = follow_person(frames, info, source, self._per_person, self.person,
                                              progress, self.params)
        finally:
            source.close()
        self.last_choice, self.last_landmarks = choice, landmarks
        return Keypoints2D(points=points, fps=info.fps, image_size=(info.width, info.height),
                           source=f"onnx {self.model.path.name} ({self.model.spec.kind}) on "
                                  f"{info.path.name}: {choice.summary()}")
