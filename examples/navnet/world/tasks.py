"""Task semantics of the paper's three NavNet variants.

=====  ============================  ==============================
Task   furniture collides?           robot's floor map shows
=====  ============================  ==============================
A      no (visual obstruction only)  walls
B      yes                           walls + furniture
C      yes                           walls only
=====  ============================  ==============================

In every task the robot is told the map and the goal but never its initial pose.
"""

from __future__ import annotations

from typing import Union

import numpy as np

from .grid import NUM_ORIENTATIONS, Pose, bfs_distances
from .layout import Layout

__all__ = ["TASKS", "MAX_STEPS", "MAX_EPISODE_STEPS", "validate_task", "floor_map", "collision_grid", "goal_map",
           "sample_start"]

TASKS = ("A", "B", "C")
#: Episode time limit (steps) before truncation.
MAX_STEPS = 100
#: The largest step limit a tool takes (``--max-steps``, ``--tbptt``): a hundred times the default.
MAX_EPISODE_STEPS = 10_000


def validate_task(task: str) -> str:
    """Return ``task`` if it is one of ``TASKS``, else raise a ValueError.

    Example:
        >>> validate_task("B")
        'B'
    """
    if not isinstance(task, str) or task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    return task


def _check_layout(layout: Layout) -> None:
    if not isinstance(layout, Layout):
        raise TypeError(f"layout must be a Layout, got {type(layout).__name__}")


def floor_map(layout: Layout, task: str) -> np.ndarray:
    """The robot's floor map: ``(M, N)`` float32, 1 = occupied as drawn on the map.

    Task A and C: walls only; Task B: walls and furniture.

    Example:
        >>> from examples.navnet.world.layout import generate_layout
        >>> lay = generate_layout(0)
        >>> bool((floor_map(lay, "B") >= floor_map(lay, "A")).all())
        True
    """
    _check_layout(layout)
    validate_task(task)
    grid = layout.walls.copy()
    if task == "B":
        grid |= layout.object_mask
    return grid.astype(np.float32)


def collision_grid(layout: Layout, task: str) -> np.ndarray:
    """Cells the robot cannot enter: ``(M, N)`` bool.

    Task A: walls only (furniture is passable); Task B and C: walls and furniture.
    The clairvoyant expert plans on this grid.

    Example:
        >>> from examples.navnet.world.layout import generate_layout
        >>> lay = generate_layout(0)
        >>> bool((collision_grid(lay, "C") == collision_grid(lay, "B")).all())
        True
    """
    _check_layout(layout)
    validate_task(task)
    grid = layout.walls.copy()
    if task in ("B", "C"):
        grid |= layout.object_mask
    return grid


def goal_map(layout: Layout) -> np.ndarray:
    """One-hot ``(M, N)`` float32 image of the goal cell."""
    _check_layout(layout)
    g = np.zeros(layout.shape, dtype=np.float32)
    g[layout.goal] = 1.0
    return g


def sample_start(layout: Layout, task: str, rng: Union[np.random.Generator, int]) -> Pose:
    """Sample a start pose: a free cell (per ``collision_grid``), not the goal, from which the
    goal is reachable, with a uniformly random orientation.

    Args:
        layout: the environment.
        task: one of ``TASKS``.
        rng: a numpy Generator (advanced in place) or an int seed.

    Returns:
        ``(i, j, l)``.

    Example:
        >>> from examples.navnet.world.layout import generate_layout
        >>> lay = generate_layout(0)
        >>> i, j, l = sample_start(lay, "A", 3)
        >>> bool(collision_grid(lay, "A")[i, j]), (i, j) != lay.goal
        (False, True)
    """
    validate_task(task)
    occupied = collision_grid(layout, task)
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        rng = np.random.default_rng(int(rng))
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator or an int seed, got {type(rng).__name__}")
    dist = bfs_distances(occupied, layout.goal)
    cells = np.argwhere(dist > 0)
    if len(cells) == 0:
        raise ValueError("the layout has no free cell from which the goal is reachable")
    i, j = cells[int(rng.integers(len(cells)))]
    return (int(i), int(j), int(rng.integers(NUM_ORIENTATIONS)))
