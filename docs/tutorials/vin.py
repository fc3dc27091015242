"""Tutorial: Value Iteration Networks from algoprior's layers.

VIN's VI module is value iteration with a learned, signed 3x3 kernel, undiscounted, started from
V_0 = max_a R. This script (1) sets that kernel by hand to the 8 moves of the grid world and
checks that the module computes shortest-path distances (against scipy's Dijkstra), and (2)
checks that the VIN of examples/vin, given the weights of a VIN written with plain conv2d as the
reference PyTorch code writes it, computes the same logits and gradients.

Run: python docs/tutorials/vin.py
"""

import sys
from pathlib import Path

# examples/ is part of the repository, not of the installed package: run from a checkout.
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

import algoprior as ap  # noqa: E402
from examples.vin.data import network_inputs  # noqa: E402
from examples.vin.gridworld import ACTION_COSTS, ACTIONS, GridworldConfig, sample_environment, shortest_paths  # noqa: E402
from examples.vin.model import VIN, VINConfig  # noqa: E402
from examples.vin.plain import PlainVIN, copy_weights  # noqa: E402

# --- A hand-set VI module
env = sample_environment(seed=7, config=GridworldConfig.paper(16))
grid = torch.from_numpy(env.grid).double()
goal = tuple(int(x) for x in env.goal)
num_moves = len(ACTIONS)

# Action a reads the value of the cell it moves to: a one-hot 3x3 weight per action, and a
# ninth action, "stay", that only the goal may take (it makes the goal absorbing).
weight = torch.zeros(num_moves + 1, 1, 1, 3, 3, dtype=torch.float64)
for a, (dr, dc) in enumerate(ACTIONS):
    weight[a, 0, 0, 1 + dr, 1 + dc] = 1.0
weight[num_moves, 0, 0, 1, 1] = 1.0
transition = ap.SignedGridKernel.from_weight(weight, learnable=False)  # fixed weights: a buffer

# R(s, a): minus the move's length on free cells, a large penalty on obstacles, 0 for
# staying at the goal and the penalty for staying anywhere else.
penalty = -1000.0
reward = -torch.tensor(list(ACTION_COSTS) + [0.0], dtype=torch.float64).view(1, -1, 1, 1, 1).expand(1, -1, 1, 16, 16)
reward = reward.clone()
reward[:, num_moves] = penalty
reward[:, :, 0][:, :, grid.bool()] = penalty
reward[0, num_moves, 0, goal[0], goal[1]] = 0.0

q, v = ap.value_iteration(reward, transition, gamma=1.0, num_iterations=40, initial_values="max_reward")

# --- Check against scipy's shortest paths
distance, _ = shortest_paths(env.grid, env.goal)
reachable = np.isfinite(distance)
np.testing.assert_allclose(-v[0, 0].numpy()[reachable], distance[reachable], atol=1e-9)
print(f"16x16 map, {int(reachable.sum())} cells reach the goal: V_K = -(shortest-path length) at every one")
print("value of the start cells:", [round(float(v[0, 0, r, c]), 3) for r, c in (p[0][0] for p in env.paths[:3])])

# --- The learned VIN is the reference VIN
torch.manual_seed(0)
plain, vin = PlainVIN(k=20).double(), VIN(VINConfig(k=20)).double()
copy_weights(plain, vin)
grids = torch.from_numpy(np.stack([env.grid, sample_environment(8, GridworldConfig.paper(16)).grid])).double()
goals = torch.tensor([goal, [3, 3]])
grids[1, 3, 3] = 0.0
cells, which = torch.tensor([[2, 2], [9, 4], [12, 12]]), torch.tensor([0, 0, 1])
ours = vin(grids, goals, which, cells)
theirs = plain(network_inputs(grids, goals), which, cells)
ours.sum().backward()
theirs.sum().backward()
assert torch.allclose(ours, theirs, rtol=1e-12, atol=1e-12)
assert torch.allclose(vin.transition.weight.grad, plain.w.grad.unsqueeze(2), rtol=1e-10, atol=1e-12)
assert torch.allclose(vin.h.weight.grad, plain.h.weight.grad, rtol=1e-10, atol=1e-12)
print("VIN from algoprior vs plain-conv2d VIN: the same logits and gradients (to 1e-12)")
