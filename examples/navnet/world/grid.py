"""Grid conventions of the NavNet world: cells, orientations, actions and moves.

Convention:
    The map is a ``(M, N)`` grid (``GRID_SIZE x GRID_SIZE`` = 19 x 19 for generated
    layouts). Cell ``(i, j)``: ``i`` is the row (0 at the top of the map image),
    ``j`` the column. Orientations are counter-clockwise: 0 = east (+j),
    1 = north (-i), 2 = west (-j), 3 = south (+i). A pose is ``(i, j, l)``.
    Actions: 0 = forward, 1 = turn left (``l -> (l + 1) % 4``),
    2 = turn right (``l -> (l - 1) % 4``), 3 = stay.

    In the 3-D scene the column axis is world ``+x`` and the row axis is world
    ``-y``, so orientation ``l`` has the yaw ``l * pi / 2`` about ``+z``.
"""

from __future__ import annotations

from collections import deque
from typing import Sequence

import numpy as np

__all__ = [
    "GRID_SIZE",
    "NUM_ORIENTATIONS",
    "NUM_ACTIONS",
    "FORWARD",
    "TURN_LEFT",
    "TURN_RIGHT",
    "STAY",
    "ACTION_NAMES",
    "HEADINGS",
    "IMAGE_SHAPE",
    "Pose",
    "validate_pose",
    "step_pose",
    "bfs_distances",
    "is_connected",
    "free_regions",
    "all_pairs_distances",
]

GRID_SIZE = 19
NUM_ORIENTATIONS = 4
NUM_ACTIONS = 4
FORWARD = 0
TURN_LEFT = 1
TURN_RIGHT = 2
STAY = 3
ACTION_NAMES = ("forward", "turn_left", "turn_right", "stay")
#: ``(di, dj)`` of one forward move per orientation: east, north, west, south.
HEADINGS = ((0, 1), (-1, 0), (0, -1), (1, 0))
#: Camera image shape ``(H, W, 3)``, uint8 RGB.
IMAGE_SHAPE = (60, 80, 3)

Pose = tuple[int, int, int]


def _as_occupied(occupied: np.ndarray, name: str = "occupied") -> np.ndarray:
    occupied = np.asarray(occupied)
    if occupied.ndim != 2:
        raise ValueError(f"{name} must be a 2-D (M, N) grid, got shape {occupied.shape}")
    return occupied.astype(bool, copy=False)


def validate_pose(pose: Sequence[int], shape: tuple[int, int] = (GRID_SIZE, GRID_SIZE)) -> Pose:
    """Check a pose ``(i, j, l)`` against a grid shape and return it as ints.

    Args:
        pose: ``(i, j, l)`` with ``0 <= i < M``, ``0 <= j < N``, ``0 <= l < 4``.
        shape: grid shape ``(M, N)``.

    Returns:
        The pose as a tuple of Python ints.

    Raises:
        ValueError: if the pose is not three integers inside the grid.

    Example:
        >>> validate_pose((3, 4, 1))
        (3, 4, 1)
    """
    try:
        values = tuple(pose)
    except TypeError:
        raise ValueError(f"pose must be a sequence (i, j, l), got {pose!r}") from None
    if len(values) != 3 or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in values):
        raise ValueError(f"pose must be three integers (i, j, l), got {pose!r}")
    i, j, l = (int(v) for v in values)
    if not (0 <= i < shape[0] and 0 <= j < shape[1]):
        raise ValueError(f"pose cell ({i}, {j}) lies outside the {shape[0]} x {shape[1]} grid")
    if not 0 <= l < NUM_ORIENTATIONS:
        raise ValueError(f"pose orientation must be in 0..{NUM_ORIENTATIONS - 1}, got {l}")
    return (i, j, l)


