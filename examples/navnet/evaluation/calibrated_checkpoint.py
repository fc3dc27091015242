"""The calibration stage: its typed config and ``run(config)``, a mapping network's detector bounded by its readings.

:class:`CalibrateConfig` is the stage's one description: ``python -m examples.navnet.calibrate``
generates its command line from it (:mod:`examples.common.config_cli`), the pipeline builds it
in Python, and the calibrated checkpoint records it (``checkpoint["calibration"]["config"]``).
It checks itself once, when made; what needs the files (a mapping network, a dataset with
camera images that is not of the test split) :func:`run` checks and reports as a
:class:`~examples.common.config_cli.ConfigError`. The measurement itself is
:mod:`examples.navnet.evaluation.calibration`'s.

Example:
    >>> CalibrateConfig(checkpoint="runs/C-map/best.pt", data="runs/data/C-val").output.as_posix()
    'runs/C-map/calibrated.pt'
    >>> CalibrateConfig(checkpoint="runs/C-map/best.pt")
    Traceback (most recent call last):
    ...
    ValueError: --data is required
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import torch

from examples.common.cli import threads_count
from examples.common.config_cli import ConfigError, check_field, config_to_dict, flag_of, option
from examples.navnet import data
from examples.navnet.evaluation.calibration import calibrate, detector_readings

__all__ = ["CalibrateConfig", "run"]


@dataclass(frozen=True)
class CalibrateConfig:
    """Measure a mapping network's obstacle detector on validation demonstrations and bound its evidence."""

    checkpoint: Path | None = option(None, "a mapping network (train.py --mapping)", type=Path, required=True)
    data: Path | None = option(None, "demonstrations with camera images (generate --split val), not test "
                                        "environments", type=Path, required=True)
    out: Path | None = option(None, "the calibrated checkpoint (default: calibrated.pt beside --checkpoint)",
                                 type=Path)
    threads: int | None = option(None, "torch CPU threads", type=threads_count)
    allow_incomplete: bool = option(False, "calibrate on a dataset whose generation did not finish, with a warning "
                                           "(refused without it)")
    no_progress: bool = option(False, "no progress bar")

    def __post_init__(self) -> None:
        for name in ("checkpoint", "data", "out"):
            value = getattr(self, name)
            object.__setattr__(self, name, None if value is None else Path(value))
        for name in ("checkpoint", "data"):
            if getattr(self, name) is None:
                raise ValueError(f"{flag_of(name)} is required")
        object.__setattr__(self, "threads", check_field(threads_count, self.threads, "threads"))
        for name in ("allow_incomplete", "no_progress"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{flag_of(name)}: expected True or False, got {getattr(self, name)!r}")

    @property
    def output(self) -> Path:
        """The calibrated checkpoint: ``out``, or ``calibrated.pt`` beside ``checkpoint``."""
        return self.out or self.checkpoint.with_name("calibrated.pt")

    def to_dict(self) -> dict:
        """Plain JSON data (the calibrated checkpoint records it)."""
        return config_to_dict(self)


def run(config: CalibrateConfig) -> dict:
    """Calibrate the detector of ``config.checkpoint`` on ``config.data``; the calibration (also printed as JSON).

    Writes the calibrated copy of the checkpoint to :attr:`CalibrateConfig.output`: the same
    weights, its config's ``map_evidence`` replaced by the measured limits, and a
    ``"calibration"`` entry with the data, the per-cell counts and the config.

    Raises:
        ConfigError: the checkpoint is unreadable or not a mapping network; the dataset is
            missing, damaged, unfinished (without ``allow_incomplete``), without camera images,
            of the test split or empty; the output is the checkpoint itself.
    """
    from examples.navnet.model import CheckpointError, load_model
    from examples.navnet.model.checkpoint import save_checkpoint

    if config.threads:
        torch.set_num_threads(config.threads)
    try:
        model, checkpoint = load_model(config.checkpoint)
    except (CheckpointError, FileNotFoundError) as err:
        raise ConfigError(f"--checkpoint: {err}") from None
    if not model.config.mapping:
        raise ConfigError(f"--checkpoint {config.checkpoint}: not a mapping network (train.py --mapping); "
                          "it has no obstacle detector to calibrate")
    try:
        _, warnings = data.verify_dataset(config.data, allow_incomplete=config.allow_incomplete)  # every checksum
        dataset = data.TrajectoryDataset(config.data)
    except (FileNotFoundError, ValueError) as err:
        raise ConfigError(f"--data: {err}") from None
    for warning in warnings:
        print(f"[calibrate] warning: {warning}", file=sys.stderr)
    if not dataset.has_images:
        raise ConfigError(f"--data {config.data}: the dataset stores no camera images (generate it for task A, B or C)")
    if dataset.manifest.get("split") == "test":
        raise ConfigError(f"--data {config.data}: a test-split dataset; calibrate on validation or training "
                          "demonstrations")
    if len(dataset) == 0:
        raise ConfigError(f"--data {config.data}: no trajectories")
    out = config.output
    if out.resolve() == config.checkpoint.resolve():
        raise ConfigError(f"--out {out}: the same file as --checkpoint; write the calibrated copy elsewhere")
    model.eval()
    result = calibrate(*detector_readings(model, dataset, progress=not config.no_progress))
    model_config = model.config.replace(map_evidence=tuple(tuple(v) for v in result["map_evidence"]))
    result.update(checkpoint=str(config.checkpoint), data=str(config.data), out=str(out))
    save_checkpoint(out, {k: v for k, v in checkpoint.items() if k not in ("format", "version")}
                    | {"config": model_config.to_dict(),
                       "calibration": {"data": str(config.data), "cells": result["cells"], "config": config.to_dict()}})
    print(json.dumps(result, indent=1))
    return result
