"""postprocess.floor_levels: stretches where the feet stand at another level, on walks built
here with known heights, and plant_feet holding the feet there."""

from __future__ import annotations

import numpy as np
import pytest

from model import skeleton as S
from model.postprocess.feet import plant_feet
from model.postprocess.floor_levels import find_floor_levels
from test_postprocess_world import ANKLE_H, world_walk

FEET = list(S.FEET)


def _lifted(motion, frames: slice, dy: float, contacts: float | None = None):
    """`motion` with the body `dy` metres higher over `frames` (and those frames' contacts set
    to `contacts` when given)."""
    root = np.array(motion.root_positions, dtype=np.float64)
    root[frames, 1] += dy
    c = np.array(motion.contacts, dtype=np.float64)
    if contacts is not None:
        c[frames] = contacts
    return motion.with_(root_positions=root, contacts=c)


def test_a_flat_walk_has_one_floor():
    walk = world_walk()
    found = find_floor_levels(walk)
    assert found.levels == () and np.array_equal(found.heights, np.zeros(walk.num_frames))


def test_stepping_down_half_a_metre_gives_a_floor_there_and_the_feet_are_held_on_it():
    walk = world_walk(T=120)
    down = _lifted(walk, slice(60, None), -0.5)
    found = find_floor_levels(down)
    assert len(found.levels) == 1
    start, end, height = found.levels[0]
    assert height == pytest.approx(-0.5, abs=0.01)
    assert 52 <= start <= 60 and end == 120  # from the step (within the 15-frame window) to the end
    np.testing.assert_array_equal(found.heights[start:end], height)
    # plant_feet(hold_levels=True): the lower floor's contacts stay at its height (the walk's
    # lower ankle is on it in every frame); by default the level is found and reported, and foot
    # IK on the one floor pulls them up the 0.5 m.
    held = plant_feet(down, hold_levels=True).motion
    after = np.asarray(down.contacts[70:]) > 0.5
    feet_y = held.positions()[70:, FEET, 1][after]
    assert np.median(feet_y) == pytest.approx(ANKLE_H - 0.5, abs=0.01)
    pulled = plant_feet(down)
    assert pulled.floor_levels.levels == found.levels
    assert np.median(pulled.motion.positions()[70:, FEET, 1][after]) > ANKLE_H - 0.2


def test_a_jump_a_step_or_a_depth_error_is_the_same_floor():
    """Under a quarter of the stature (0.41 m here) or shorter than half a second, the feet stay
    on the one floor, where foot IK pulls a depth error back onto it."""
    walk = world_walk(T=120)
    jump = _lifted(walk, slice(40, 49), 0.5, contacts=0.0)  # 0.3 s in the air
    assert find_floor_levels(jump).levels == ()
    step = _lifted(walk, slice(60, None), -0.3)  # a 30 cm step down, or a depth error that size
    assert find_floor_levels(step).levels == ()
    drift = _lifted(walk, slice(30, 120), -0.05)
    assert find_floor_levels(drift).levels == ()


def test_standing_or_hanging_on_something_is_a_level():
    """The body held 0.6 m up for 2 s is a level whether or not the network calls a contact
    (CMU 01_04 stands on playground equipment 0.6 m up while the contact head, trained on
    labels of one floor per clip, calls none)."""
    walk = world_walk(T=120)
    for contacts in (None, 0.0):
        up = _lifted(walk, slice(30, 90), 0.6, contacts=contacts)
        (start, end, height), = find_floor_levels(up).levels
        # its ends within the 0.5 s (15-frame) window that reads the lower ankle
        assert height == pytest.approx(0.6, abs=0.01) and 30 <= start <= 38 and 82 <= end <= 90


def test_the_command_line_takes_floor_levels_and_refuses_it_in_camera_space(tmp_path, capsys, monkeypatch):
    """`motionet keypoints ... --floor-levels` runs (the option reaches the pipeline: the fake
    predictor's motion has no level, so nothing is held and the JSON notes none); with
    --camera-space it is refused in one line, exit 2."""
    import json

    from motionet_cli.app import main
    from test_cli_fakes import FakePredictor, install_fake_predictor, write_openpose_folder

    install_fake_predictor(monkeypatch, FakePredictor())
    folder = write_openpose_folder(tmp_path / "kp", 12)
    out = tmp_path / "walk.npz"
    assert main(["keypoints", str(folder), "-o", str(out), "--fps", "30", "--floor-levels"]) == 0
    assert "floor_levels" not in json.loads(out.with_suffix(".json").read_text())["world"]
    capsys.readouterr()
    code = main(["keypoints", str(folder), "-o", str(tmp_path / "x.bvh"), "--fps", "30", "--floor-levels",
                 "--camera-space"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--floor-levels" in err[0] and "--camera-space" in err[0], err
