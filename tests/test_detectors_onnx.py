"""The ONNX pose detector (detectors.onnx_pose) on tiny ONNX models built here with
onnx.helper: each outputs fixed SimCC vectors or heatmaps whatever the image, so the decoded
keypoint location is known exactly and can be checked to the pixel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper, numpy_helper

from detectors import onnx_pose as op
from model.errors import InputError

IN_W, IN_H = 192, 256


def _constant_model(path: Path, outputs: dict[str, np.ndarray], batch: int | str = "N",
                    channels: int = 3, size: tuple[int, int] = (IN_H, IN_W)) -> Path:
    """Model `image (batch, channels, H, W) -> outputs`, each output = its constant (batch 1,
    broadcast over the batch) + 0 * mean(image), so the image is an input of the graph."""
    nodes = [
        helper.make_node("ReduceMean", ["image"], ["mean"], axes=[1, 2, 3], keepdims=1),
        helper.make_node("Mul", ["mean", "zero"], ["zeroed"]),
    ]
    inits = [numpy_helper.from_array(np.zeros((), np.float32), "zero")]
    outs = []
    for name, value in outputs.items():
        value = value.astype(np.float32)
        inits.append(numpy_helper.from_array(value, f"{name}_const"))
        shape_name = f"{name}_shape"
        inits.append(numpy_helper.from_array(np.array([-1] + [1] * (value.ndim - 1), np.int64), shape_name))
        nodes.append(helper.make_node("Reshape", ["zeroed", shape_name], [f"{name}_z"]))
        nodes.append(helper.make_node("Add", [f"{name}_z", f"{name}_const"], [name]))
        outs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, [batch, *value.shape[1:]]))
    graph = helper.make_graph(
        nodes, "const_pose",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [batch, channels, *size])],
        outs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def _simcc(x_bins: np.ndarray, y_bins: np.ndarray, ratio: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """SimCC vectors with one peak (0.9 on a 0.05 floor) per joint at the given bins."""
    sx = np.full((1, 17, int(IN_W * ratio)), 0.05)
    sy = np.full((1, 17, int(IN_H * ratio)), 0.05)
    for k in range(17):
        sx[0, k, x_bins[k]] = 0.9
        sy[0, k, y_bins[k]] = 0.8
    return sx, sy


def _gaussian_heatmaps(peaks: np.ndarray, h: int = 64, w: int = 48, sigma: float = 2.0) -> np.ndarray:
    """`(1, 17, h, w)` Gaussians of height 0.95 centred at `peaks (17, 2)` heatmap px (x, y)."""
    yy, xx = np.mgrid[0:h, 0:w]
    hm = np.stack([0.95 * np.exp(-((xx - px) ** 2 + (yy - py) ** 2) / (2 * sigma ** 2)) for px, py in peaks])
    return hm[None]


# A box whose padded crop is exactly the image region x 100..484, y 50..562 (384 x 512 px,
# twice the 192 x 256 input), so input px (u, v) is image px (100 + 2u, 50 + 2v).
BOX = np.array([292 - 153.6, 306 - 204.8, 292 + 153.6, 306 + 204.8])


def test_crop_region_and_transform_round_trip():
    centre, size = op.crop_region(BOX, (IN_W, IN_H), 1.25)
    np.testing.assert_allclose(centre, [292, 306])
    np.testing.assert_allclose(size, [384, 512])
    m = op.image_to_crop(centre, size, (IN_W, IN_H))
    np.testing.assert_allclose(m @ np.array([100, 50, 1.0]), [0, 0], atol=1e-9)
    np.testing.assert_allclose(m @ np.array([484, 562, 1.0]), [IN_W, IN_H], atol=1e-9)
    np.testing.assert_allclose(op.crop_to_image(np.array([10.0, 20.0]), centre, size, (IN_W, IN_H)), [120, 90])
    # a wide box is grown in height to the 3:4 input shape, then padded
    c2, s2 = op.crop_region(np.array([100, 150, 500, 250]), (IN_W, IN_H), 1.25)
    np.testing.assert_allclose(c2, [300, 200])
    np.testing.assert_allclose(s2, [500, 500 / 0.75])


def test_heatmap_decode_is_exact_for_gaussian_peaks():
    rng = np.random.default_rng(1)
    peaks = np.column_stack([rng.uniform(2, 45, 17), rng.uniform(2, 61, 17)])
    xy, conf = op.decode_heatmaps(_gaussian_heatmaps(peaks))
    np.testing.assert_allclose(xy[0], peaks, atol=1e-6)
    assert np.all((conf > 0.85) & (conf <= 0.95))


def test_heatmap_decode_on_a_border_peak_and_non_positive_maps():
    hm = np.zeros((1, 17, 8, 8))
    hm[0, :, 0, 7] = 1.0  # corner: no neighbour on two sides, plain argmax
    hm[0, 3] = -1.0
    hm[0, 3, 4, 4], hm[0, 3, 4, 5] = 0.5, 0.25  # raw parabola (samples not all positive)
    xy, conf = op.decode_heatmaps(hm)
    np.testing.assert_allclose(xy[0, 0], [7, 0])
    # parabola through (-1, -1), (0, 0.5), (1, 0.25): vertex at (l - r) / (2 (l - 2c + r))
    np.testing.assert_allclose(xy[0, 3], [4 + (-1 - 0.25) / (2 * (-1 - 1.0 + 0.25)), 4])
    assert conf[0, 0] == 1.0 and conf[0, 3] == 0.5


def test_simcc_model_keypoints_to_the_pixel(tmp_path):
    xb = np.arange(17) * 20 + 10  # bins in 0..383
    yb = np.arange(17) * 28 + 15
    sx, sy = _simcc(xb, yb)
    model = op.OnnxPoseModel(_constant_model(tmp_path / "simcc.onnx", {"simcc_x": sx, "simcc_y": sy}))
    assert model.spec.kind == "simcc" and model.spec.simcc_ratio == 2.0
    assert model.input_size == (IN_W, IN_H) and not model.batch_one
    frame = np.zeros((480, 640, 3), np.uint8)
    far = BOX + np.array([50, 0, 50, 0])  # a second person 50 px to the right
    kp = model(frame, np.stack([BOX, far]))
    assert kp.shape == (2, 17, 3)
    expected = np.column_stack([100 + 2 * (xb / 2.0), 50 + 2 * (yb / 2.0)])
    np.testing.assert_allclose(kp[0, :, :2], expected, atol=1e-9)
    np.testing.assert_allclose(kp[1, :, :2], expected + [50, 0], atol=1e-9)
    np.testing.assert_allclose(kp[..., 2], 0.8)  # min of the x (0.9) and y (0.8) peaks


def test_onnx_detector_asks_blazepose_for_as_many_people_per_tile_as_needed(tmp_path):
    """BlazePose finds the people for the ONNX model too: one per tile by default, N for
    --person N, an explicit --max-people wins (detectors.blazepose.people_per_tile)."""
    from detectors.base import make_detector

    sx, sy = _simcc(np.full(17, 200), np.full(17, 300))
    path = _constant_model(tmp_path / "m.onnx", {"simcc_x": sx, "simcc_y": sy})
    assert make_detector("onnx", model_path=path).max_people == 1
    assert make_detector("onnx", model_path=path, person=2).max_people == 2
    assert make_detector("onnx", model_path=path, person=2, max_people=3).max_people == 3


def test_simcc_outputs_in_y_x_order_are_recognised_by_shape(tmp_path):
    sx, sy = _simcc(np.full(17, 200), np.full(17, 300))
    path = _constant_model(tmp_path / "yx.onnx", {"out_a": sy, "out_b": sx})
    model = op.OnnxPoseModel(path)
    assert (model.spec.x_index, model.spec.y_index) == (1, 0)
    kp = model(np.zeros((480, 640, 3), np.uint8), BOX[None])
    np.testing.assert_allclose(kp[0, 0, :2], [100 + 200, 50 + 300])


def test_heatmap_model_with_fixed_batch_one(tmp_path):
    rng = np.random.default_rng(2)
    peaks = np.column_stack([rng.uniform(2, 45, 17), rng.uniform(2, 61, 17)])
    path = _constant_model(tmp_path / "hm.onnx", {"heatmaps": _gaussian_heatmaps(peaks)}, batch=1)
    model = op.OnnxPoseModel(path)
    assert model.spec.kind == "heatmap" and model.batch_one
    kp = model(np.zeros((480, 640, 3), np.uint8), np.stack([BOX, BOX]))
    # stride 4 (192 / 48) to input px, then 2 image px per input px from (100, 50)
    expected = np.column_stack([100 + 2 * 4 * peaks[:, 0], 50 + 2 * 4 * peaks[:, 1]])
    np.testing.assert_allclose(kp[0, :, :2], expected, atol=1e-5)
    np.testing.assert_allclose(kp[1, :, :2], expected, atol=1e-5)


def test_preprocess_crops_and_normalises_in_rgb(tmp_path):
    sx, sy = _simcc(np.zeros(17, int), np.zeros(17, int))
    model = op.OnnxPoseModel(_constant_model(tmp_path / "m.onnx", {"simcc_x": sx, "simcc_y": sy}))
    frame = np.zeros((600, 640, 3), np.uint8)
    frame[:] = (10, 20, 30)  # BGR
    frame[349:352, 299:302] = 255  # a 3x3 white dot centred on image (300, 350)
    crops, centres, sizes = model.preprocess(frame, BOX[None])
    assert crops.shape == (1, 3, IN_H, IN_W) and crops.dtype == np.float32
    np.testing.assert_allclose(centres, [[292, 306]])
    np.testing.assert_allclose(sizes, [[384, 512]])
    np.testing.assert_allclose(crops[0, :, 5, 5], (np.array([30, 20, 10]) - op.IMAGENET_MEAN) / op.IMAGENET_STD,
                               rtol=1e-5)
    # the dot lands at input ((300 - 100) / 2, (350 - 50) / 2) = (100, 150), up to the
    # half-pixel of the pixel-centre convention
    v, u = np.unravel_index(np.argmax(crops[0, 0]), crops[0, 0].shape)
    assert abs(u - 100) <= 1 and abs(v - 150) <= 1


def _expect_input_error(path: Path, text: str) -> None:
    with pytest.raises(InputError) as err:
        op.OnnxPoseModel(path)
    assert err.value.path == path
    assert text in str(err.value)


def test_unsupported_models_are_input_errors_naming_the_file(tmp_path):
    _expect_input_error(_constant_model(tmp_path / "cls.onnx", {"logits": np.zeros((1, 10))}),
                        "unsupported pose model outputs")
    _expect_input_error(_constant_model(tmp_path / "k133.onnx", {"heatmaps": np.zeros((1, 133, 64, 48))}),
                        "unsupported pose model outputs")
    sx, sy = _simcc(np.zeros(17, int), np.zeros(17, int))
    _expect_input_error(_constant_model(tmp_path / "gray.onnx", {"simcc_x": sx, "simcc_y": sy}, channels=1),
                        "expected a float32 image")
    odd = _simcc(np.zeros(17, int), np.zeros(17, int), ratio=2.0)[0], np.zeros((1, 17, 300))
    _expect_input_error(_constant_model(tmp_path / "odd.onnx", {"a": odd[0], "b": odd[1]}),
                        "unsupported pose model outputs")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x00not an onnx model" * 10)
    _expect_input_error(junk, "not a readable ONNX model")
    _expect_input_error(tmp_path / "absent.onnx", "not found")


def test_dynamic_input_size_uses_the_configured_default(tmp_path):
    sx, sy = _simcc(np.full(17, 100), np.full(17, 100))
    path = _constant_model(tmp_path / "dyn.onnx", {"simcc_x": sx, "simcc_y": sy}, size=("H", "W"))
    model = op.OnnxPoseModel(path)
    assert model.input_size == op.DEFAULT_INPUT_SIZE


def test_onnx_detector_on_the_shared_clip(tmp_path, shared_dir):
    """End to end on 4 real frames: BlazePose finds the person, the model (peak at the crop
    centre for every joint) puts all 17 joints at the centre of that person's box."""
    import itertools

    from detectors import tracking as tr
    from detectors.base import make_detector
    from detectors.video import iter_frames, open_video

    sx, sy = _simcc(np.full(17, IN_W), np.full(17, IN_H))  # bin W*2/2 -> input centre
    path = _constant_model(tmp_path / "centre.onnx", {"simcc_x": sx, "simcc_y": sy})
    video = shared_dir / "data" / "video" / "sports2d_demo.mp4"
    info = open_video(video)
    det = make_detector("onnx", model_path=path)
    frames = itertools.islice(iter_frames(video), 20, 24)
    kp = det.detect(frames, info)
    assert kp.num_frames == 4 and kp.image_size == (1768, 994)
    found = kp.confidence[:, 0] > 0
    assert found.sum() >= 3
    lm = det.last_landmarks
    for t in np.flatnonzero(found):
        box = tr.boxes_from_points(lm[t][None])[0]
        centre = 0.5 * (box[:2] + box[2:])
        np.testing.assert_allclose(kp.xy[t], np.broadcast_to(centre, (17, 2)), atol=1e-6)
        np.testing.assert_allclose(kp.confidence[t], 0.8)
