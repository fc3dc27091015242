"""The paper's metrics: per-step action accuracy, rollout success, trajectory length against optimal.

:func:`measure` runs a VIN on every map of a dataset once (value iteration per map), reads the
logits at the demonstrations' cells for the accuracy and the loss, and rolls out the greedy
policy from every demonstration's start with the step limit of the reference code (twice the
optimal path's states). Success is the paper's criterion: the goal reached without a move
into an obstacle. Trajectory difference is the rollout's length minus the optimal one, over
the successes.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from examples.vin.data import GridworldDataset
from examples.vin.gridworld import follow_policy

__all__ = ["measure", "step_limits", "summary_line"]


def step_limits(steps: np.ndarray) -> np.ndarray:
    """Moves a rollout may take: ``2 (T + 1) - 1`` for an optimal path of ``T`` moves (the reference's)."""
    return 2 * (np.asarray(steps) + 1) - 1


@torch.no_grad()
def measure(net, data: GridworldDataset, *, maps_per_batch: int = 64, keep_paths: bool = False) -> dict:
    """Accuracy, loss and rollouts of ``net`` on ``data``.

    Returns:
        dict with "maps", "samples", "accuracy", "loss", "episodes", "success" (rate),
        "reached" (rate, collisions allowed), "collision_rate", "traj_diff" (mean over
        successes), per-episode "episode_success" (list of bool), and "paths" if ``keep_paths``.
    """
    was_training = net.training
    net.eval()
    correct, loss, n = 0, 0.0, 0
    action_maps = []
    for batch in data.batches(maps_per_batch):
        logits_all = net.action_logits(batch["grids"], batch["goals"])  # (E, 8, M, M)
        pos = batch["positions"]
        logits = logits_all[batch["sample_env"], :, pos[:, 0], pos[:, 1]]
        loss += float(F.cross_entropy(logits, batch["actions"], reduction="sum"))
        correct += int((logits.argmax(1) == batch["actions"]).sum())
        n += len(batch["actions"])
        action_maps.append(logits_all.argmax(1).numpy())
    net.train(was_training)
    action_maps = np.concatenate(action_maps)
    success, reached, collided, diff, paths = [], [], [], [], []
    limits = step_limits(data.steps)
    for e in range(len(data)):
        idx = np.flatnonzero(data.traj_env == e)
        if not len(idx):
            continue
        out = follow_policy(data.grids[e], data.goals[e], action_maps[e], data.starts[idx], limits[idx])
        success.extend(out["success"])
        reached.extend(out["reached"])
        collided.extend(out["collisions"] > 0)
        diff.extend((out["cost"] - data.costs[idx])[out["success"]])
        if keep_paths:
            paths.extend(out["paths"])
    result = {
        "maps": len(data), "samples": n, "accuracy": correct / max(n, 1), "loss": loss / max(n, 1),
        "episodes": len(success), "success": float(np.mean(success)), "reached": float(np.mean(reached)),
        "collision_rate": float(np.mean(collided)), "traj_diff": float(np.mean(diff)) if diff else float("nan"),
        "episode_success": [bool(s) for s in success],
    }
    if keep_paths:
        result["paths"] = paths
    return result


def summary_line(m: dict) -> str:
    """One line: accuracy, success, reached, collisions, trajectory difference."""
    return (f"accuracy {100 * m['accuracy']:.2f} %, success {100 * m['success']:.2f} % "
            f"(reached {100 * m['reached']:.2f} %, collisions {100 * m['collision_rate']:.2f} %), "
            f"traj. diff {m['traj_diff']:.3f} over {m['episodes']} episodes")
