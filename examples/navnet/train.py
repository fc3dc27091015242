"""Train a NavNet from expert demonstrations (behaviour cloning through time).

Backpropagation through time over whole trajectories (optionally truncated), cross-entropy
between the predicted and the demonstrated actions on the real (unpadded) steps. One run
trains one curriculum stage; the next stage starts from its checkpoint::

    python -m examples.navnet.train --task grid --data data/grid --out runs/grid
    python -m examples.navnet.train --task A --data data/A --out runs/A --init runs/grid/best.pt
    python -m examples.navnet.train --task B --data data/B --out runs/B --init runs/A/best.pt
    python -m examples.navnet.train --task C --data data/C --out runs/C \\
        --init runs/A/best.pt --init-actor-visual runs/B/best.pt      # the paper's Task C init

DAgger: roll the trained network out with ``generate --learner``, then train on the union of
the demonstrations and the expert-labelled rollouts (the loss targets the expert's labels;
the network's filter is fed the actions that were executed)::

    python -m examples.navnet.generate --task A --envs 1000 --trajectories 2 --learner runs/A/best.pt --out data/A-dagger
    python -m examples.navnet.train --task A --data data/A data/A-dagger --out runs/A-dagger --init runs/A/best.pt

Task C with occupancy mapping (:mod:`examples.navnet.model.mapping`): add the obstacle
detector to a trained Task C network and train only it, on the demonstrations' cone readings::

    python -m examples.navnet.train --task C --mapping --data data/C --out runs/C-map \
        --init runs/C/best.pt --train-only obstacle_detector

Trained alone, the detector needs nothing but images and cone readings, so those epochs run
the detector only (the rest of the network is frozen, its losses are logged as NaN) at about
2.6 times the speed of a pass through the whole network (``benchmarks/train.py --tasks C-map``).

Multi-process (DistributedDataParallel; gloo on CPU, nccl on GPU; only rank 0 writes)::

    torchrun --nproc_per_node 2 -m examples.navnet.train --task A --data data/A --out runs/A

Outputs in ``--out``: ``last.pt`` (every epoch, atomic), ``best.pt`` (lowest validation
loss; with ``--mapping`` plus ``--cone-loss`` times the detector's; the detector's alone
when only it trains), ``log.jsonl`` (one JSON line per epoch, the log VIN and QMDP-net
write), ``curve.png``, ``summary.json``. ``--resume`` continues from ``last.pt`` exactly
(weights, optimiser, scheduler, epoch, RNG states; the data order is a function of the seed
and the epoch).

``--config FILE`` reads the options from a JSON (or TOML) file keyed by field name, e.g. one that
:func:`~examples.common.config_cli.write_config` wrote; options on the command line override it::

    torchrun --nproc_per_node 2 -m examples.navnet.train --config runs/A/train_config.json

The options are the fields of :class:`~examples.navnet.training.config.TrainConfig`, and the work
is :func:`~examples.navnet.training.checked_run.run`; this file is the command line around them.
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

from examples.common.cli import run_cli
from examples.common.config_cli import ConfigError, build_parser as parser_of, parse_config
from examples.navnet.training.config import TrainConfig
from examples.navnet.training.checked_run import run

__all__ = ["build_parser", "main"]

PROG = "python -m examples.navnet.train"


def build_parser():
    """The command-line interface: one option per field of :class:`TrainConfig` (``--help`` lists them)."""
    return parser_of(TrainConfig, prog=PROG, description=TrainConfig.__doc__)


def main(argv: Optional[Sequence[str]] = None) -> dict:
    """Entry point: parse ``argv`` into a :class:`TrainConfig` and :func:`run` it; the run's summary.

    A config the dataclass refuses, or one that cannot run here (a missing file, ``--resume``
    with other options), is a usage error (exit status 2).

    Raises:
        DataError: a dataset is incomplete (without ``--allow-incomplete``), inconsistent or
            has a missing, truncated or corrupted shard (named).
        CheckpointError: ``--resume`` finds an unreadable or unrelated ``last.pt``.
    """
    parser = build_parser()
    config = parse_config(parser, TrainConfig, argv)
    try:
        return run(config)
    except ConfigError as err:
        parser.error(str(err))


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG))
