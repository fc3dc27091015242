"""Raster pictures of grid episodes that NavNet and the QMDP-net example share.

Frames are uint8 RGB arrays: :func:`grid_panel` draws a map with a path, :func:`belief_panel` a
belief heatmap, :func:`side_by_side` joins panels, and :func:`save_pictures` writes an episode's
frames as a GIF (every step) and a PNG (the last step).

Example:
    >>> import numpy as np
    >>> grid = np.zeros((4, 4), bool); grid[0] = True
    >>> panel = grid_panel(grid, (3, 3), [(1, 1), (2, 1)], cell=2)
    >>> panel.shape, panel.dtype
    ((8, 8, 3), dtype('uint8'))
    >>> side_by_side([panel, belief_panel(np.full((4, 4), 1 / 16), cell=2)]).shape
    (8, 20, 3)
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["upscale", "grid_panel", "belief_panel", "side_by_side", "save_pictures"]

PATH = (120, 170, 255)
ROBOT = (230, 30, 30)
GOAL = (0, 200, 0)


def upscale(image: np.ndarray, factor: int) -> np.ndarray:
    """Each pixel as a ``factor x factor`` block."""
    return np.repeat(np.repeat(image, factor, axis=0), factor, axis=1)


def grid_panel(obstacles: np.ndarray, goal: tuple[int, int], path: Sequence[tuple[int, int]], cell: int = 10,
               marks: np.ndarray | None = None, mark_colour: tuple[int, int, int] = (255, 150, 40)) -> np.ndarray:
    """A map: obstacles dark, the cells of ``path`` light blue, its last cell red, the goal green.

    Args:
        obstacles: bool ``(M, N)``.
        goal: goal cell.
        path: visited cells in order (may be empty).
        cell: pixels per grid cell.
        marks: optional bool ``(M, N)`` of free cells drawn in ``mark_colour`` (e.g. NavNet's added furniture).
    """
    obstacles = np.asarray(obstacles) > 0.5
    panel = np.where(obstacles[..., None], 40, 235).astype(np.uint8).repeat(3, axis=2)
    if marks is not None:
        panel[np.asarray(marks) & ~obstacles] = mark_colour
    for i, j in path:
        panel[i, j] = PATH
    panel[goal[0], goal[1]] = GOAL
    if len(path):
        panel[path[-1][0], path[-1][1]] = ROBOT
    return upscale(panel, cell)


def belief_panel(belief: np.ndarray, cell: int = 10, robot: tuple[int, int] | None = None) -> np.ndarray:
    """A belief ``(M, N)`` (or ``(L, M, N)``, summed over ``L``) as a viridis heatmap scaled to its maximum."""
    from matplotlib import colormaps

    heat = np.asarray(belief, dtype=np.float64)
    if heat.ndim == 3:
        heat = heat.sum(0)
    heat = heat / max(float(heat.max()), 1e-12)
    panel = (colormaps["viridis"](heat)[..., :3] * 255).astype(np.uint8)
    if robot is not None:
        panel[robot[0], robot[1]] = ROBOT
    return upscale(panel, cell)


def side_by_side(panels: Sequence[np.ndarray], gap: int = 4) -> np.ndarray:
    """Panels left to right on a white background, top-aligned, ``gap`` pixels apart."""
    height = max(p.shape[0] for p in panels)
    pad = lambda x: np.pad(x, ((0, height - x.shape[0]), (0, gap), (0, 0)), constant_values=255)  # noqa: E731
    return np.concatenate([pad(p) for p in panels], axis=1)[:, :-gap] if gap else np.concatenate(panels, axis=1)


def save_pictures(out: Path, name: str, frames: list[np.ndarray], duration: float = 0.25) -> list[str]:
    """Write ``out/name.gif`` (every frame) and ``out/name.png`` (the last); returns the file names."""
    import imageio.v2 as imageio

    if not frames:
        return []
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    gif, png = out / f"{name}.gif", out / f"{name}.png"
    imageio.mimsave(gif, frames, duration=duration, loop=0)
    imageio.imwrite(png, frames[-1])
    return [gif.name, png.name]
