"""A NavNet on a few steps of the NavNet-A-v0 environment (untrained weights)."""

import sys
from pathlib import Path

import gymnasium
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # examples/ lives in the checkout
import examples.navnet.world  # noqa: F401  (registers the NavNet-*-v0 ids)
from examples.navnet.model.config import config_for_task
from examples.navnet.model.navnet import NavNet

torch.manual_seed(0)
env = gymnasium.make("NavNet-A-v0")
obs, info = env.reset(seed=0, options={"layout_seed": 3})
images, actions = [], []
for action in [1, 0, 0, 2, 0]:  # turn left, forward, forward, turn right, forward
    images.append(obs["image"])
    actions.append(action)
    obs, reward, terminated, truncated, info = env.step(action)
env.close()

net = NavNet(config_for_task("A", planning_steps=10))
floor_map = torch.from_numpy(obs["map"])[None]  # (B, M, N) = (1, 19, 19), 1 = occupied
goal = torch.from_numpy(obs["goal"])[None]  # (B, M, N) one-hot
images = torch.from_numpy(np.stack(images))[None]  # (B, T, 60, 80, 3) uint8
actions = torch.tensor([actions])  # (B, T): a_t, the demonstrated actions
logits, beliefs = net(floor_map, goal, images, actions, return_beliefs=True)
print("action logits", tuple(logits.shape), "beliefs", tuple(beliefs.shape))
assert logits.shape == (1, 5, 4) and beliefs.shape == (1, 5, 4, 19, 19)
assert torch.allclose(beliefs.sum(dim=(2, 3, 4)), torch.ones(1, 5))
