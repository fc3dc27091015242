"""Measure a mapping network's obstacle detector on validation demonstrations and bound its evidence.

The occupancy map adds one reading's logit per cone cell, clipped. One clip for every cell
treats them alike, but they are not: on Task C's validation demonstrations a trained
detector reads the cell straight ahead right 99 % of the time and a cell three ahead and to
the side 80-85 % of the time, and says "occupied" with much more weight than "free"
(furniture fills a few percent of the floor, so a wrong "occupied" is rarer than a wrong
"free"). This command runs the detector over a dataset's images, counts its true and false
readings per cone cell on the cells a map can write (not walls of the floor map), and writes
a copy of the checkpoint whose ``map_evidence`` holds the log-likelihood ratios
(:func:`~examples.navnet.model.mapping.detector_evidence_limits`)::

    python -m examples.navnet.calibrate --checkpoint runs/C-map/best.pt --data runs/data/C-val \\
        --out runs/C-map/calibrated.pt

Use validation (or training) demonstrations, never test environments. The printed JSON
holds per cone cell the counts, rates and the two limits.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional, Sequence

import torch

from examples.navnet import data
from examples.common.cli import positive_int, run_cli
from examples.navnet.evaluation.calibration import calibrate, detector_readings

__all__ = ["build_parser", "detector_readings", "calibrate", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(prog="python -m examples.navnet.calibrate", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True, help="a mapping network (train.py --mapping)")
    p.add_argument("--data", type=Path, required=True,
                   help="demonstrations with camera images (generate --split val), not test environments")
    p.add_argument("--out", type=Path, default=None,
                   help="the calibrated checkpoint (default: calibrated.pt beside --checkpoint)")
    p.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads")
    p.add_argument("--allow-incomplete", action="store_true",
                   help="calibrate on a dataset whose generation did not finish, with a warning (refused without it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: Optional[Sequence[str]] = None) -> dict:
    """Entry point: writes the calibrated checkpoint, prints and returns the calibration."""
    from examples.navnet.model import CheckpointError, load_model
    from examples.navnet.model.checkpoint import save_checkpoint

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        model, checkpoint = load_model(args.checkpoint)
    except (CheckpointError, FileNotFoundError) as err:
        parser.error(f"--checkpoint: {err}")
    if not model.config.mapping:
        parser.error(f"--checkpoint {args.checkpoint}: not a mapping network (train.py --mapping); "
                     "it has no obstacle detector to calibrate")
    try:
        _, warnings = data.verify_dataset(args.data, allow_incomplete=args.allow_incomplete)  # every shard's checksum
        dataset = data.TrajectoryDataset(args.data)
    except (FileNotFoundError, ValueError) as err:
        parser.error(f"--data: {err}")
    for warning in warnings:
        print(f"[calibrate] warning: {warning}", file=sys.stderr)
    if not dataset.has_images:
        parser.error(f"--data {args.data}: the dataset stores no camera images (generate it for task A, B or C)")
    if dataset.manifest.get("split") == "test":
        parser.error(f"--data {args.data}: a test-split dataset; calibrate on validation or training demonstrations")
    if len(dataset) == 0:
        parser.error(f"--data {args.data}: no trajectories")
    out = args.out or args.checkpoint.with_name("calibrated.pt")
    if out.resolve() == args.checkpoint.resolve():
        parser.error(f"--out {out}: the same file as --checkpoint; write the calibrated copy elsewhere")
    model.eval()
    result = calibrate(*detector_readings(model, dataset, progress=not args.no_progress))
    config = model.config.replace(map_evidence=tuple(tuple(v) for v in result["map_evidence"]))
    result.update(checkpoint=str(args.checkpoint), data=str(args.data), out=str(out))
    save_checkpoint(out, {k: v for k, v in checkpoint.items() if k not in ("format", "version")}
                    | {"config": config.to_dict(), "calibration": {"data": str(args.data), "cells": result["cells"]}})
    print(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    sys.exit(run_cli(main, "python -m examples.navnet.calibrate"))
