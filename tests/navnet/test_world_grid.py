"""Grid conventions of the NavNet world: headings, step_pose, distances, connectivity."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from examples.navnet.world.grid import (
    FORWARD,
    GRID_SIZE,
    HEADINGS,
    IMAGE_SHAPE,
    NUM_ACTIONS,
    NUM_ORIENTATIONS,
    STAY,
    TURN_LEFT,
    TURN_RIGHT,
    all_pairs_distances,
    bfs_distances,
    is_connected,
    step_pose,
    validate_pose,
)


def test_constants():
    assert (GRID_SIZE, NUM_ORIENTATIONS, NUM_ACTIONS) == (19, 4, 4)
    assert (FORWARD, TURN_LEFT, TURN_RIGHT, STAY) == (0, 1, 2, 3)
    assert IMAGE_SHAPE == (60, 80, 3)
    # east, north (row index decreases), west, south
    assert HEADINGS == ((0, 1), (-1, 0), (0, -1), (1, 0))


def test_turn_left_is_counter_clockwise_on_the_map():
    # On the map (x = j to the right, y = -i up) a left turn rotates the heading by +90 degrees.
    for l in range(4):
        di, dj = HEADINGS[l]
        x, y = dj, -di
        ndi, ndj = HEADINGS[(l + 1) % 4]
        assert (ndj, -ndi) == (-y, x)


def test_step_pose_examples():
    occ = np.zeros((5, 5), bool)
    occ[2, 3] = True
    assert step_pose((2, 2, 0), FORWARD, occ) == ((2, 2, 0), True)  # into the obstacle
    assert step_pose((2, 2, 3), FORWARD, occ) == ((3, 2, 3), False)
    assert step_pose((0, 0, 1), FORWARD, occ) == ((0, 0, 1), True)  # off the grid
    assert step_pose((4, 4, 0), FORWARD, occ) == ((4, 4, 0), True)
    assert step_pose((2, 2, 0), TURN_LEFT, occ) == ((2, 2, 1), False)
    assert step_pose((2, 2, 0), TURN_RIGHT, occ) == ((2, 2, 3), False)
    assert step_pose((2, 2, 3), TURN_LEFT, occ) == ((2, 2, 0), False)
    assert step_pose((2, 2, 0), STAY, occ) == ((2, 2, 0), False)


@given(
    occ=hnp.arrays(bool, (6, 7)),
    i=st.integers(0, 5),
    j=st.integers(0, 6),
    l=st.integers(0, 3),
    action=st.integers(0, 3),
)
def test_step_pose_properties(occ, i, j, l, action):
    (ni, nj, nl), collided = step_pose((i, j, l), action, occ)
    if action == FORWARD:
        di, dj = HEADINGS[l]
        ti, tj = i + di, j + dj
        blocked = not (0 <= ti < 6 and 0 <= tj < 7) or occ[ti, tj]
        assert collided == blocked
        assert (ni, nj, nl) == ((i, j, l) if blocked else (ti, tj, l))
    else:
        assert not collided and (ni, nj) == (i, j)
        assert nl == {TURN_LEFT: (l + 1) % 4, TURN_RIGHT: (l - 1) % 4, STAY: l}[action]


@pytest.mark.parametrize(
    "pose, match",
    [((1, 2), "three integers"), ((1.0, 2, 0), "three integers"), ((19, 0, 0), "outside"), ((1, 1, 4), "orientation"),
     (None, "sequence")],
)
def test_bad_pose(pose, match):
    with pytest.raises(ValueError, match=match):
        validate_pose(pose)
    with pytest.raises(ValueError, match=match):
        step_pose(pose, FORWARD, np.zeros((19, 19), bool))


def test_bad_action_and_grid():
    with pytest.raises(ValueError, match="action"):
        step_pose((1, 1, 0), 4, np.zeros((5, 5), bool))
    with pytest.raises(ValueError, match="action"):
        step_pose((1, 1, 0), True, np.zeros((5, 5), bool))
    with pytest.raises(ValueError, match="2-D"):
        step_pose((1, 1, 0), FORWARD, np.zeros(5, bool))


@given(m=st.integers(1, 8), n=st.integers(1, 8), data=st.data())
def test_bfs_on_empty_grid_is_manhattan(m, n, data):
    si, sj = data.draw(st.integers(0, m - 1)), data.draw(st.integers(0, n - 1))
    dist = bfs_distances(np.zeros((m, n), bool), (si, sj))
    ii, jj = np.mgrid[0:m, 0:n]
    np.testing.assert_array_equal(dist, np.abs(ii - si) + np.abs(jj - sj))


@given(occ=hnp.arrays(bool, (5, 6)))
def test_all_pairs_agrees_with_bfs_and_connectivity(occ):
    if occ.all():
        assert not is_connected(occ)
        return
    cells, dist = all_pairs_distances(occ)
    np.testing.assert_array_equal(cells, np.argwhere(~occ))
    for k in (0, len(cells) - 1):
        np.testing.assert_array_equal(dist[k], bfs_distances(occ, tuple(cells[k]))[~occ])
    assert is_connected(occ) == bool((dist >= 0).all())


def test_bfs_walls_and_bad_source():
    occ = np.zeros((3, 3), bool)
    occ[:, 1] = True
    dist = bfs_distances(occ, (0, 0))
    assert dist[0, 2] == -1 and dist[2, 0] == 2 and dist[1, 1] == -1
    assert not is_connected(occ)
    with pytest.raises(ValueError, match="free cell"):
        bfs_distances(occ, (0, 1))
