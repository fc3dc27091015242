"""What an episode is, for the three NavNet tasks and the synthetic grid stage.

The paper's curriculum starts in "synthetic grids that share the underlying structure of
planning, but only involve simple binary observations" (QMDP-net's grid domain). Task
``"grid"`` is that stage: a random 19 x 19 obstacle grid (border walls, obstacle probability
0.25, the largest 4-connected free region kept), no furniture, no images; the map shows every
obstacle and every obstacle collides. Its environments are ``Layout`` objects too (walls only),
so the expert, the rollout and the dataset treat all four tasks alike.

Example:
    >>> lay = make_layout("grid", 3)
    >>> floor, collide = task_maps(lay, "grid")
    >>> floor.shape, bool((floor == collide).all()), lay == make_layout("grid", 3)
    ((19, 19), True, True)
"""

from __future__ import annotations

import numpy as np

from examples.navnet.world.grid import GRID_SIZE, NUM_ORIENTATIONS, bfs_distances
from examples.navnet.world.layout import Layout, generate_layout
from examples.navnet.world import tasks as world_tasks

__all__ = ["GRID_TASK", "ALL_TASKS", "OBSTACLE_PROBABILITY", "make_layout", "generate_grid_layout", "task_maps", "sample_start",
           "sampling_seed"]

GRID_TASK = "grid"
#: Every task name the expert, the rollout and the dataset understand.
ALL_TASKS = (GRID_TASK, "A", "B", "C")
OBSTACLE_PROBABILITY = 0.25


def check_task(task: str) -> str:
    """Return ``task`` if it is one of ``ALL_TASKS``, else raise ValueError."""
    if task not in ALL_TASKS:
        raise ValueError(f"task must be one of {ALL_TASKS}, got {task!r}")
    return task


def generate_grid_layout(seed: int, size: int = GRID_SIZE) -> Layout:
    """A random synthetic obstacle grid as a pure function of ``seed``.

    Border cells are walls; interior cells are obstacles with probability 0.25; only the
    largest 4-connected free region is kept free. The goal is a free cell drawn among those
    whose mean path distance to the other free cells is in the top quarter (far goals, as for
    the 3-D layouts).

    Args:
        seed: non-negative int.
        size: grid side (>= 5).

    Returns:
        ``Layout`` with ``objects=()``.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    rng = np.random.default_rng([int(seed), 0x67726964])  # a stream distinct from generate_layout's
    while True:
        walls = rng.random((size, size)) < OBSTACLE_PROBABILITY
        walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
        free = np.argwhere(~walls)
        if len(free) == 0:
            continue
        # Keep the largest connected region: flood from each unlabelled free cell.
        best = None
        seen = np.zeros_like(walls)
        for i, j in free:
            if seen[i, j]:
                continue
            region = bfs_distances(walls, (int(i), int(j))) >= 0
            seen |= region
            if best is None or region.sum() > best.sum():
                best = region
        if best.sum() >= size * size // 4:
            break
    walls = ~best
    cells = [tuple(int(v) for v in c) for c in np.argwhere(best)]
    mean_dist = np.array([bfs_distances(walls, c)[best].mean() for c in cells])
    far = [c for c, d in zip(cells, mean_dist) if d >= np.quantile(mean_dist, 0.75)]
    goal = far[int(rng.integers(len(far)))]
    return Layout(seed=int(seed), walls=walls, objects=(), goal=goal)


def make_layout(task: str, seed: int) -> Layout:
    """The environment of ``seed`` for ``task`` (3-D layouts for A-C, obstacle grids for "grid")."""
    if check_task(task) == GRID_TASK:
        return generate_grid_layout(seed)
    return generate_layout(seed)


def task_maps(layout: Layout, task: str) -> tuple[np.ndarray, np.ndarray]:
    """The robot's floor map and the collision grid of ``layout`` under ``task``.

    Returns:
        ``(floor_map float32 (M, N), collision bool (M, N))``.
    """
    if check_task(task) == GRID_TASK:
        walls = np.asarray(layout.walls, dtype=bool)
        return walls.astype(np.float32), walls.copy()
    return (
        np.asarray(world_tasks.floor_map(layout, task), dtype=np.float32),
        np.asarray(world_tasks.collision_grid(layout, task), dtype=bool),
    )


def sample_start(layout: Layout, task: str, rng: np.random.Generator) -> tuple[int, int, int]:
    """A start pose: a free cell (of the collision grid), not the goal, reachable, random heading."""
    if check_task(task) != GRID_TASK:
        return tuple(int(v) for v in world_tasks.sample_start(layout, task, rng))
    _, collide = task_maps(layout, task)
    reach = bfs_distances(collide, layout.goal) > 0
    cells = np.argwhere(reach)
    i, j = cells[int(rng.integers(len(cells)))]
    return (int(i), int(j), int(rng.integers(NUM_ORIENTATIONS)))


def sampling_seed(seed: int, episode: int, stream: int = 0) -> int:
    """The seed of a sampled policy's actions in episode ``episode`` of environment ``seed``.

    One per episode, so sampled episodes do not depend on the order they ran in, nor on how
    they fell to worker processes; each ``stream`` is an independent set.

    Example:
        >>> sampling_seed(7, 0) == sampling_seed(7, 0) != sampling_seed(7, 0, stream=1)
        True
    """
    return int(np.random.SeedSequence([int(seed), 0x73616D70, int(episode), int(stream)]).generate_state(1)[0])
