"""Binary cone sensor: the occupancy of the 3 x 3 block of cells in front of the robot.

The clairvoyant expert and the synthetic grid stage observe, instead of a camera image,
nine bits: the occupancy of a cone 3 cells wide and 3 cells deep directly in front of the
robot. Cells that lie off the grid read as occupied, like walls.

Cone layout for a robot at ``(i, j)`` facing heading ``(di, dj)`` with left vector
``(pi, pj)`` (the heading of orientation ``(l + 1) % 4``): bit ``3 * (d - 1) + w`` is the cell
``(i + d * di + s * pi, j + d * dj + s * pj)`` for depth ``d = 1, 2, 3`` and lateral offset
``s = +1, 0, -1`` (left, centre, right from the robot's point of view) at ``w = 0, 1, 2``.
So bits 0-2 are the nearest row, bit 1 is the cell straight ahead.

Example:
    >>> import numpy as np
    >>> occupied = np.zeros((5, 5), dtype=bool)
    >>> occupied[2, 4] = True
    >>> cone_observation(occupied, (2, 1, 0)).reshape(3, 3)  # facing east: (2, 4) is 3 cells ahead
    array([[0., 0., 0.],
           [0., 0., 0.],
           [0., 1., 0.]], dtype=float32)
    >>> cone_observation(occupied, (2, 2, 0)).reshape(3, 3)[1]  # one cell closer: 2nd row
    array([0., 1., 0.], dtype=float32)
"""

from __future__ import annotations

import numpy as np

from examples.navnet.world.grid import HEADINGS, NUM_ORIENTATIONS

__all__ = [
    "CONE_DEPTH",
    "CONE_WIDTH",
    "NUM_CONE_CELLS",
    "CONE_NOISE",
    "cone_offsets",
    "cone_cells",
    "cone_observation",
    "expected_cone_observations",
    "cone_likelihood",
]

CONE_DEPTH = 3
CONE_WIDTH = 3
NUM_CONE_CELLS = CONE_DEPTH * CONE_WIDTH
#: Bit-flip probability of the cone sensor model the expert's filter assumes.
CONE_NOISE = 0.05


def cone_offsets(orientation: int) -> np.ndarray:
    """Cell offsets of the cone relative to the robot's cell.

    Args:
        orientation: heading index in ``[0, 4)`` (0 east, 1 north, 2 west, 3 south).

    Returns:
        int64 array ``(9, 2)`` of ``(di, dj)`` offsets in bit order (see module docstring).

    Example:
        >>> cone_offsets(0)[:3].tolist()  # facing east, nearest row: left (north) to right
        [[-1, 1], [0, 1], [1, 1]]
    """
    if not 0 <= int(orientation) < NUM_ORIENTATIONS:
        raise ValueError(f"orientation must be in [0, {NUM_ORIENTATIONS}), got {orientation}")
    di, dj = HEADINGS[int(orientation)]
    pi, pj = HEADINGS[(int(orientation) + 1) % NUM_ORIENTATIONS]
    offsets = [
        (d * di + s * pi, d * dj + s * pj)
        for d in range(1, CONE_DEPTH + 1)
        for s in (1, 0, -1)
    ]
    return np.asarray(offsets, dtype=np.int64)


def cone_cells(pose) -> np.ndarray:
    """Grid cells covered by the cone of a robot at ``pose``.

    Args:
        pose: ``(i, j, l)`` robot cell and orientation.

    Returns:
        int64 array ``(9, 2)`` of ``(i, j)`` cells in bit order; cells may lie off the grid.

    Example:
        >>> cone_cells((5, 5, 1))[:3].tolist()  # facing north: nearest row, west to east
        [[4, 4], [4, 5], [4, 6]]
    """
    i, j, l = _check_pose(pose)
    return cone_offsets(l) + np.array([i, j], dtype=np.int64)


def cone_observation(occupied, pose) -> np.ndarray:
    """Binary occupancy of the cone in front of the robot.

    Args:
        occupied: bool/float ``(M, N)`` occupancy grid (nonzero = occupied).
        pose: ``(i, j, l)`` robot pose.

    Returns:
        float32 ``(9,)``: 1 where the cone cell is occupied or off the grid, else 0.
    """
    grid = _check_grid(occupied, "occupied")
    cells = cone_cells(pose)
    m, n = grid.shape
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < m) & (cells[:, 1] >= 0) & (cells[:, 1] < n)
    obs = np.ones(NUM_CONE_CELLS, dtype=np.float32)
    obs[inside] = grid[cells[inside, 0], cells[inside, 1]]
    return obs


