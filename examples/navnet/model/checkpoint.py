"""Checkpoint files: atomic writes, safe loads, a format tag and version.

A checkpoint is a plain dict of tensors and Python primitives (so ``torch.load`` runs with
``weights_only=True``, which never executes pickled code)::

    {"format": "navnet-checkpoint", "version": 1, "task": "A", "epoch": 3,
     "config": {...NavNetConfig...}, "model": state_dict, "optimizer": state_dict | None,
     "rng": {"torch": ByteTensor, "numpy": {...}, "python": [...]}, "history": [...rows...],
     "train_config": {...TrainConfig...}, "best_val_loss": float}

``train_config`` is the training stage's config as plain data
(:class:`~examples.navnet.training.stage.TrainConfig`); checkpoints written before it was
typed hold the same names under ``train_args`` (the parsed command line), and
:func:`train_config_of` reads either.
"""

from __future__ import annotations

import os
import random
import tempfile
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
import torch

from examples.common.integrity import CheckpointError

from .config import NavNetConfig
from .navnet import NavNet

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "CheckpointError",
    "save_checkpoint",
    "load_checkpoint",
    "load_model",
    "rng_state",
    "set_rng_state",
    "train_config_of",
]

CHECKPOINT_FORMAT = "navnet-checkpoint"
CHECKPOINT_VERSION = 1
PathLike = Union[str, os.PathLike]


def save_checkpoint(path: PathLike, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (plus the format tag and version) atomically to ``path``.

    The file is written to a temporary file in the same directory, flushed and fsynced, then
    moved over ``path`` with ``os.replace``: a crash leaves either the old or the new file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = dict(payload, format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            torch.save(data, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_checkpoint(path: PathLike, map_location: Union[str, torch.device] = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        CheckpointError: if the file is truncated/corrupted, not a torch file, or not a NavNet
            checkpoint of version ``CHECKPOINT_VERSION``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {str(path)!r} does not exist")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises many types for broken or unsafe files
        raise CheckpointError(
            f"{str(path)!r} is not a readable checkpoint (corrupted, truncated or not written by "
            f"save_checkpoint): {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
        ) from err
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise CheckpointError(f"{str(path)!r} is not a NavNet checkpoint (format tag {found!r}, "
                              f"expected {CHECKPOINT_FORMAT!r})")
    if data.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{str(path)!r} has checkpoint version {data.get('version')!r}; this code reads "
                              f"version {CHECKPOINT_VERSION}")
    for key in ("config", "model", "task"):
        if key not in data:
            raise CheckpointError(f"{str(path)!r} lacks the {key!r} entry")
    return data


def load_model(path: PathLike, map_location: Union[str, torch.device] = "cpu", *,
               config_changes: Optional[dict[str, Any]] = None) -> tuple[NavNet, dict[str, Any]]:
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

    ``train_config`` in checkpoints of the typed training stage; ``train_args`` (the same
    names, from the parsed command line) in those written before; shipped weights keep neither.

    Example:
        >>> train_config_of({"train_args": {"epochs": 2, "lr": 0.001}})
        {'epochs': 2, 'lr': 0.001}
        >>> train_config_of({"train_config": {"epochs": 3}, "train_args": {"epochs": 2}})
        {'epochs': 3}
    """
    for key in ("train_config", "train_args"):
        recorded = checkpoint.get(key)
        if isinstance(recorded, dict):
            return dict(recorded)
    return {}


def rng_state() -> dict[str, Any]:
    """torch, numpy (legacy global) and Python RNG states in a ``weights_only``-loadable form."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached": float(cached)},
        "python": {"version": int(version), "internal": list(internal),
                   "gauss": None if gauss is None else float(gauss)},
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Inverse of :func:`rng_state`."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["internal"]), p["gauss"]))
