"""Pictures of an evaluated episode: camera view, map with the path and goal, belief, per step.

``evaluate --pictures N`` writes them for the first ``N`` episodes per task as a GIF (every step)
and a PNG (the last step). Each frame has three titled panels and a legend: what the camera
sees; the robot's map with the path so far, the robot (an arrow for its heading) and the goal,
plus the furniture a mapping network marked; and the belief over cells (summed over headings)
with the walls shaded and the true pose marked.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from examples.navnet.world.episodes import task_maps
from examples.navnet.evaluation.rollout import EpisodeResult
from examples.navnet.world.grid import HEADINGS

__all__ = ["COLOURS", "map_cells", "episode_frames", "policy_frames", "save_pictures"]

#: RGB colour of each kind of map cell; the map panel's legend lists them in this order.
COLOURS = {
    "wall": (40, 40, 40),
    "free": (235, 235, 235),
    "marked by the network": (255, 150, 40),
    "path so far": (120, 170, 255),
    "goal": (0, 200, 0),
    "robot (arrow: heading)": (230, 30, 30),
}

#: Frame size in inches at ``_DPI`` dots per inch (880 x 330 pixels).
_FIGSIZE, _DPI = (11.0, 4.125), 80


def map_cells(floor_map: np.ndarray, goal: Sequence[int], poses: np.ndarray,
              planning_map: Optional[np.ndarray] = None) -> np.ndarray:
    """The map panel's cells ``(M, N, 3)`` uint8: walls, free cells, marked cells, path, goal, robot.

    Args:
        floor_map: ``(M, N)`` the robot's map, 1 = occupied.
        goal: the goal cell ``(i, j)``.
        poses: ``(t + 1, 3)`` the poses so far; the last is the robot's.
        planning_map: ``(M, N)`` a mapping network's planner map; the occupied cells it adds
            to the floor map are "marked by the network".
    """
    cells = np.where(floor_map[..., None] > 0.5, COLOURS["wall"], COLOURS["free"]).astype(np.uint8)
    if planning_map is not None:
        cells[(planning_map > 0.5) & (floor_map < 0.5)] = COLOURS["marked by the network"]
    for i, j, _ in poses:
        cells[i, j] = COLOURS["path so far"]
    cells[goal[0], goal[1]] = COLOURS["goal"]
    i, j, _ = poses[-1]
    cells[i, j] = COLOURS["robot (arrow: heading)"]
    return cells


def _heading_marker(heading: int) -> tuple[int, int, float]:
    """A matplotlib triangle marker pointing along ``HEADINGS[heading]`` (rows grow downwards)."""
    drow, dcol = HEADINGS[heading]
    return (3, 0, float(np.degrees(np.arctan2(-drow, dcol))) - 90.0)  # (3, 0, 0) points up


class _EpisodeFigure:
    """One matplotlib figure redrawn for every step (building it once keeps a frame at ~30 ms)."""

    def __init__(self, floor_map: np.ndarray, camera_shape: Optional[tuple], marked: bool, beliefs: bool,
                 summary: str) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import Patch

        self.figure = Figure(figsize=_FIGSIZE, dpi=_DPI)
        self.canvas = FigureCanvasAgg(self.figure)
        self.figure.suptitle(summary, fontsize=11)
        grid = self.figure.add_gridspec(1, 3, width_ratios=(1.25, 1, 1), left=0.02, right=0.93, bottom=0.2,
                                        top=0.84, wspace=0.12)
        self.camera_axes, self.map_axes, self.belief_axes = (self.figure.add_subplot(grid[k]) for k in range(3))
        for axes in (self.camera_axes, self.map_axes, self.belief_axes):
            axes.set_xticks([])
            axes.set_yticks([])
        m, n = floor_map.shape
        if camera_shape is None:
            self.camera = None
            self.camera_axes.set_title("Camera")
            self.camera_axes.text(0.5, 0.5, "no camera\n(the grid stage reads cones)", ha="center", va="center",
                                  transform=self.camera_axes.transAxes, color="0.4")
        else:
            self.camera = self.camera_axes.imshow(np.zeros(camera_shape, np.uint8))
        self.map = self.map_axes.imshow(np.zeros((m, n, 3), np.uint8), interpolation="nearest")
        self.map_axes.set_title("Map: path and goal")
        (self.map_robot,) = self.map_axes.plot([], [], linestyle="none", color="white", markersize=7)
        kinds = [k for k in COLOURS if marked or k != "marked by the network"]
        handles = [Patch(facecolor=np.array(COLOURS[k]) / 255, edgecolor="0.5", label=k) for k in kinds]
        self.map_axes.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=3, fontsize=8,
                             frameon=False, handlelength=1.2, columnspacing=1.0)
        self.belief_axes.set_title("Belief over cells (all headings)")
        if beliefs:
            self.belief = self.belief_axes.imshow(np.zeros((m, n)), cmap="viridis", vmin=0.0, vmax=1.0,
                                                  interpolation="nearest")
            walls = np.zeros((m, n, 4))
            walls[floor_map > 0.5] = (*np.array(COLOURS["wall"]) / 255, 0.6)  # where the belief can never be
            self.belief_axes.imshow(walls, interpolation="nearest")
            colorbar = self.figure.colorbar(self.belief, ax=self.belief_axes, fraction=0.046, pad=0.03)
            colorbar.set_label("probability / its maximum", fontsize=8)
            colorbar.ax.tick_params(labelsize=7)
            (self.belief_robot,) = self.belief_axes.plot([], [], linestyle="none", marker="s", markersize=7,
                                                         markerfacecolor="none", markeredgecolor="red",
                                                         markeredgewidth=1.5, label="true pose")
            self.belief_axes.legend(loc="upper center", bbox_to_anchor=(0.5, -0.02), fontsize=8, frameon=False)
        else:
            self.belief = None
            self.belief_axes.imshow(np.full((m, n), 0.9), cmap="gray", vmin=0.0, vmax=1.0)
            self.belief_axes.text(0.5, 0.5, "no belief recorded", ha="center", va="center",
                                  transform=self.belief_axes.transAxes, color="0.4")

    def draw(self, step: int, steps: int, camera: Optional[np.ndarray], cells: np.ndarray,
             heat: Optional[np.ndarray], pose: Sequence[int]) -> np.ndarray:
        """The frame ``(H, W, 3)`` uint8 of one step."""
        i, j, heading = (int(v) for v in pose)
        if self.camera is not None:
            self.camera.set_data(camera)
            self.camera_axes.set_title(f"Camera, step {step + 1} of {steps}")
        self.map.set_data(cells)
        self.map_robot.set_data([j], [i])
        self.map_robot.set_marker(_heading_marker(heading))
        if self.belief is not None and heat is not None:
            self.belief.set_data(heat)
            self.belief_robot.set_data([j], [i])
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def _summary(result: EpisodeResult) -> str:
    outcome = f"reached the goal in {result.steps} steps" if result.success else f"no goal after {result.steps} steps"
    return f"{outcome}, {result.collisions} collision{'s' if result.collisions != 1 else ''}"


def episode_frames(floor_map: np.ndarray, goal: tuple[int, int], result: EpisodeResult,
                   beliefs: Sequence[np.ndarray], planning_maps: Sequence[np.ndarray] = ()) -> list[np.ndarray]:
    """RGB frames of an episode: camera view, map with path and goal, belief (titled, with legends).

    Args:
        floor_map: ``(M, N)`` robot map.
        goal: goal cell.
        result: the episode (with images when rendered).
        beliefs: one ``(L, M, N)`` belief per step (may be empty).
        planning_maps: one ``(M, N)`` planner map per step of a mapping network (may be
            empty); the cells it added to the floor map are drawn orange.

    Returns:
        uint8 frames ``(H, W, 3)``, one per step, all of one size.
    """
    camera_shape = None if result.images is None else result.images.shape[1:]
    figure = _EpisodeFigure(floor_map, camera_shape, marked=len(planning_maps) > 0, beliefs=len(beliefs) > 0,
                            summary=_summary(result))
    frames = []
    for t in range(result.steps):
        cells = map_cells(floor_map, goal, result.poses[: t + 1], planning_maps[t] if t < len(planning_maps) else None)
        heat = None
        if t < len(beliefs):
            heat = beliefs[t].sum(0)
            heat = heat / max(float(heat.max()), 1e-12)
        camera = None if result.images is None else result.images[t]
        frames.append(figure.draw(t, result.steps, camera, cells, heat, result.poses[t]))
    return frames


def policy_frames(layout, task: str, result: EpisodeResult, policy) -> list[np.ndarray]:
    """:func:`episode_frames` of an episode with what the policy recorded (beliefs, planner maps)."""
    floor, _ = task_maps(layout, task)
    return episode_frames(floor, tuple(layout.goal), result, getattr(policy, "beliefs", []),
                          planning_maps=getattr(policy, "planning_maps", []))


def save_pictures(out: Path, name: str, frames: list[np.ndarray]) -> list[str]:
    """``name.gif`` (every frame) and ``name.png`` (the last) in ``out``; their file names."""
    import imageio.v2 as imageio

    if not frames:
        return []
    gif, png = out / f"{name}.gif", out / f"{name}.png"
    imageio.mimsave(gif, frames, duration=0.25, loop=0)
    imageio.imwrite(png, frames[-1])
    return [gif.name, png.name]
