"""The local section of the plan around the robot, in the robot's own frame.

The paper's Task C actor sees the plan only as q(a), "the value of the immediate next step",
and the paper names this as the reason the actor cannot choose a way round furniture that is
not on the map (Sec. V); its proposed remedy is "a larger local section of the high-level
plan". :func:`plan_section` is that section: the planned values of the cells in a
``window x window`` square around the robot, rotated so that "ahead" is always up, and
averaged under the belief over where the robot is and which way it faces.
"""

from __future__ import annotations

from functools import lru_cache

import torch
from torch.nn import functional as F

from ..world.grid import HEADINGS

__all__ = ["cell_values", "egocentric_offsets", "plan_section"]


def cell_values(q_values: torch.Tensor) -> torch.Tensor:
    """Value of each cell under the plan: ``max`` over actions and orientations of Q.

    Args:
        q_values: ``(B, A, L, M, N)`` from the planner.

    Returns:
        ``(B, M, N)``.
    """
    return q_values.amax(dim=(1, 2))


@lru_cache(maxsize=None)
def egocentric_offsets(window: int) -> torch.Tensor:
    """Grid offsets ``(drow, dcol)`` of every cell of the egocentric window, per heading.

    The window's row ``i`` lies ``r - i`` cells ahead of the robot and column ``j`` lies
    ``j - r`` cells to its right (``r = window // 2``): the robot sits in the centre facing
    up. Headings follow :data:`examples.navnet.world.grid.HEADINGS` (east, north, west, south).

    Returns:
        int64 ``(4, window * window, 2)``.

    Example:
        >>> egocentric_offsets(3)[0, 1].tolist()  # facing east, the cell ahead is one column east
        [0, 1]
        >>> egocentric_offsets(3)[1, 5].tolist()  # facing north, the cell to the right is east
        [0, 1]
    """
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be a positive odd int, got {window}")
    r = window // 2
    out = torch.zeros(len(HEADINGS), window * window, 2, dtype=torch.long)
    for heading, (fr, fc) in enumerate(HEADINGS):
        left_r, left_c = HEADINGS[(heading + 1) % len(HEADINGS)]  # a quarter turn left of ahead
        for i in range(window):
            for j in range(window):
                ahead, right = r - i, j - r
                out[heading, i * window + j] = torch.tensor([ahead * fr - right * left_r, ahead * fc - right * left_c])
    return out


def plan_section(belief: torch.Tensor, values: torch.Tensor, window: int) -> torch.Tensor:
    """Belief-weighted egocentric window of cell values, centred over the window.

    ``section[e] = sum_{l, m, n} b(l, m, n) V((m, n) + offset_l(e))`` with the offsets of
    :func:`egocentric_offsets`; cells off the grid count as the lowest value on it. The mean
    over the window is subtracted (the level of V carries no direction, cf. ``center_values``).

    Args:
        belief: probabilities ``(..., 4, M, N)`` (any leading dims, e.g. ``(B, T)``).
        values: ``(B, M, N)`` cell values (:func:`cell_values`); ``B`` is the first dim of ``belief``.
        window: odd side of the square.

    Returns:
        ``(..., window * window)``, row-major in the robot's frame (first row = farthest ahead).

    Example:
        >>> values = torch.zeros(1, 5, 5); values[0, 2, 3] = 1.0  # one valuable cell east of the centre
        >>> belief = torch.zeros(1, 4, 5, 5); belief[0, 0, 2, 2] = 1.0  # at the centre, facing east
        >>> section = plan_section(belief, values, 3).view(3, 3)
        >>> int(section.argmax())  # the window cell straight ahead
        1
    """
    lead = belief.shape[:-3]
    if belief.dim() < 4 or belief.shape[-3] != len(HEADINGS):
        raise ValueError(f"belief must have shape (..., {len(HEADINGS)}, M, N), got {tuple(belief.shape)}")
    if values.dim() != 3 or values.shape[0] != belief.shape[0] or values.shape[1:] != belief.shape[-2:]:
        raise ValueError(f"values must have shape (B, M, N) = ({belief.shape[0]}, {belief.shape[-2]}, "
                         f"{belief.shape[-1]}), got {tuple(values.shape)}")
    offsets = egocentric_offsets(window).to(belief.device)
    r = window // 2
    b, m, n = values.shape
    lowest = values.flatten(1).amin(1).view(b, 1, 1)
    padded = F.pad((values - lowest)[:, None], (r, r, r, r))  # off the grid = the lowest value
    # patches[b, (i, j), (m, n)] = V(m + i - r, n + j - r): every allocentric window at once.
    patches = F.unfold(padded, window).view(b, window * window, m * n)
    flat = belief.reshape(b, -1, len(HEADINGS), m * n)  # (B, T', 4, M N)
    per_heading = torch.einsum("bpk,btlk->btlp", patches, flat)  # (B, T', 4, w w)
    index = (offsets[..., 0] + r) * window + (offsets[..., 1] + r)  # (4, w w): ego cell -> allocentric
    section = per_heading.gather(-1, index.expand(*per_heading.shape[:2], -1, -1)).sum(2)
    section = section - section.mean(-1, keepdim=True)
    return section.reshape(*lead, window * window)
