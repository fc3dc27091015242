"""Top-down pictures of a layout (numpy only): walls, furniture, goal and robot.

Colours: free floor white, walls near-black, furniture on the robot's map (Task B)
dark grey, furniture not on the map (Tasks A, C) orange (drawn for the viewer only),
goal red, robot a blue triangle pointing along its orientation.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .grid import HEADINGS, validate_pose
from .layout import Layout
from .tasks import validate_task

__all__ = ["topdown_image", "upscale", "side_by_side"]

_FREE = (245, 245, 240)
_WALL = (25, 25, 30)
_ON_MAP = (100, 100, 105)
_OFF_MAP = (235, 150, 60)
_GOAL = (220, 40, 40)
_ROBOT = (40, 90, 220)
_GRIDLINE = (215, 215, 210)


def topdown_image(
    layout: Layout, task: Optional[str] = None, pose: Optional[Sequence[int]] = None, cell_px: int = 9
) -> np.ndarray:
    """Draw the layout from above.

    Args:
        layout: the environment.
        task: ``"A"``, ``"B"``, ``"C"`` (how furniture is drawn) or None (like B).
        pose: optional robot pose ``(i, j, l)``.
        cell_px: pixels per cell (>= 3).

    Returns:
        ``(M * cell_px, N * cell_px, 3)`` uint8 RGB.

    Example:
        >>> from examples.navnet.world.layout import generate_layout
        >>> topdown_image(generate_layout(0), "A", (1, 1, 0)).shape
        (171, 171, 3)
    """
    if task is not None:
        validate_task(task)
    if isinstance(cell_px, bool) or not isinstance(cell_px, int) or cell_px < 3:
        raise ValueError(f"cell_px must be an int >= 3, got {cell_px!r}")
    m, n = layout.shape
    cells = np.empty((m, n, 3), dtype=np.uint8)
    cells[:] = _FREE
    cells[layout.walls] = _WALL
    cells[layout.object_mask] = _ON_MAP if task in (None, "B") else _OFF_MAP
    cells[layout.goal] = _GOAL
    img = upscale(cells, cell_px)
    # faint grid lines so cells can be counted
    img[::cell_px, :][(img[::cell_px, :] == _FREE).all(-1)] = _GRIDLINE
    img[:, ::cell_px][(img[:, ::cell_px] == _FREE).all(-1)] = _GRIDLINE
    if pose is not None:
        i, j, l = validate_pose(pose, layout.shape)
        di, dj = HEADINGS[l]
        # triangle: apex ahead of the cell centre, base behind it
        c = np.array([i + 0.5, j + 0.5]) * cell_px
        fwd = np.array([di, dj], dtype=float)
        side = np.array([-dj, di], dtype=float)
        apex = c + fwd * 0.45 * cell_px
        b1 = c - fwd * 0.35 * cell_px + side * 0.35 * cell_px
        b2 = c - fwd * 0.35 * cell_px - side * 0.35 * cell_px
        ys, xs = np.mgrid[i * cell_px : (i + 1) * cell_px, j * cell_px : (j + 1) * cell_px] + 0.5
        pts = np.stack([ys, xs], -1)

        def edge(p, q):
            return (q[0] - p[0]) * (pts[..., 1] - p[1]) - (q[1] - p[1]) * (pts[..., 0] - p[0])

        e1, e2, e3 = edge(apex, b1), edge(b1, b2), edge(b2, apex)
        inside = ((e1 >= 0) & (e2 >= 0) & (e3 >= 0)) | ((e1 <= 0) & (e2 <= 0) & (e3 <= 0))
        block = img[i * cell_px : (i + 1) * cell_px, j * cell_px : (j + 1) * cell_px]
        block[inside] = _ROBOT
    return img


def upscale(image: np.ndarray, factor: int) -> np.ndarray:
    """Nearest-neighbour upscaling of an ``(H, W, C)`` image by an integer factor."""
    if isinstance(factor, bool) or not isinstance(factor, int) or factor < 1:
        raise ValueError(f"factor must be an int >= 1, got {factor!r}")
    return np.repeat(np.repeat(np.asarray(image), factor, axis=0), factor, axis=1)


def side_by_side(images: Sequence[np.ndarray], gap: int = 6, background: int = 255) -> np.ndarray:
    """Place ``(H_k, W_k, 3)`` uint8 images left to right, vertically centred."""
    height = max(im.shape[0] for im in images)
    width = sum(im.shape[1] for im in images) + gap * (len(images) - 1)
    out = np.full((height, width, 3), background, dtype=np.uint8)
    x = 0
    for im in images:
        y = (height - im.shape[0]) // 2
        out[y : y + im.shape[0], x : x + im.shape[1]] = im
        x += im.shape[1] + gap
    return out
