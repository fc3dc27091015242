"""From a collated batch of trajectories to the network's inputs."""

from __future__ import annotations

import torch

from examples.navnet.model.config import NavNetConfig

__all__ = ["batch_inputs"]


def batch_inputs(batch: dict, config: NavNetConfig) -> tuple[torch.Tensor, ...]:
    """(map, goal, observations, executed actions, mask) of a collated batch for ``config``'s observation type."""
    if config.observation == "image":
        if "images" not in batch:
            raise ValueError("the network reads camera images but the dataset has none "
                             "(generate it for task A, B or C, or train --task grid)")
        obs = batch["images"]
    else:
        obs = batch["observations"]
    return batch["map"], batch["goal"], obs, batch["actions"], batch["mask"]
