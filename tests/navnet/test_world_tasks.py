"""Task A/B/C semantics: what the map shows and what collides."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from examples.navnet.world.grid import FORWARD, bfs_distances, step_pose
from examples.navnet.world.layout import Layout, PlacedObject, generate_layout
from examples.navnet.world.tasks import MAX_STEPS, TASKS, collision_grid, floor_map, goal_map, sample_start


def corridor_with_chair():
    """A 3 x 5 free corridor, a chair in the middle cell (2, 3); goal at the far end."""
    walls = np.ones((5, 7), bool)
    walls[1:4, 1:6] = False
    return Layout(0, walls, (PlacedObject("chair", (2, 3)),), goal=(2, 5))


def test_constants():
    assert TASKS == ("A", "B", "C") and MAX_STEPS == 100


def test_maps_and_collisions_per_task():
    lay = corridor_with_chair()
    walls = lay.walls
    with_objects = walls | lay.object_mask
    expected_map = {"A": walls, "B": with_objects, "C": walls}
    expected_collision = {"A": walls, "B": with_objects, "C": with_objects}
    for task in TASKS:
        fmap = floor_map(lay, task)
        assert fmap.dtype == np.float32 and fmap.shape == walls.shape
        np.testing.assert_array_equal(fmap, expected_map[task].astype(np.float32))
        grid = collision_grid(lay, task)
        assert grid.dtype == bool
        np.testing.assert_array_equal(grid, expected_collision[task])


def test_walking_into_furniture():
    lay = corridor_with_chair()
    # Task A: the chair is visual only, the robot walks through its cell.
    assert step_pose((2, 2, 0), FORWARD, collision_grid(lay, "A")) == ((2, 3, 0), False)
    # Tasks B and C: it collides, whether or not the map shows it.
    for task in ("B", "C"):
        assert step_pose((2, 2, 0), FORWARD, collision_grid(lay, task)) == ((2, 2, 0), True)
    assert floor_map(lay, "C")[2, 3] == 0 and floor_map(lay, "B")[2, 3] == 1


@settings(max_examples=25)
@given(seed=st.integers(0, 10_000), task=st.sampled_from(TASKS), start_seed=st.integers(0, 2**32 - 1))
def test_sample_start(seed, task, start_seed):
    lay = generate_layout(seed)
    i, j, l = sample_start(lay, task, np.random.default_rng(start_seed))
    occupied = collision_grid(lay, task)
    assert not occupied[i, j] and (i, j) != lay.goal and 0 <= l < 4
    assert bfs_distances(occupied, lay.goal)[i, j] > 0
    assert sample_start(lay, task, start_seed) == sample_start(lay, task, np.random.default_rng(start_seed))


def test_starts_cover_the_free_space():
    lay = generate_layout(5)
    rng = np.random.default_rng(0)
    starts = {sample_start(lay, "A", rng) for _ in range(3000)}
    free = (~collision_grid(lay, "A")).sum() - 1
    assert len({s[:2] for s in starts}) >= 0.95 * free
    assert {s[2] for s in starts} == {0, 1, 2, 3}
    # Task A may start on furniture (passable), B may not.
    assert any(lay.object_mask[s[:2]] for s in starts)
    assert not any(lay.object_mask[sample_start(lay, "B", rng)[:2]] for _ in range(300))


def test_goal_map():
    lay = corridor_with_chair()
    g = goal_map(lay)
    assert g.dtype == np.float32 and g.sum() == 1 and g[2, 5] == 1


@pytest.mark.parametrize("task", ["D", "a", None, 1])
def test_unknown_task(task):
    lay = corridor_with_chair()
    for fn in (floor_map, collision_grid):
        with pytest.raises(ValueError, match="task must be one of"):
            fn(lay, task)
    with pytest.raises(ValueError, match="task must be one of"):
        sample_start(lay, task, 0)


def test_bad_layout_and_rng():
    with pytest.raises(TypeError, match="Layout"):
        floor_map(np.zeros((5, 5)), "A")
    with pytest.raises(TypeError, match="rng"):
        sample_start(corridor_with_chair(), "A", "seed")
