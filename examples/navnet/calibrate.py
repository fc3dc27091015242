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

The options are the fields of :class:`~examples.navnet.evaluation.calibrated_checkpoint.CalibrateConfig`,
and the work is :func:`~examples.navnet.evaluation.calibrated_checkpoint.run`; this file is the
command line around them.
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

from examples.common.cli import run_cli
from examples.common.config_cli import ConfigError, build_parser as parser_of, parse_config
from examples.navnet.evaluation.calibrated_checkpoint import CalibrateConfig, run

__all__ = ["build_parser", "main"]

PROG = "python -m examples.navnet.calibrate"


def build_parser():
    """The command-line interface: one option per field of :class:`CalibrateConfig`."""
    return parser_of(CalibrateConfig, prog=PROG, description=CalibrateConfig.__doc__)


def main(argv: Optional[Sequence[str]] = None) -> dict:
    """Entry point: writes the calibrated checkpoint, prints and returns the calibration."""
    parser = build_parser()
    config = parse_config(parser, CalibrateConfig, argv)
    try:
        return run(config)
    except ConfigError as err:
        parser.error(str(err))


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG))
