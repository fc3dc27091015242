"""Tutorial: a histogram filter tracking a robot in a 1-D corridor.

A robot moves along a corridor of 20 cells. It cannot see where it is; its only
sensor says "door" or "wall" for the cell it stands in, and it is wrong now and then.
Its moves are noisy too. Starting from a uniform belief, the histogram filter
(eqs. 1-2) combines the moves and the sensor readings into a posterior over cells.

The corridor is a grid with one orientation and one row, state shape (L, M, N) = (1, 1, 20).
We check the filter against the exact posterior computed independently with numpy:
once with the forward recursion on dense transition matrices, and once by brute force,
summing the joint probability of every possible path.

Run: python docs/tutorials/corridor_filter.py  (also draws docs/_static/tutorials/corridor_filter.png;
set ALGOPRIOR_DOCS_OUT=DIR to write it elsewhere).
"""

import itertools

import numpy as np
import torch

import algoprior

# --- The corridor ------------------------------------------------------------------
N = 20
DOORS = np.zeros(N, dtype=bool)
DOORS[[1, 4, 5, 11, 16]] = True  # an irregular pattern, so a few readings pin the robot down
RIGHT, LEFT, STAY = 0, 1, 2
# Displacement distribution of each action: intended move 90 %, undershoot 5 %, overshoot 5 %.
MOTION = {
    RIGHT: {+1: 0.9, 0: 0.05, +2: 0.05},
    LEFT: {-1: 0.9, 0: 0.05, -2: 0.05},
    STAY: {0: 0.9, +1: 0.05, -1: 0.05},
}
P_DOOR_GIVEN_DOOR = 0.9  # sensor says "door" in front of a door
P_DOOR_GIVEN_WALL = 0.1  # ... and, falsely, in front of a plain wall
K = 5  # kernel size: displacements -2..2
C = K // 2


def corridor_kernel() -> torch.Tensor:
    """Spatial kernel (B=1, A, L=1, M=1, N, L=1, K, K) of the corridor's motion model.

    kernel[0, a, 0, 0, n, 0, C, C + d] is the probability that action a moves the robot
    from cell n to cell n + d. A move past either end stops at the end cell (the robot
    bumps into the end wall), which is why the kernel differs from cell to cell.
    """
    kernel = torch.zeros(1, len(MOTION), 1, 1, N, 1, K, K, dtype=torch.float64)
    for action, displacements in MOTION.items():
        for n in range(N):
            for d, p in displacements.items():
                target = min(max(n + d, 0), N - 1)
                kernel[0, action, 0, 0, n, 0, C, C + target - n] += p
    return kernel


def reference_matrices() -> np.ndarray:
    """Dense transition matrices T[a, s, s'] built directly from MOTION (numpy)."""
    matrices = np.zeros((len(MOTION), N, N))
    for action, displacements in MOTION.items():
        for s in range(N):
            for d, p in displacements.items():
                matrices[action, s, np.clip(s + d, 0, N - 1)] += p
    return matrices


def sensor_likelihood(reading: int) -> np.ndarray:
    """Z(s, o) for one reading (1 = "door", 0 = "wall") at every cell, shape (N,)."""
    p_door = np.where(DOORS, P_DOOR_GIVEN_DOOR, P_DOOR_GIVEN_WALL)
    return p_door if reading == 1 else 1.0 - p_door


# --- Simulate the robot (numpy, seeded) ----------------------------------------------
rng = np.random.default_rng(4)
matrices = reference_matrices()
actions = np.array([RIGHT] * 12 + [STAY] * 2 + [LEFT] * 6 + [RIGHT] * 8)
true_cells, readings = [], []
cell = 1  # unknown to the robot
for action in actions:
    cell = rng.choice(N, p=matrices[action, cell])
    reading = int(rng.random() < (P_DOOR_GIVEN_DOOR if DOORS[cell] else P_DOOR_GIVEN_WALL))
    true_cells.append(cell)
    readings.append(reading)
T = len(actions)
likelihoods = np.stack([sensor_likelihood(r) for r in readings])  # (T, N)

# --- The filter -------------------------------------------------------------------
transition = algoprior.GridTransition.from_kernel(corridor_kernel(), boundary="zero")
hist_filter = algoprior.HistogramFilter(transition)

