"""Shared test fixtures of the NavNet policy tests: a tiny network config and an empty room."""

from __future__ import annotations

import numpy as np

#: A NavNet small enough to build and run in milliseconds (shapes only, nothing learned).
SMALL = dict(planning_steps=3, match_channels=4, map_channels=4, image_channels=(4, 4, 4), image_features=4,
             reward_channels=4, actor_hidden=8)


def open_room(goal=(9, 9)) -> tuple[np.ndarray, np.ndarray]:
    """``(floor_map, goal_map)`` of a 19 x 19 room: border walls only, the goal one-hot."""
    floor = np.zeros((19, 19), np.float32)
    floor[0] = floor[-1] = floor[:, 0] = floor[:, -1] = 1
    goal_map = np.zeros((19, 19), np.float32)
    goal_map[goal] = 1
    return floor, goal_map
