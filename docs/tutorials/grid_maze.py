"""Tutorial: shortest paths in a 2-D maze with the ValueIteration layer.

The maze is a grid with one orientation, state shape (L, M, N) = (1, 9, 15). Five
deterministic actions move the robot east, north, west, south or keep it in place.
Walls are encoded in a *spatial* kernel (one 3 x 3 kernel per cell): a move into a
wall leaves the robot where it is. Every step costs 1 except at the goal, which is
absorbing and free.

With V_0 = 0, K steps of value iteration (eqs. 3-4) give
V_K(s) = -(1 - gamma^d(s)) / (1 - gamma) for every cell within K steps of the goal,
where d(s) is the shortest-path distance. We check this against breadth-first search,
roll out the greedy policy, and look at the gradient of the start's value.

Run: python docs/tutorials/grid_maze.py  (also draws docs/_static/tutorials/grid_maze.png;
set ALGOPRIOR_DOCS_OUT=DIR to write it elsewhere).
"""

from collections import deque

import numpy as np
import torch

import algoprior

MAZE = """
###############
#S....#.......#
#.###.#.#####.#
#.#...#.#...#.#
#.#.###.#.#.#.#
#.#.....#.#...#
#.#######.###.#
#.........#..G#
###############
"""
GRID = np.array([list(row) for row in MAZE.strip().splitlines()])
WALLS = GRID == "#"
M, N = WALLS.shape
START = tuple(int(x) for x in np.argwhere(GRID == "S")[0])
GOAL = tuple(int(x) for x in np.argwhere(GRID == "G")[0])
# Row i grows downwards, column j to the right (as the map is printed).
MOVES = {"east": (0, 1), "north": (-1, 0), "west": (0, -1), "south": (1, 0), "stay": (0, 0)}
A = len(MOVES)
GAMMA = 0.95
K = 60


def maze_kernel() -> torch.Tensor:
    """Spatial kernel (B=1, A, L=1, M, N, L=1, 3, 3): kernel[0, a, 0, m, n, 0, 1 + di, 1 + dj] = 1
    when action a moves the robot from (m, n) to (m + di, n + dj); blocked moves stay put."""
    kernel = torch.zeros(1, A, 1, M, N, 1, 3, 3, dtype=torch.float64)
    for a, (di, dj) in enumerate(MOVES.values()):
        for m in range(M):
            for n in range(N):
                blocked = WALLS[m, n] or (m, n) == GOAL or WALLS[m + di, n + dj]
                if blocked:
                    di_, dj_ = 0, 0
                else:
                    di_, dj_ = di, dj
                kernel[0, a, 0, m, n, 0, 1 + di_, 1 + dj_] = 1.0
    return kernel


def bfs_distances(goal: tuple[int, int]) -> np.ndarray:
    """Shortest-path distances to ``goal`` over free cells (numpy); -1 where unreachable."""
    dist = np.full((M, N), -1)
    dist[goal] = 0
    queue = deque([goal])
    while queue:
        i, j = queue.popleft()
        for di, dj in list(MOVES.values())[:4]:
            if not WALLS[i + di, j + dj] and dist[i + di, j + dj] < 0:
                dist[i + di, j + dj] = dist[i, j] + 1
                queue.append((i + di, j + dj))
    return dist


transition = algoprior.GridTransition.from_kernel(maze_kernel(), boundary="zero")
planner = algoprior.ValueIteration(transition, gamma=GAMMA, num_iterations=K)

reward = torch.full((1, A, 1, M, N), -1.0, dtype=torch.float64)  # (B, A, L, M, N)
reward[..., GOAL[0], GOAL[1]] = 0.0
reward.requires_grad_(True)
q_values, values = planner(reward)  # (B, A, L, M, N), (B, L, M, N)

# --- Check against breadth-first search ---------------------------------------------------
dist = bfs_distances(GOAL)
reachable = dist >= 0
assert dist.max() <= K, "K must cover the longest shortest path"
expected = -(1 - GAMMA ** dist[reachable]) / (1 - GAMMA)
v = values.detach()[0, 0].numpy()
np.testing.assert_allclose(v[reachable], expected, rtol=0, atol=1e-9)
# Recover integer distances from the values: d = log(1 + (1 - gamma) V) / log(gamma).
recovered = np.rint(np.log1p((1 - GAMMA) * v[reachable]) / np.log(GAMMA)).astype(int)
assert np.array_equal(recovered, dist[reachable])

