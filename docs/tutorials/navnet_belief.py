"""Tutorial figure: what the clairvoyant QMDP expert believes while it navigates.

One NavNet environment (Task A, layout seed 3, start pose drawn with seed 1). The expert knows the map and the goal but
not its pose: it starts from a uniform belief over every free (cell, orientation) and
tracks it with algoprior's HistogramFilter on 9-bit cone readings, acting with QMDP.
This script runs one episode, checks the expert's beliefs against an independent numpy
Bayes filter whose moves come from the world's own ``step_pose``, and draws a figure:
for a few steps, the camera image the NavNet would see, the belief (summed over the four
orientations) and the true pose.

Run: python docs/tutorials/navnet_belief.py  (writes docs/_static/tutorials/navnet_belief.png;
set ALGOPRIOR_DOCS_OUT=DIR to write it elsewhere).
"""

import os
import sys
from pathlib import Path

# examples/ is part of the repository, not of the installed package: run from a checkout.
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from examples.navnet.world import sensing  # noqa: E402
from examples.navnet.world.episodes import sample_start, task_maps  # noqa: E402
from examples.navnet.expert import ClairvoyantExpert  # noqa: E402
from examples.navnet.world.draw import topdown_image  # noqa: E402
from examples.navnet.world.grid import HEADINGS, NUM_ACTIONS, NUM_ORIENTATIONS, step_pose  # noqa: E402
from examples.navnet.world.layout import generate_layout  # noqa: E402
from examples.navnet.world.scene import Scene  # noqa: E402

TASK, SEED, START_SEED = "A", 3, 1
MAX_STEPS = 60
out_dir = Path(os.environ.get("ALGOPRIOR_DOCS_OUT", Path(__file__).resolve().parents[1] / "_static" / "tutorials"))

layout = generate_layout(SEED)
_, occupied = task_maps(layout, TASK)  # the collision grid the expert knows
goal = tuple(layout.goal)
pose = sample_start(layout, TASK, np.random.default_rng(START_SEED))
start = pose

# --- One episode of the expert ---------------------------------------------------------------
expert = ClairvoyantExpert()
expert.reset(layout, TASK)
poses, cones, actions, beliefs = [], [], [], []
for t in range(MAX_STEPS):
    cone = sensing.cone_observation(occupied, pose)  # o_t at pose_t
    action = expert.act({"cone": cone})
    poses.append(pose)
    cones.append(cone)
    actions.append(action)
    beliefs.append(expert.belief[0].numpy().copy())  # b_t (L, M, N), after o_t
    pose, _ = step_pose(pose, action, occupied)
    if pose[:2] == goal:
        break
reached = pose[:2] == goal
print(f"layout {SEED}, task {TASK}: start {start}, goal {goal}; "
      f"{'reached the goal' if reached else 'did not reach the goal'} after {len(actions)} steps")

# --- Independent check: a numpy Bayes filter with the world's own moves -----------------------
L, (M, N) = NUM_ORIENTATIONS, occupied.shape
next_state = np.zeros((NUM_ACTIONS, L, M, N, 3), dtype=int)  # deterministic successor of each state
for a in range(NUM_ACTIONS):
    for l in range(L):
        for i in range(M):
            for j in range(N):
                if occupied[i, j] or (i, j) == goal:  # unreachable, or absorbing
                    next_state[a, l, i, j] = (l, i, j)
                else:
                    (i2, j2, l2), _ = step_pose((i, j, l), a, occupied)
                    next_state[a, l, i, j] = (l2, i2, j2)
belief = np.broadcast_to(~occupied, (L, M, N)).astype(float)
belief[:, goal[0], goal[1]] = 0.0
belief /= belief.sum()
for t, cone in enumerate(cones):
    if t > 0:  # predict (eq. 1): move each state's mass to its successor
        predicted = np.zeros_like(belief)
        s = next_state[actions[t - 1]].reshape(-1, 3)
        np.add.at(predicted, (s[:, 0], s[:, 1], s[:, 2]), belief.reshape(-1))
        belief = predicted
    z = sensing.cone_likelihood(cone, occupied, noise=expert.config.noise).astype(float)
    belief = z * belief  # update (eq. 2)
    belief /= belief.sum()
    np.testing.assert_allclose(beliefs[t], belief, rtol=1e-6, atol=1e-12)
true_mass = [b[p[2], p[0], p[1]] for b, p in zip(beliefs, poses)]
print("belief at the true pose: " + " ".join(f"{m:.2f}" for m in true_mass[:: max(1, len(true_mass) // 10)]))
print("expert beliefs match the numpy Bayes filter at every step")

# --- The figure ----------------------------------------------------------------------------------
steps = sorted({0, 2, 5, 9, 14, len(actions) - 1} & set(range(len(actions))))
names = ("forward", "turn left", "turn right", "stay")
with Scene(layout) as scene:
    images = [scene.render(poses[t]) for t in steps]
fig, axes = plt.subplots(2, len(steps) + 1, figsize=(2.2 * (len(steps) + 1), 4.6))
axes[0, 0].imshow(topdown_image(layout, TASK, start))
axes[0, 0].set_title("map, start, goal", fontsize=8)
path = np.array([p[:2] for p in poses] + [pose[:2]])
axes[1, 0].imshow(topdown_image(layout, TASK, pose))
axes[1, 0].plot((path[:, 1] + 0.5) * 9, (path[:, 0] + 0.5) * 9, color="tab:blue", lw=1)
axes[1, 0].set_title(f"path ({len(actions)} steps)", fontsize=8)
for col, (t, image) in enumerate(zip(steps, images), start=1):
    axes[0, col].imshow(image)
    axes[0, col].set_title(f"t = {t}: camera", fontsize=8)
    marginal = beliefs[t].sum(axis=0)  # (M, N): summed over orientations
    shown = np.ma.masked_where(occupied, marginal)
    axes[1, col].imshow(occupied, cmap="Greys", vmin=0, vmax=1.6)
    axes[1, col].imshow(shown, cmap="magma_r", vmin=0, vmax=marginal.max())
    i, j, l = poses[t]
    di, dj = HEADINGS[l]
    axes[1, col].annotate("", xy=(j + 0.8 * dj, i + 0.8 * di), xytext=(j, i),
                          arrowprops=dict(arrowstyle="->", color="tab:cyan", lw=1.5))
    axes[1, col].plot(goal[1], goal[0], marker="*", color="tab:red", ms=8)
    axes[1, col].set_title(f"belief; p(true) = {true_mass[t]:.2f}\nthen {names[actions[t]]}", fontsize=8)
for ax in axes.ravel():
    ax.set_xticks([])
    ax.set_yticks([])
fig.tight_layout(h_pad=1.8)
out_dir.mkdir(parents=True, exist_ok=True)
fig.savefig(out_dir / "navnet_belief.png", dpi=110)
plt.close(fig)
assert (out_dir / "navnet_belief.png").stat().st_size > 10_000
