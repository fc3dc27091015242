"""The grid world: maps, shortest paths against an independent reference, rollouts, configs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from examples.vin.gridworld import (ACTION_COSTS, ACTIONS, GridworldConfig, follow_policy, sample_environment,
                                    sample_map, shortest_paths)


def reference_distances(grid: np.ndarray, goal) -> np.ndarray:
    """Bellman-Ford by sweeps over all cells and moves (no graph library): distance to the goal."""
    m, n = grid.shape
    dist = np.full((m, n), np.inf)
    dist[tuple(goal)] = 0.0
    changed = True
    while changed:
        changed = False
        for r in range(m):
            for c in range(n):
                if grid[r, c]:
                    continue
                for (dr, dc), cost in zip(ACTIONS, ACTION_COSTS):
                    r2, c2 = r + dr, c + dc
                    if 0 <= r2 < m and 0 <= c2 < n and not grid[r2, c2] and dist[r2, c2] + cost < dist[r, c] - 1e-12:
                        dist[r, c] = dist[r2, c2] + cost
                        changed = True
    return dist


@given(seed=st.integers(0, 2**31 - 1), size=st.sampled_from([8, 16]))
def test_shortest_paths_match_the_reference(seed, size):
    grid, goal = sample_map(np.random.default_rng(seed), GridworldConfig.paper(size))
    dist, action = shortest_paths(grid, goal)
    np.testing.assert_allclose(dist, reference_distances(grid, goal))
    # every expert move goes to a free neighbour one move's cost closer to the goal
    for r, c in np.argwhere(action >= 0):
        r2, c2 = np.array([r, c]) + ACTIONS[action[r, c]]
        assert not grid[r2, c2]
        assert dist[r, c] == pytest.approx(dist[r2, c2] + ACTION_COSTS[action[r, c]])
    assert action[tuple(goal)] == -1 and (action[~np.isfinite(dist)] == -1).all()


@given(seed=st.integers(0, 2**31 - 1), size=st.sampled_from([8, 16, 28]))
def test_maps_follow_the_generator(seed, size):
    config = GridworldConfig.paper(size)
    env = sample_environment(seed, config)
    grid = env.grid
    assert grid.shape == (size, size) and grid.dtype == np.uint8
    assert grid[0].all() and grid[-1].all() and grid[:, 0].all() and grid[:, -1].all()
    assert not grid[tuple(env.goal)]
    assert 1 <= len(env.paths) <= config.trajectories
    starts = {tuple(p[0][0]) for p in env.paths}
    assert len(starts) == len(env.paths)  # distinct starts
    for (path, actions), cost in zip(env.paths, env.costs):
        assert (path[-1] == env.goal).all() and len(actions) == len(path) - 1 >= 1
        np.testing.assert_array_equal(path[1:] - path[:-1], ACTIONS[actions])
        assert cost == pytest.approx(ACTION_COSTS[actions].sum())


def test_environments_are_functions_of_their_seed():
    a, b = sample_environment(11, GridworldConfig.paper(16)), sample_environment(11, GridworldConfig.paper(16))
    np.testing.assert_array_equal(a.grid, b.grid)
    assert all((p[0] == q[0]).all() for p, q in zip(a.paths, b.paths))
    c = sample_environment(12, GridworldConfig.paper(16))
    assert not np.array_equal(a.grid, c.grid)


def test_the_expert_policy_succeeds_and_collisions_count():
    env = sample_environment(3, GridworldConfig.paper(16))
    _, action = shortest_paths(env.grid, env.goal)
    starts = np.array([p[0][0] for p in env.paths])
    limits = np.array([len(p[1]) for p in env.paths])
    out = follow_policy(env.grid, env.goal, np.where(action < 0, 0, action), starts, limits)
    assert out["success"].all()
    np.testing.assert_allclose(out["cost"], env.costs)
    # always north: into the border sooner or later, never the goal below the start row
    north = np.zeros_like(action)
    out = follow_policy(env.grid, env.goal, north, np.array([[env.grid.shape[0] - 2, 1]]), np.array([40]))
    assert out["collisions"][0] >= 1 and not out["success"][0]


@pytest.mark.parametrize("kwargs, match", [
    ({"size": 3}, "size"), ({"max_obstacles": 0}, "max_obstacles"), ({"max_obstacle_size": 0}, "max_obstacle_size"),
    ({"trajectories": 0}, "trajectories"), ({"size": 8.0}, "size"),
])
def test_bad_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GridworldConfig(**kwargs)
    if "size" not in kwargs:
        return
    with pytest.raises(ValueError, match="8, 16 and 28"):
        GridworldConfig.paper(10)