# --- Greedy rollout: follow argmax_a Q(s, a) from the start --------------------------------
policy = q_values.detach()[0, :, 0].argmax(dim=0).numpy()  # (M, N) action index
cell, path = START, [START]
while cell != GOAL and len(path) <= M * N:
    di, dj = list(MOVES.values())[policy[cell]]
    cell = (cell[0] + di, cell[1] + dj)
    assert not WALLS[cell]
    path.append(cell)
assert len(path) - 1 == dist[START], "the greedy path is a shortest path"

# --- Gradient of the start's value with respect to the rewards ------------------------------
# V_K(start) = sum_t gamma^t R(s_t, a_t) along the greedy path (K terms), so the gradient is
# gamma^t on the path's (cell, action) pairs: nonzero only on a shortest path, summing to
# (1 - gamma^K) / (1 - gamma).
values[0, 0, START[0], START[1]].backward()
grad = reward.grad[0, :, 0].sum(dim=0).numpy()  # (M, N), summed over actions
dist_from_start = bfs_distances(START)
on_a_shortest_path = dist_from_start + dist == dist[START]
assert np.all(grad[~on_a_shortest_path] == 0)
np.testing.assert_allclose(grad.sum(), (1 - GAMMA**K) / (1 - GAMMA), rtol=1e-12)

# --- The three backward modes give the same gradient here -------------------------------------
# "checkpoint" recomputes the iterations in the backward pass; "implicit" solves the adjoint
# fixed point with the greedy actions frozen. All agree once the greedy policy is stable.
for mode in ("checkpoint", "implicit"):
    reward_m = reward.detach().clone().requires_grad_(True)
    _, values_m = algoprior.value_iteration(reward_m, transition, gamma=GAMMA, num_iterations=K, backward=mode)
    values_m[0, 0, START[0], START[1]].backward()
    torch.testing.assert_close(values_m, values, rtol=0, atol=1e-12)
    torch.testing.assert_close(reward_m.grad, reward.grad, rtol=0, atol=1e-10)

# --- Show it ---------------------------------------------------------------------------------
arrows = {"east": ">", "north": "^", "west": "<", "south": "v", "stay": "o"}
names = list(MOVES)
on_path = set(path)
print(f"shortest path from S to G: {dist[START]} steps (value iteration, checked against BFS)")
for i in range(M):
    row = ""
    for j in range(N):
        if WALLS[i, j]:
            row += "#"
        elif (i, j) == GOAL:
            row += "G"
        elif (i, j) in on_path:
            row += arrows[names[policy[i, j]]]
        else:
            row += "."
    print("  " + row)
print("distances to the goal:")
for i in range(M):
    print("  " + " ".join("##" if WALLS[i, j] else f"{dist[i, j]:2d}" for j in range(N)))

# --- A picture: values, walls and the greedy path ----------------------------------------------
import os  # noqa: E402
from pathlib import Path  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

out_dir = Path(os.environ.get("ALGOPRIOR_DOCS_OUT", Path(__file__).resolve().parents[1] / "_static" / "tutorials"))
fig, ax = plt.subplots(figsize=(7, 4.6))
image = ax.imshow(np.ma.masked_where(WALLS, v), cmap="viridis", interpolation="nearest")
ax.imshow(np.ma.masked_where(~WALLS, WALLS), cmap="Greys", vmin=0, vmax=1.3, interpolation="nearest")
ys, xs = zip(*path)
ax.plot(xs, ys, color="white", lw=2)
ax.plot(START[1], START[0], "o", color="white", ms=8)
ax.plot(GOAL[1], GOAL[0], "*", color="tab:red", ms=14)
ax.set_xticks([])
ax.set_yticks([])
ax.set_title(f"$V_K(s)$ after $K = {K}$ iterations and the greedy path ({dist[START]} steps)", fontsize=10)
fig.colorbar(image, ax=ax, shrink=0.8)
fig.tight_layout()
out_dir.mkdir(parents=True, exist_ok=True)
fig.savefig(out_dir / "grid_maze.png", dpi=100)
plt.close(fig)
