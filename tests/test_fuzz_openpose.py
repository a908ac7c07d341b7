"""Fuzzing the OpenPose JSON reader (`detectors.openpose_json`).

Valid folders are generated with random layouts, frame numbering gaps, 0-3 people per frame and
hostile values (negative, out-of-image, huge, NaN/Inf, huge JSON integers, confidences outside
[0, 1]); what the reader returns is checked against an independent cleaning written here from
the module's documented rules. Broken folders (truncated files, wrong types anywhere in the
tree, random bytes, deep nesting, mixed layouts, bad names) must raise `InputError` naming the
offending file (and the line of a JSON syntax error); no other exception may escape and no
example may run past its time limit.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_reliability_support import FUZZ, assert_input_error, time_limit

from detectors import layouts as L
from detectors import openpose_json as OJ
from model import skeleton as S
from model.errors import InputError

COUNTS = {"body25": 25, "coco18": 18, "coco17": 17, "blazepose33": 33}

# Coordinates: ordinary, negative/out-of-image, huge, non-finite, and integers too long for a float.
coordinate = st.one_of(
    st.floats(-200.0, 4000.0, allow_nan=False),
    st.floats(-1e6, 1e6, allow_nan=False),
    st.sampled_from([0.0, -0.0, 1e300, -1e300, 1.7e308, math.inf, -math.inf, math.nan, 10**400, -(10**400)]),
    st.integers(-5000, 5000),
)
confidence = st.one_of(
    st.floats(0.0, 1.0),
    st.sampled_from([0.0, -0.5, 1.5, 7.0, math.nan, math.inf, -math.inf, 0, 1]),
)


@st.composite
def clips(draw):
    """(layout, {frame number: [person, ...]}) with person = [x, y, c] * K as JSON numbers."""
    layout = draw(st.sampled_from(sorted(COUNTS)))
    k = COUNTS[layout]
    count = draw(st.integers(1, 5))
    start = draw(st.integers(0, 10**6))
    gaps = draw(st.lists(st.integers(1, 3), min_size=count - 1, max_size=count - 1))
    numbers = [start]
    for g in gaps:
        numbers.append(numbers[-1] + g)
    frames = {}
    for n in numbers:
        people = []
        for _ in range(draw(st.integers(0, 3))):
            # Mostly sane people (so tracking has something to do), some fully hostile.
            if draw(st.booleans()):
                base = draw(st.tuples(st.floats(0, 2000), st.floats(0, 1500)))
                person = []
                for _ in range(k):
                    person += [base[0] + draw(st.floats(-100, 100)), base[1] + draw(st.floats(-300, 300)),
                               draw(confidence)]
            else:
                person = [v for _ in range(k) for v in (draw(coordinate), draw(coordinate), draw(confidence))]
            people.append(person)
        frames[n] = people
    return layout, frames


def _as_float(v) -> float:
    """A JSON number as the float it denotes (integers too long for a float: +-inf)."""
    try:
        return float(v)
    except OverflowError:
        return math.inf if v > 0 else -math.inf


def expected_person(flat: list) -> np.ndarray:
    """Independent cleaning of one person `(K, 3)`: a keypoint with any non-finite value, or a
    confidence <= 0 after clipping to [0, 1], is missing (0, 0, 0); others keep x, y as given."""
    out = np.zeros((len(flat) // 3, 3))
    for i in range(len(flat) // 3):
        x, y, c = (_as_float(v) for v in flat[3 * i : 3 * i + 3])
        if all(math.isfinite(v) for v in (x, y, c)) and min(max(c, 0.0), 1.0) > 0:
            out[i] = (x, y, min(max(c, 0.0), 1.0))
    return out


def write_folder(folder: Path, frames: dict[int, list], stem: str = "clip") -> dict[int, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for n, people in frames.items():
        doc = {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": p} for p in people]}
        paths[n] = folder / f"{stem}_{n:012d}_keypoints.json"
        paths[n].write_text(json.dumps(doc))  # NaN / Infinity tokens, as json.loads accepts them
    return paths


@pytest.fixture
def scratch():
    """A fresh folder per hypothesis example (tmp_path is shared by all examples of a test)."""
    made = []

    def new() -> Path:
        made.append(Path(tempfile.mkdtemp(prefix="fuzz-openpose-")))
        return made[-1]

    yield new
    for d in made:
        shutil.rmtree(d, ignore_errors=True)


# ----------------------------------------------------------------------------- valid folders


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")  # huge values overflow on purpose
@FUZZ
@given(clip=clips())
def test_valid_folders_parse_to_the_documented_values(clip, scratch):
    layout, frames = clip
    folder = scratch() / "kp"
    paths = write_folder(folder, frames)
    numbers = sorted(frames)
    expected = {n: [expected_person(p) for p in frames[n] if p] for n in numbers}
    expected = {n: [p for p in people if np.any(p[:, 2] > 0)] for n, people in expected.items()}
    any_person = any(p for people in frames.values() for p in people)
    kept = any(expected.values())
    with time_limit(10):
        if not any_person:
            with pytest.raises(InputError) as info:
                OJ.read_openpose_raw(folder)
            assert_input_error(info.value, (folder,))
            return
        raw = OJ.read_openpose_raw(folder)
        assert raw.layout == layout
        span = numbers[-1] - numbers[0] + 1
        assert len(raw.frames) == len(raw.files) == span
        for t in range(span):
            n = numbers[0] + t
            if n not in frames:  # a numbering gap: an empty frame
                assert raw.files[t] is None and raw.frames[t] == []
                continue
            assert raw.files[t] == paths[n]
            assert len(raw.frames[t]) == len(expected[n])
            for got, want in zip(raw.frames[t], expected[n]):
                np.testing.assert_array_equal(got, want)

        if not kept:
            with pytest.raises(InputError) as info:
                OJ.read_openpose_dir(folder, fps=30.0)
            assert_input_error(info.value, (folder,))
            return
        kp = OJ.read_openpose_dir(folder, fps=30.0)
    assert kp.points.shape == (span, S.NUM_JOINTS, 3)
    assert np.all(np.isfinite(kp.points)), "the reader must never hand on NaN/Inf"
    conf = kp.points[..., 2]
    assert np.all((conf >= 0) & (conf <= 1))
    assert np.all(kp.points[..., :2][conf == 0] == 0)  # missing joints are (0, 0)
    for t in range(span):
        n = numbers[0] + t
        people = expected.get(n, [])
        if not np.any(conf[t] > 0):
            continue
        # The followed person in frame t is one of that frame's people, mapped to 17 joints.
        candidates = [L.clean_points(L.to_skeleton17(p[None], layout))[0] for p in people]
        assert any(np.array_equal(kp.points[t], c) for c in candidates), t
    w, h = kp.image_size
    assert isinstance(w, int) and isinstance(h, int) and w >= 1 and h >= 1
    # The guessed frame holds every detected keypoint (compared exactly: Python float < int, no
    # rounding). Derived joints may lie outside it, as a head top cut off by the frame does.
    xy = [(x, y) for people in expected.values() for p in people for x, y, c in p.tolist() if c > 0]
    assert all(x < w and y < h for x, y in xy)


# ---------------------------------------------------------------------------- broken folders


def _good_frames(k: int = 25, frames: int = 3) -> dict[int, list]:
    rng = np.random.default_rng(0)
    return {n: [list(np.round(np.concatenate([rng.uniform(100, 500, (k, 2)), np.full((k, 1), 0.8)], 1).ravel(), 2))]
            for n in range(frames)}


def _read(folder: Path) -> None:
    OJ.read_openpose_dir(folder, fps=25.0)


@FUZZ
@given(which=st.integers(0, 2), cut=st.floats(0.0, 1.0, exclude_max=True))
def test_truncated_file_names_file_and_line(which, cut, scratch):
    folder = scratch() / "kp"
    paths = write_folder(folder, _good_frames())
    bad = paths[which]
    text = bad.read_text()
    bad.write_text(text[: int(cut * len(text))])
    with time_limit(10), pytest.raises(InputError) as info:
        _read(folder)
    assert_input_error(info.value, (bad,), need_line=True)  # a JSON syntax error has a line


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10, 10**30), st.floats(allow_nan=True), st.text(max_size=5)),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=4), inner, max_size=3)),
    max_leaves=6,
)


def _nodes(doc, path=()):
    """Every (path, value) in a JSON tree, the root included."""
    yield path, doc
    if isinstance(doc, dict):
        for key, v in doc.items():
            yield from _nodes(v, path + (key,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _nodes(v, path + (i,))


def _replace(doc, path, value):
    if not path:
        return value
    doc = copy.deepcopy(doc)
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


def read_or_clean_error(folder, bad):
    """The folder's keypoints, or None after checking that reading failed with a clean
    InputError naming `bad` (or the folder); within 10 s either way."""
    with time_limit(10):
        try:
            return OJ.read_openpose_dir(folder, fps=25.0)
        except InputError as exc:
            assert_input_error(exc, (bad, folder))
            return None


@FUZZ
@given(data=st.data())
def test_wrong_types_anywhere_in_the_tree(data, scratch):
    folder = scratch() / "kp"
    frames = _good_frames(k=18, frames=2)
    paths = write_folder(folder, frames)
    bad = paths[1]
    doc = json.loads(bad.read_text())
    nodes = list(_nodes(doc))
    path, _ = data.draw(st.sampled_from(nodes), label="node")
    value = data.draw(json_values, label="replacement")
    bad.write_text(json.dumps(_replace(doc, path, value)))
    kp = read_or_clean_error(folder, bad)
    if kp is None:
        return
    # Accepted (e.g. a number replaced by a number, or an extra ignored field): sane output.
    assert kp.points.shape[1:] == (17, 3) and np.all(np.isfinite(kp.points))


@FUZZ
@given(blob=st.binary(max_size=300))
def test_random_bytes_file(blob, scratch):
    folder = scratch() / "kp"
    paths = write_folder(folder, _good_frames(frames=2))
    bad = folder / "clip_000000000002_keypoints.json"
    bad.write_bytes(blob)
    kp = read_or_clean_error(folder, bad)
    if kp is None:
        return
    assert kp.num_frames == 3 and np.all(np.isfinite(kp.points))
    assert paths  # the two good frames were read


@pytest.mark.parametrize("text", [
    "[" * 100_000 + "]" * 100_000,  # nesting deeper than the JSON parser's recursion
    '{"people": [{"pose_keypoints_2d": [' + "9" * 5000 + ", 1, 1]}]}",  # an integer of 5000 digits
    '{"people": [{"pose_keypoints_2d": [1, 2, 3' + ", 1" * 3 * 24 + "]}]} trailing",
    '{"people": [{"pose_keypoints_2d": [1, 2, true]}]}',
    '{"people": [{"pose_keypoints_2d": [1, 2]}]}',
    '{"people": [{"pose_keypoints_2d": ' + json.dumps([1.0] * 60) + "}]}",  # 20 keypoints: no layout
    '{"people": {"0": []}}',
    "null",
    "",
])
def test_hostile_file_contents(tmp_path, text):
    folder = tmp_path / "kp"
    write_folder(folder, _good_frames(frames=2))
    bad = folder / "clip_000000000002_keypoints.json"
    bad.write_text(text, encoding="utf-8")
    with time_limit(20), pytest.raises(InputError) as info:
        _read(folder)
    assert_input_error(info.value, (bad,))


def test_byte_order_mark_is_accepted(tmp_path):
    """Windows tools write a UTF-8 BOM; it is not part of the JSON and must not fail the read."""
    folder = tmp_path / "kp"
    frames = _good_frames(frames=2)
    paths = write_folder(folder, frames)
    paths[1].write_bytes(b"\xef\xbb\xbf" + paths[1].read_bytes())
    raw = OJ.read_openpose_raw(folder)
    np.testing.assert_array_equal(raw.frames[1][0], expected_person(frames[1][0]))


def test_layout_changing_midway_names_the_file(tmp_path):
    folder = tmp_path / "kp"
    paths = write_folder(folder, {**_good_frames(k=25, frames=2), 2: _good_frames(k=18, frames=1)[0]})
    with pytest.raises(InputError) as info:
        _read(folder)
    assert_input_error(info.value, (paths[2],))
    assert "25" in str(info.value) and "18" in str(info.value)


@pytest.mark.parametrize("names, culprit", [
    (["clip_000000000000_keypoints.json", "clip_keypoints.json"], 1),  # no frame number
    (["a_1_keypoints.json", "b_0001_keypoints.json"], 1),  # the same frame twice
    (["clip_0_keypoints.json", "clip_100000_keypoints.json"], None),  # absurd numbering gap
])
def test_bad_file_names(tmp_path, names, culprit):
    folder = tmp_path / "kp"
    folder.mkdir()
    text = json.dumps({"people": [{"pose_keypoints_2d": _good_frames(frames=1)[0][0]}]})
    for name in names:
        (folder / name).write_text(text)
    with pytest.raises(InputError) as info:
        _read(folder)
    allowed = (folder,) if culprit is None else tuple(folder / n for n in names)
    assert_input_error(info.value, allowed)


def test_a_folder_named_like_a_frame_file(tmp_path):
    folder = tmp_path / "kp"
    write_folder(folder, _good_frames(frames=1))
    trap = folder / "clip_000000000001_keypoints.json"
    trap.mkdir()
    with pytest.raises(InputError) as info:
        _read(folder)
    assert_input_error(info.value, (trap,))
