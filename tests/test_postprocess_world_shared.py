"""world.to_world_shared: people filmed together share one world frame and one floor."""

from __future__ import annotations

import numpy as np
import pytest

from model import skeleton as S
from model.motion import Motion
from model.postprocess import world
from test_postprocess_world import to_camera, world_walk

BESIDE = np.array([1.5, 0.0, -0.8])  # the second walker: 1.5 m to the side, 0.8 m back, same floor


def test_one_person_is_placed_as_to_world_places_them():
    m = to_camera(world_walk())
    (alone,), align = world.to_world_shared([m])
    ref, ref_align = world.to_world(m)
    np.testing.assert_allclose(alone.root_positions, ref.root_positions)
    np.testing.assert_allclose(align.translation, ref_align.translation)


def test_a_second_person_keeps_their_place_beside_the_first_on_the_same_floor():
    walk = world_walk()
    first = to_camera(walk)
    second = to_camera(walk.with_(root_positions=walk.root_positions + BESIDE))
    (a, b), _ = world.to_world_shared([first, second])
    gap = b.root_positions - a.root_positions
    np.testing.assert_allclose(np.linalg.norm(gap, axis=1), np.linalg.norm(BESIDE), atol=1e-6)  # rigid
    assert np.abs(gap[:, 1]).max() < 0.01  # both on the one fitted floor (within 1 cm)
    np.testing.assert_allclose(a.positions()[:, :, 1].min(), b.positions()[:, :, 1].min(), atol=0.01)
    # the first person starts at the origin, as alone; placed on their own, both would
    np.testing.assert_allclose(a.root_positions[0, [0, 2]], 0.0, atol=1e-9)
    b_alone, _ = world.to_world(second)
    assert np.linalg.norm(b_alone.root_positions[0, [0, 2]]) < 1e-9 < np.linalg.norm(b.root_positions[0, [0, 2]]) - 1.0


def test_the_floor_is_the_lowest_level_anyone_stands_on():
    """The Sports2D man stands on a box while the woman walks on the ground: with the first
    person 0.5 m up, the second stands on Y = 0 and the first 0.5 m above it."""
    walk = world_walk()
    on_box = to_camera(walk.with_(root_positions=walk.root_positions + [0.0, 0.5, 0.0]))
    on_floor = to_camera(walk.with_(root_positions=walk.root_positions + BESIDE))
    (a, b), _ = world.to_world_shared([on_box, on_floor])
    (alone,), _ = world.to_world_shared([on_floor])
    np.testing.assert_allclose(b.positions()[:, :, 1].min(), alone.positions()[:, :, 1].min(), atol=0.01)
    np.testing.assert_allclose(a.positions()[:, :, 1].min() - b.positions()[:, :, 1].min(), 0.5, atol=0.01)


def _estimate(tilt_deg: float, spread_deg: float = 0.0):
    """A gravity estimate `tilt_deg` from camera +Y toward +Z."""
    from model.gravity import GravityEstimate

    t = np.deg2rad(tilt_deg)
    return GravityEstimate.from_up(np.array([0.0, np.cos(t), np.sin(t)]), spread_deg=spread_deg)


def _tilt_deg(up) -> float:
    return float(np.degrees(np.arctan2(up[2], up[1])))


def test_pool_gravity_weights_people_by_frames_and_spreads_by_disagreement():
    pooled = world.pool_gravity([_estimate(0.0), _estimate(6.0), None], [200, 100, 500])
    assert _tilt_deg(pooled.up) == pytest.approx(2.0, abs=0.01)  # (200 * 0 + 100 * 6) / 300, None skipped
    assert np.linalg.norm(pooled.up) == pytest.approx(1.0)
    # RMS over frames of the angles to the pooled up: sqrt((200 * 2^2 + 100 * 4^2) / 300)
    assert pooled.spread_deg == pytest.approx(np.sqrt((200 * 4 + 100 * 16) / 300), abs=0.02)
    one = _estimate(3.0, spread_deg=1.5)
    assert world.pool_gravity([None, one], [10, 10]) is one
    assert world.pool_gravity([None, None], [10, 10]) is None
    # The scene's edges set everyone's roll and bounded one person's pitch: the pooled estimate
    # keeps both marks; one person without the edges' correction drops them.
    from dataclasses import replace

    a, b = replace(_estimate(0.0), from_lines=("roll",)), replace(_estimate(6.0), from_lines=("pitch", "roll"))
    assert world.pool_gravity([a, b], [100, 100]).from_lines == ("pitch", "roll")
    assert world.pool_gravity([a, a], [100, 100]).from_lines == ("roll",)
    assert world.pool_gravity([a, _estimate(6.0)], [100, 100]).from_lines == ()