initial_belief = torch.full((1, 1, 1, N), 1.0 / N, dtype=torch.float64)  # (B, L, M, N)
actions_t = torch.as_tensor(actions).reshape(T, 1)  # (T, B), int64
likelihoods_t = torch.as_tensor(likelihoods).reshape(T, 1, 1, 1, N)  # (T, B, L, M, N)
beliefs = hist_filter.forward_sequence(initial_belief, actions_t, likelihoods_t)  # (T, B, L, M, N)
posterior = beliefs.reshape(T, N).numpy()

# --- Reference 1: the forward recursion on dense matrices (numpy) ----------------------
belief = np.full(N, 1.0 / N)
reference = []
for t in range(T):
    predicted = matrices[actions[t]].T @ belief  # b'(s) = sum_s' T(s', a, s) b(s')   (eq. 1)
    belief = likelihoods[t] * predicted
    belief /= belief.sum()  # b(s) = eta Z(s, o) b'(s)                               (eq. 2)
    reference.append(belief)
reference = np.stack(reference)
np.testing.assert_allclose(posterior, reference, rtol=0, atol=1e-12)

# --- Reference 2: brute force over every path of the first few steps ------------------
# p(x_1..x_t | a, o) is proportional to sum_{x_0} p(x_0) prod_k T(x_{k-1}, a_k, x_k) Z(x_k, o_k).
# Summing it over all N^(t+1) paths and marginalising gives the exact posterior of x_t.
steps = 3
paths = np.array(list(itertools.product(range(N), repeat=steps + 1)))  # (N^(steps+1), steps+1)
weight = np.full(len(paths), 1.0 / N)
for k in range(steps):
    weight *= matrices[actions[k], paths[:, k], paths[:, k + 1]] * likelihoods[k, paths[:, k + 1]]
exact = np.bincount(paths[:, steps], weights=weight, minlength=N)
exact /= exact.sum()
np.testing.assert_allclose(posterior[steps - 1], exact, rtol=0, atol=1e-12)

# --- Log space gives the same beliefs -------------------------------------------------
log_beliefs = algoprior.log_histogram_filter(
    initial_belief.log(), transition, actions_t, likelihoods_t.log()
)
np.testing.assert_allclose(log_beliefs.exp().reshape(T, N).numpy(), reference, rtol=0, atol=1e-10)

# --- Show what happened ----------------------------------------------------------------
print("doors:  " + "".join("D" if d else "." for d in DOORS))
for t in range(T):
    shade = "".join(" .:-=+*#%@"[min(int(p * 10 / posterior[t].max()), 9)] for p in posterior[t])
    print(f"t={t:2d} {'RLS'[actions[t]]} o={readings[t]}  |{shade}|  MAP={posterior[t].argmax():2d}"
          f"  true={true_cells[t]:2d}  p(true)={posterior[t][true_cells[t]]:.2f}")
print("filter matches the exact posterior (forward recursion and brute force)")

# --- A picture: the belief over time -------------------------------------------------------
import os  # noqa: E402
from pathlib import Path  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

out_dir = Path(os.environ.get("ALGOPRIOR_DOCS_OUT", Path(__file__).resolve().parents[1] / "_static" / "tutorials"))
fig, ax = plt.subplots(figsize=(6.4, 4.4))
ax.imshow(posterior, cmap="Blues", vmin=0, vmax=1, aspect="auto", interpolation="nearest")
ax.plot(true_cells, np.arange(T), "o", mfc="none", mec="tab:red", ms=5, label="true cell")
for n in np.flatnonzero(DOORS):
    ax.axvline(n, color="tab:brown", lw=0.6, alpha=0.5)
ax.set_xticks(range(N))
ax.set_xticklabels(["D" if d else "" for d in DOORS])
ax.set_xlabel("cell (D = door)")
ax.set_ylabel("step t")
ax.set_title("belief after each step (darker = more probable)", fontsize=10)
ax.legend(loc="lower left", fontsize=8)
fig.tight_layout()
out_dir.mkdir(parents=True, exist_ok=True)
fig.savefig(out_dir / "corridor_filter.png", dpi=100)
plt.close(fig)
