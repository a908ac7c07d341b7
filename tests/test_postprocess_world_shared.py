"""world.to_world_shared: people filmed together share one world frame and one floor."""

from __future__ import annotations

import numpy as np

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
