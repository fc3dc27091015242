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

:class:`DiagnoseConfig` describes one diagnosis: ``python -m examples.navnet.diagnose``
generates its command line from it (:mod:`examples.common.config_cli`). It checks itself once,
when made; what needs the files (a readable checkpoint, a rollout dataset of ``generate
--learner``) :func:`run` checks and reports as a :class:`~examples.common.config_cli.ConfigError`.

Example:
    >>> DiagnoseConfig(checkpoint="runs/C/best.pt", data="runs/data/C-dagger").episodes
    25
    >>> DiagnoseConfig(checkpoint="runs/C/best.pt", data="runs/data/C-dagger", tail=0)
    Traceback (most recent call last):
    ...
    ValueError: --tail: expected a positive integer, got 0
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from examples.common.cli import positive_int
from examples.common.config_cli import ConfigError, check_field, config_to_dict, flag_of, option
from examples.navnet import data
from examples.navnet.training.batches import batch_inputs

__all__ = ["diagnose", "DiagnoseConfig", "run"]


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


@dataclass(frozen=True)
class DiagnoseConfig:
    """Why do a network's episodes fail? Replay its DAgger rollouts offline and read its belief."""

    checkpoint: Optional[Path] = option(None, "the network (ideally the one that drove --data)", type=Path,
                                        required=True)
    data: Optional[Path] = option(None, "a rollout dataset of generate --learner", type=Path, required=True)
    episodes: int = option(25, "episodes per outcome", type=positive_int)
    tail: int = option(20, "last steps averaged for the belief", type=positive_int)
    allow_incomplete: bool = option(False, "read a dataset whose generation did not finish, with a warning "
                                           "(refused without it)")

    def __post_init__(self) -> None:
        for name in ("checkpoint", "data"):
            value = getattr(self, name)
            if value is None:
                raise ValueError(f"{flag_of(name)} is required")
            if not isinstance(value, (str, Path)):
                raise ValueError(f"{flag_of(name)}: expected a path, got {value!r}")
            object.__setattr__(self, name, Path(value))
        for name in ("episodes", "tail"):
            object.__setattr__(self, name, check_field(positive_int, getattr(self, name), name))
            if getattr(self, name) is None:
                raise ValueError(f"{flag_of(name)}: expected a positive integer, got None")
        if not isinstance(self.allow_incomplete, bool):
            raise ValueError(f"--allow-incomplete: expected True or False, got {self.allow_incomplete!r}")

    def to_dict(self) -> dict:
        """Plain JSON data."""
        return config_to_dict(self)


def run(config: DiagnoseConfig) -> dict:
    """Replay the rollouts of ``config.data`` through ``config.checkpoint``; the statistics (also printed as JSON).

    Raises:
        ConfigError: the checkpoint is unreadable; the dataset is missing, damaged, unfinished
            (without ``allow_incomplete``) or holds expert demonstrations (no labels to compare with).
    """
    from examples.navnet.model import CheckpointError, load_model

    try:
        model, _ = load_model(config.checkpoint)
    except (CheckpointError, FileNotFoundError) as err:
        raise ConfigError(f"--checkpoint: {err}") from None
    try:
        manifest, warnings = data.verify_dataset(config.data, allow_incomplete=config.allow_incomplete)
    except (FileNotFoundError, ValueError) as err:
        raise ConfigError(f"--data: {err}") from None
    for warning in warnings:
        print(f"[diagnose] warning: {warning}", file=sys.stderr)
    if not manifest.get("learner"):
        raise ConfigError(f"--data {config.data}: expert demonstrations carry no labels to compare with; "
                          "give a rollout dataset of generate --learner")
    model.eval()
    result = diagnose(model, config.data, episodes=config.episodes, tail=config.tail)
    print(json.dumps(result, indent=1))
    return result
