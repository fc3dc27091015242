"""Pictures of an evaluated episode: camera view | map with the path | belief heatmap, per step.

``evaluate --pictures N`` writes them for the first ``N`` episodes per task as a GIF (every step)
and a PNG (the last step); a mapping network's map also shows the furniture it marked (orange).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from examples.common.pictures import save_pictures, upscale as _upscale
from examples.navnet.episodes import task_maps
from examples.navnet.rollout import EpisodeResult

__all__ = ["episode_frames", "policy_frames", "save_pictures"]


def episode_frames(floor_map: np.ndarray, goal: tuple[int, int], result: EpisodeResult,
                   beliefs: Sequence[np.ndarray], cell: int = 10,
                   planning_maps: Sequence[np.ndarray] = ()) -> list[np.ndarray]:
    """RGB frames of an episode: camera view | map with path and pose | belief heatmap.

    Args:
        floor_map: ``(M, N)`` robot map.
        goal: goal cell.
        result: the episode (with images when rendered).
        beliefs: one ``(L, M, N)`` belief per step (may be empty).
        cell: pixels per grid cell.
        planning_maps: one ``(M, N)`` planner map per step of a mapping network (may be
            empty); the cells it added to the floor map are drawn orange.

    Returns:
        uint8 frames ``(H, W, 3)``, one per step.
    """
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    m, n = floor_map.shape
    frames = []
    base = np.where(floor_map[..., None] > 0.5, 40, 235).astype(np.uint8).repeat(3, axis=2)
    for t in range(result.steps):
        panel_map = base.copy()
        if t < len(planning_maps):
            panel_map[(planning_maps[t] > 0.5) & (floor_map < 0.5)] = (255, 150, 40)
        for (i, j, _) in result.poses[: t + 1]:
            panel_map[i, j] = (120, 170, 255)
        panel_map[goal[0], goal[1]] = (0, 200, 0)
        i, j, _ = result.poses[t]
        panel_map[i, j] = (230, 30, 30)
        panel_map = _upscale(panel_map, cell)
        if t < len(beliefs):
            heat = beliefs[t].sum(0)
            heat = heat / max(float(heat.max()), 1e-12)
            panel_belief = (cmap(heat)[..., :3] * 255).astype(np.uint8)
            panel_belief[i, j] = (230, 30, 30)
            panel_belief = _upscale(panel_belief, cell)
        else:
            panel_belief = np.zeros_like(panel_map)
        height = panel_map.shape[0]
        if result.images is not None:
            cam = result.images[t]
            factor = max(1, height // cam.shape[0])
            cam = _upscale(cam, factor)
        else:
            cam = np.zeros((height, height * 4 // 3, 3), np.uint8)
        canvas_h = max(height, cam.shape[0])
        pad = lambda x: np.pad(x, ((0, canvas_h - x.shape[0]), (0, 4), (0, 0)), constant_values=255)  # noqa: E731
        frames.append(np.concatenate([pad(cam), pad(panel_map), pad(panel_belief)], axis=1))
    return frames


def policy_frames(layout, task: str, result: EpisodeResult, policy) -> list[np.ndarray]:
    """:func:`episode_frames` of an episode with what the policy recorded (beliefs, planner maps)."""
    floor, _ = task_maps(layout, task)
    return episode_frames(floor, tuple(layout.goal), result, getattr(policy, "beliefs", []),
                          planning_maps=getattr(policy, "planning_maps", []))
