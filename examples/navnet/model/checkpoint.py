"""Checkpoint files: atomic writes, safe loads, a format tag and version.

A checkpoint is a plain dict of tensors and Python primitives (so ``torch.load`` runs with
``weights_only=True``, which never executes pickled code)::

    {"format": "navnet-checkpoint", "version": 1, "task": "A", "epoch": 3,
     "config": {...NavNetConfig...}, "model": state_dict, "optimizer": state_dict | None,
     "rng": {"torch": ByteTensor, "numpy": {...}, "python": [...]}, "history": [...rows...],
     "train_config": {...TrainConfig...}, "best_val_loss": float}

``train_config`` is the training stage's config as plain data
(:class:`~examples.navnet.training.config.TrainConfig`); :func:`train_config_of` reads it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Union

import torch

from examples.common import checkpoints as common
from examples.common.integrity import CheckpointError

from .config import NavNetConfig
from .navnet import NavNet

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "load_checkpoint",
    "load_model",
    "save_checkpoint",
    "train_config_of",
]

CHECKPOINT_FORMAT = "navnet-checkpoint"
CHECKPOINT_VERSION = 1
PathLike = Union[str, os.PathLike]


def save_checkpoint(path: PathLike, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (plus the format tag and version) atomically to ``path``
    (:func:`examples.common.checkpoints.save_checkpoint`: a crash leaves either the old or the new file)."""
    return common.save_checkpoint(path, payload, format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION)


def load_checkpoint(path: PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint` (with ``weights_only=True``).

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the file is truncated/corrupted, not a torch file, holds pickled
            objects, or is not a NavNet checkpoint of version ``CHECKPOINT_VERSION``.
    """
    return common.load_checkpoint(path, format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION,
                                  required=("config", "model", "task"), map_location=map_location,
                                  kind="a NavNet checkpoint")


def load_model(path: PathLike, map_location: str | torch.device = "cpu", *,
               config_changes: dict[str, Any] | None = None) -> tuple[NavNet, dict[str, Any]]:
    """Build the network a checkpoint describes and load its weights: ``(model, checkpoint)``.

    ``config_changes`` replaces config fields before the network is built, for settings that
    leave the weights' shapes alone (e.g. ``{"planning_steps": 120}``: more value-iteration
    steps at test time); the returned checkpoint dict is the file's, unchanged.
    """
    data = load_checkpoint(path, map_location)
    try:
        config = NavNetConfig.from_dict(dict(data["config"]))
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{str(path)!r} holds an invalid network config: {err}") from err
    if config_changes:
        config = config.replace(**config_changes)
    model = NavNet(config)
    try:
        model.load_state_dict(data["model"])
    except RuntimeError as err:
        raise CheckpointError(f"{str(path)!r}: weights do not fit the network: {err}") from err
    return model, data


def train_config_of(checkpoint: dict[str, Any]) -> dict[str, Any]:
    """The training options a checkpoint records, as plain data keyed by field name (empty if none).

    Shipped weights keep none.

    Example:
        >>> train_config_of({"train_config": {"epochs": 3}})
        {'epochs': 3}
        >>> train_config_of({"model": {}})
        {}
    """
    recorded = checkpoint.get("train_config")
    return dict(recorded) if isinstance(recorded, dict) else {}