def expected_cone_observations(occupied) -> np.ndarray:
    """The noise-free cone reading of every state, computed for the whole grid at once.

    Args:
        occupied: bool/float ``(M, N)`` occupancy grid.

    Returns:
        float32 ``(L, M, N, 9)``: ``out[l, i, j]`` equals ``cone_observation(occupied, (i, j, l))``.

    Example:
        >>> occ = np.zeros((4, 4), dtype=bool)
        >>> bool((expected_cone_observations(occ)[0, 1, 1] == cone_observation(occ, (1, 1, 0))).all())
        True
    """
    grid = _check_grid(occupied, "occupied")
    m, n = grid.shape
    pad = CONE_DEPTH
    # Off-grid cells read as occupied, so pad with ones.
    padded = np.ones((m + 2 * pad, n + 2 * pad), dtype=np.float32)
    padded[pad : pad + m, pad : pad + n] = grid
    out = np.empty((NUM_ORIENTATIONS, m, n, NUM_CONE_CELLS), dtype=np.float32)
    for l in range(NUM_ORIENTATIONS):
        for k, (di, dj) in enumerate(cone_offsets(l)):
            out[l, :, :, k] = padded[pad + di : pad + di + m, pad + dj : pad + dj + n]
    return out


def cone_likelihood(observation, occupied, *, noise: float, expected=None) -> np.ndarray:
    """Observation likelihood ``p(o | s)`` of a cone reading for every state.

    Each of the 9 bits is read independently and flipped with probability ``noise``, so
    ``p(o | s) = prod_k (1 - noise)^[o_k = e_k(s)] * noise^[o_k != e_k(s)]`` where ``e(s)`` is the
    noise-free reading at ``s``. ``noise > 0`` keeps the belief from collapsing to zero when the
    map and the world disagree (e.g. unmapped objects).

    Args:
        observation: float/bool ``(9,)`` cone reading.
        occupied: ``(M, N)`` occupancy grid the likelihood is computed on (the sensing map).
        noise: bit flip probability in ``(0, 0.5)``.
        expected: optional precomputed ``expected_cone_observations(occupied)`` ``(L, M, N, 9)``,
            to avoid recomputing it at every step of an episode.

    Returns:
        float32 ``(L, M, N)`` likelihoods (not normalised over states).

    Example:
        >>> occ = np.zeros((5, 5), dtype=bool); occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
        >>> z = cone_likelihood(cone_observation(occ, (2, 2, 0)), occ, noise=0.1)
        >>> z.shape, bool(z[0, 2, 2] == z.max())
        ((4, 5, 5), True)
    """
    if not 0.0 < float(noise) < 0.5:
        raise ValueError(f"noise must be in (0, 0.5), got {noise}")
    obs = np.asarray(observation, dtype=np.float32)
    if obs.shape != (NUM_CONE_CELLS,):
        raise ValueError(f"observation must have shape ({NUM_CONE_CELLS},), got {obs.shape}")
    if expected is None:
        expected = expected_cone_observations(occupied)
    else:
        grid = _check_grid(occupied, "occupied")
        want = (NUM_ORIENTATIONS, *grid.shape, NUM_CONE_CELLS)
        if tuple(expected.shape) != want:
            raise ValueError(f"expected must have shape {want}, got {tuple(expected.shape)}")
    mismatches = np.abs(expected - (obs > 0.5)).sum(axis=-1)
    log_p = mismatches * np.log(noise) + (NUM_CONE_CELLS - mismatches) * np.log1p(-noise)
    return np.exp(log_p).astype(np.float32)


def _check_pose(pose) -> tuple[int, int, int]:
    try:
        i, j, l = (int(v) for v in pose)
    except (TypeError, ValueError):
        raise TypeError(f"pose must be a sequence (i, j, l) of three ints, got {pose!r}") from None
    if not 0 <= l < NUM_ORIENTATIONS:
        raise ValueError(f"pose orientation must be in [0, {NUM_ORIENTATIONS}), got {l}")
    return i, j, l


def _check_grid(occupied, name: str) -> np.ndarray:
    grid = np.asarray(occupied)
    if grid.ndim != 2:
        raise ValueError(f"{name} must be a 2-D (M, N) grid, got shape {grid.shape}")
    return (grid != 0).astype(np.float32)