def test_with_gravity_world_up_is_the_estimate_and_the_floor_still_the_lowest():
    walk = world_walk()
    on_box = to_camera(walk.with_(root_positions=walk.root_positions + [0.0, 0.5, 0.0]))
    on_floor = to_camera(walk.with_(root_positions=walk.root_positions + BESIDE))
    from test_postprocess_world import CAM_ROT, _gravity_from

    gravity = _gravity_from(CAM_ROT)
    (a, b), align = world.to_world_shared([on_box, on_floor], gravity=gravity)
    assert align.ground_method == "gravity" and align.gravity is gravity
    np.testing.assert_allclose(align.ground_normal, gravity.up, atol=1e-12)
    (alone,), _ = world.to_world_shared([on_floor], gravity=gravity)
    np.testing.assert_allclose(b.positions()[:, :, 1].min(), alone.positions()[:, :, 1].min(), atol=0.01)
    np.testing.assert_allclose(a.positions()[:, :, 1].min() - b.positions()[:, :, 1].min(), 0.5, atol=0.01)


def test_start_at_origin_moves_everyone_together():
    """The first root goes back to X = Z = 0 at frame 0; heights and the people's offsets from
    each other stay (hand-computed)."""
    from model.postprocess.world import start_at_origin

    T = 5
    rot = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (T, 17, 1))
    bones = np.full(10, 0.2)
    first = Motion(bones, rot, np.tile([0.04, 0.9, -0.03], (T, 1)) + np.arange(T)[:, None] * [0.1, 0.0, 0.0],
                   np.zeros((T, 2)), 30.0)
    second = first.with_(root_positions=first.root_positions + [1.0, 0.2, 0.5])
    a, b = start_at_origin([first, second])
    np.testing.assert_allclose(a.root_positions[0], [0.0, 0.9, 0.0])
    np.testing.assert_allclose(a.root_positions[:, 1], first.root_positions[:, 1])
    np.testing.assert_allclose(b.root_positions - a.root_positions, [[1.0, 0.2, 0.5]] * T)
    assert start_at_origin([]) == []


def test_each_person_stands_on_their_own_floor():
    """`own_floor_heights`: the man on a 0.5 m box stands 0.5 m above the shared floor, the walker
    beside him on it; 5 cm of depth error is the same floor (under a tenth of the stature), and a
    person with no contact stays on the shared floor."""
    walk = world_walk()
    on_box = to_camera(walk.with_(root_positions=walk.root_positions + [0.0, 0.5, 0.0]))
    on_floor = to_camera(walk.with_(root_positions=walk.root_positions + BESIDE))
    a_bit_up = to_camera(walk.with_(root_positions=walk.root_positions + BESIDE + [0.5, 0.05, 0.0]))
    never_down = to_camera(walk.with_(contacts=np.zeros_like(walk.contacts)))
    placed, _ = world.to_world_shared([on_box, on_floor, a_bit_up, never_down])
    heights = world.own_floor_heights(placed)
    assert heights[0] == pytest.approx(0.5, abs=1e-6)
    assert heights[1:] == [0.0, 0.0, 0.0]


def test_foot_ik_holds_the_feet_on_their_own_floor():
    """plant_feet(floor_y=...): the man on the 0.5 m box is held exactly as the walker beside him
    on the floor is, 0.5 m higher (their world motions differ by a translation only); held to the
    shared floor instead, foot IK drags him most of the 0.5 m down."""
    from model.postprocess.feet import plant_feet

    walk = world_walk()
    on_box = to_camera(walk.with_(root_positions=walk.root_positions + [0.0, 0.5, 0.0]))
    on_floor = to_camera(walk.with_(root_positions=walk.root_positions + BESIDE))
    (box, ground), _ = world.to_world_shared([on_box, on_floor])
    offset = box.root_positions[0] - ground.root_positions[0]
    assert offset[1] == pytest.approx(0.5, abs=1e-6)
    floor_y = world.own_floor_heights([box, ground])
    held_box = plant_feet(box, floor_y=floor_y[0]).motion
    held_ground = plant_feet(ground, floor_y=floor_y[1]).motion
    np.testing.assert_allclose(held_box.positions(), held_ground.positions() + offset, atol=1e-6)
    contact = np.asarray(box.contacts) > 0.5
    feet_y = held_box.positions()[:, list(S.FEET), 1][contact]
    assert np.median(feet_y) == pytest.approx(0.5 + world.standing_ankle_height(box.bones), abs=0.005)
    dragged = plant_feet(box, floor_y=0.0).motion
    assert np.median(dragged.positions()[:, list(S.FEET), 1][contact]) < 0.2