def step_pose(pose: Sequence[int], action: int, occupied: np.ndarray) -> tuple[Pose, bool]:
    """Apply one deterministic action to a pose.

    A forward move into an occupied cell (or off the grid) leaves the pose
    unchanged and counts as a collision; turns and stay never collide.

    Args:
        pose: ``(i, j, l)``.
        action: one of ``FORWARD, TURN_LEFT, TURN_RIGHT, STAY``.
        occupied: ``(M, N)`` bool grid of cells the robot cannot enter.

    Returns:
        ``(new_pose, collided)``.

    Raises:
        ValueError: on a bad pose, action or grid.

    Example:
        >>> occ = np.zeros((5, 5), bool); occ[2, 3] = True
        >>> step_pose((2, 2, 0), FORWARD, occ)
        ((2, 2, 0), True)
        >>> step_pose((2, 2, 1), FORWARD, occ)
        ((1, 2, 1), False)
        >>> step_pose((2, 2, 0), TURN_RIGHT, occ)
        ((2, 2, 3), False)
    """
    occupied = _as_occupied(occupied)
    i, j, l = validate_pose(pose, occupied.shape)
    if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not 0 <= action < NUM_ACTIONS:
        raise ValueError(f"action must be an int in 0..{NUM_ACTIONS - 1}, got {action!r}")
    action = int(action)
    if action == TURN_LEFT:
        return (i, j, (l + 1) % NUM_ORIENTATIONS), False
    if action == TURN_RIGHT:
        return (i, j, (l - 1) % NUM_ORIENTATIONS), False
    if action == STAY:
        return (i, j, l), False
    di, dj = HEADINGS[l]
    ni, nj = i + di, j + dj
    if not (0 <= ni < occupied.shape[0] and 0 <= nj < occupied.shape[1]) or occupied[ni, nj]:
        return (i, j, l), True
    return (ni, nj, l), False


def bfs_distances(occupied: np.ndarray, source: tuple[int, int]) -> np.ndarray:
    """Shortest 4-connected path lengths (in cells) from ``source`` over free cells.

    Args:
        occupied: ``(M, N)`` bool grid, True = blocked.
        source: ``(i, j)`` start cell (must be free).

    Returns:
        ``(M, N)`` int64 distances; -1 for blocked or unreachable cells.

    Example:
        >>> occ = np.zeros((3, 3), bool); occ[1, 1] = True
        >>> bfs_distances(occ, (0, 0))[2, 2]
        np.int64(4)
    """
    occupied = _as_occupied(occupied)
    m, n = occupied.shape
    si, sj = int(source[0]), int(source[1])
    if not (0 <= si < m and 0 <= sj < n) or occupied[si, sj]:
        raise ValueError(f"source {source!r} must be a free cell of the {m} x {n} grid")
    # Plain Python lists: element access on numpy arrays is several times slower here.
    occ = occupied.tolist()
    dist = [[-1] * n for _ in range(m)]
    dist[si][sj] = 0
    queue = deque([(si, sj)])
    while queue:
        ci, cj = queue.popleft()
        d = dist[ci][cj] + 1
        for di, dj in HEADINGS:
            ni, nj = ci + di, cj + dj
            if 0 <= ni < m and 0 <= nj < n and not occ[ni][nj] and dist[ni][nj] < 0:
                dist[ni][nj] = d
                queue.append((ni, nj))
    return np.array(dist, dtype=np.int64)


def all_pairs_distances(occupied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shortest 4-connected path lengths between all free cells.

    Args:
        occupied: ``(M, N)`` bool grid, True = blocked.

    Returns:
        ``(cells, dist)``: ``cells (F, 2)`` int64 free cells in row-major order and
        ``dist (F, F)`` int64 path lengths, -1 where unreachable.

    Example:
        >>> occ = np.zeros((2, 2), bool); occ[0, 1] = True
        >>> cells, dist = all_pairs_distances(occ)
        >>> dist.tolist()
        [[0, 1, 2], [1, 0, 1], [2, 1, 0]]
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import shortest_path

    occupied = _as_occupied(occupied)
    m, n = occupied.shape
    free = ~occupied
    index = np.full((m, n), -1, dtype=np.int64)
    cells = np.argwhere(free)
    index[free] = np.arange(len(cells))
    rows, cols = [], []
    for a, b in ((index[:, :-1], index[:, 1:]), (index[:-1, :], index[1:, :])):
        both = (a >= 0) & (b >= 0)
        rows.append(a[both])
        cols.append(b[both])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r)), (r, c)), shape=(len(cells), len(cells))).tocsr()
    dist = shortest_path(graph, method="D", directed=False, unweighted=True)
    dist = np.where(np.isinf(dist), -1, dist).astype(np.int64)
    return cells.astype(np.int64), dist


def free_regions(occupied: np.ndarray) -> int:
    """Number of 4-connected regions of free cells (flood fill).

    Example:
        >>> occ = np.zeros((3, 3), bool); occ[:, 1] = True
        >>> free_regions(occ)
        2
    """
    from scipy.ndimage import label

    return int(label(~_as_occupied(occupied))[1])  # default structure: 4-connectivity


def is_connected(occupied: np.ndarray) -> bool:
    """Whether all free cells form one 4-connected region (flood fill).

    Example:
        >>> occ = np.zeros((3, 3), bool); occ[:, 1] = True
        >>> is_connected(occ)
        False
    """
    return free_regions(occupied) == 1
