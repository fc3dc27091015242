"""The training stage: ``run(config)``, one curriculum stage from demonstrations.

The stage's config is :class:`~examples.navnet.training.config.TrainConfig`. What needs the
files or the machine (the output directory, the checkpoints to start from, the device, a run
to resume, the datasets) :func:`run` checks and reports as a
:class:`~examples.common.config_cli.ConfigError`, before any work.
"""

from __future__ import annotations

import argparse
import os
import sys

from examples.common.checkpoints import refuse_changed_settings
from examples.common.cli import check_output_dir
from examples.common.cli import device as checked_device
from examples.common.config_cli import ConfigError, flag_of
from examples.navnet.data import DataError, verify_dataset
from examples.navnet.model import load_checkpoint, train_config_of
from examples.navnet.training.config import TrainConfig
from examples.navnet.training.loop import train

__all__ = ["RESUMABLE", "run"]

#: Options a resumed run may change: where and how it runs, and how long it trains (a cosine
#: schedule's length is checked when the checkpoint is loaded). Every other option must be the
#: checkpoint's; the initialisations only matter before the first epoch.
RESUMABLE = ("out", "epochs", "resume", "init", "init_actor_visual", "allow_incomplete", "threads", "workers", "cache",
             "device", "no_progress")
#: Options compared when the checkpoint is loaded, each with its own message: the task and the
#: network they build, and the learning-rate schedule.
_CHECKED_ON_LOAD = ("task", "planning_steps", "gamma", "backward", "history", "plan_window", "linear_filter",
                    "image_history", "mapping", "map_threshold", "width", "lr_schedule")


class _Refuse:
    """What :func:`~examples.common.cli.check_output_dir` reports to: a :class:`ConfigError`, not an exit."""

    @staticmethod
    def error(message: str) -> None:
        raise ConfigError(message)


def run(config: TrainConfig) -> dict:
    """Check what ``config`` needs here, then train; the run's summary (also written to ``OUT/summary.json``).

    Writes ``last.pt`` (every epoch), ``best.pt``, ``log.jsonl``, ``curve.png`` and ``summary.json``
    to ``config.out`` (:func:`~examples.navnet.training.loop.train`). Under ``torchrun`` every
    process calls it; only rank 0 writes.

    Raises:
        ConfigError: an output directory that cannot be made, a missing ``init`` checkpoint or
            dataset manifest, an unavailable device, or ``resume`` with options other than those
            ``OUT/last.pt`` was trained with (each named).
        DataError: a dataset that is incomplete (without ``allow_incomplete``), inconsistent,
            holds another task, or has a missing, truncated or corrupted shard (named).
        CheckpointError: ``resume`` finds an unreadable ``last.pt``, or one of another network,
            learning-rate schedule or cosine length.
    """
    try:
        checked_device(config.device)
    except argparse.ArgumentTypeError as err:
        raise ConfigError(f"--device: {err}") from None
    check_output_dir(_Refuse, "--out", config.out)
    for name in ("init", "init_actor_visual"):
        path = getattr(config, name)
        if path is not None and not path.is_file():
            raise ConfigError(f"{flag_of(name)} {path}: no such checkpoint file")
    _check_resume(config)
    _check_data(config)
    return train(config)


def _check_resume(config: TrainConfig) -> None:
    """Refuse ``resume`` with training options other than the checkpoint's (naming each).

    A resumed run restores the optimiser (its learning rate and weight decay), the scheduler
    and the RNGs, so it can only continue the same training; changed options would be
    silently kept or silently mixed. Every option but :data:`RESUMABLE` must be the one the
    checkpoint records (:func:`~examples.common.checkpoints.refuse_changed_settings`).
    """
    last = config.out / "last.pt"
    if not (config.resume and last.is_file()):
        return
    written = train_config_of(load_checkpoint(last, map_location="cpu"))
    given = {k: v for k, v in config.to_dict().items() if k in written}
    refuse_changed_settings(last, written, given, resumable=RESUMABLE + _CHECKED_ON_LOAD, flag=flag_of,
                            error=ConfigError)


def _check_data(config: TrainConfig) -> None:
    """Verify every dataset before any work: complete (or allowed), consistent, every shard's checksum."""
    main_rank = os.environ.get("RANK", "0") == "0"
    kept = 0
    for name, paths in (("data", config.data), ("val_data", (config.val_data,))):
        for path in paths:
            if path is None:
                continue
            if not (path / "manifest.json").is_file():
                raise ConfigError(f"{flag_of(name)} {path}: no manifest.json (generate it with examples.navnet.generate)")
            manifest, warnings = verify_dataset(path, allow_incomplete=config.allow_incomplete)
            if main_rank:
                for warning in warnings:
                    print(f"[train] warning: {warning}", file=sys.stderr)
            if name == "data":
                kept += int(manifest.get("counts", {}).get("kept", 0))
    if kept == 0:
        raise DataError(f"no trajectories in --data {' '.join(map(str, config.data))}: "
                        "its manifests list no shards or no kept trajectories")
