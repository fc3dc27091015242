"""Diagnosis of failed episodes: replay a network's DAgger rollouts offline and read its belief.

The rollouts of ``generate --learner`` store the poses, the executed actions and the expert's
labels. The network's filter sees only observations and executed actions, so feeding a rollout
back through it (teacher forcing) reproduces the beliefs and actions of the closed-loop episode
exactly when the checkpoint is the one that drove it (``replay_agreement`` = 1).

Per rollout: the mean belief on the true pose over the last ``tail`` steps
(``belief_on_true_pose``), how often the belief's mode is the true pose (``mode_is_true_pose``),
the share of steps whose action equals the expert's label (``agrees_with_expert``) and the
share of revisited poses (``revisited_poses``). A mislocalised failure has a low belief on
the true pose; an actor failure has a sharp, correct belief and low agreement.
"""

from __future__ import annotations

import numpy as np
import torch

from examples.navnet import data
from examples.navnet.training.batches import batch_inputs

__all__ = ["diagnose"]


def _episode_stats(model, item: dict, tail: int) -> dict:
    batch = data.collate_trajectories([item])
    with torch.no_grad():
        logits, beliefs = model(*batch_inputs(batch, model.config), return_beliefs=True)
    poses, b = batch["poses"][0], beliefs[0]
    steps = torch.arange(b.shape[0])
    on_true = b[steps, poses[:, 2], poses[:, 0], poses[:, 1]]
    true_flat = (poses[:, 2] * b.shape[2] + poses[:, 0]) * b.shape[3] + poses[:, 1]
    mode_ok = b.flatten(1).argmax(1) == true_flat
    chosen = logits[0].argmax(-1)
    visited = {tuple(p) for p in item["poses"].tolist()}
    return {
        "belief_on_true_pose": float(on_true[-tail:].mean()),
        "mode_is_true_pose": float(mode_ok[-tail:].float().mean()),
        "agrees_with_expert": float((chosen == batch["labels"][0]).float().mean()),
        "revisited_poses": 1.0 - len(visited) / len(item["poses"]),
        "replay_agreement": float((chosen == batch["actions"][0]).float().mean()),
    }


def diagnose(model, root, *, episodes: int = 25, tail: int = 20, seed: int = 0) -> dict:
    """Mean statistics of up to ``episodes`` time-outs and ``episodes`` goal-reaching rollouts.

    Returns:
        ``{"timeout": {...}, "reached": {...}}``: "episodes" and the means of every statistic
        (outcomes without episodes are left out).
    """
    dataset = data.TrajectoryDataset(root)
    max_steps = int(data.read_manifest(root)["max_steps"])
    rows: dict[str, list[dict]] = {"timeout": [], "reached": []}
    for i in np.random.default_rng(seed).permutation(len(dataset)):
        if all(len(r) >= episodes for r in rows.values()):
            break
        item = dataset[int(i)]
        kind = "timeout" if len(item["actions"]) >= max_steps else "reached"
        if len(rows[kind]) < episodes:
            rows[kind].append(_episode_stats(model, item, tail))
    return {kind: {"episodes": len(r), **{k: float(np.mean([x[k] for x in r])) for k in r[0]}}
            for kind, r in rows.items() if r}
