"""Why do a network's episodes fail? Replay its DAgger rollouts offline and read its belief.

The rollouts of ``generate --learner`` store the poses, the executed actions and the expert's
labels. The network's filter sees only observations and executed actions, so feeding a rollout
back through it (teacher forcing) reproduces the beliefs and actions of the closed-loop episode
exactly when the checkpoint is the one that drove it (``replay_agreement`` = 1). Per outcome,
time-outs (episodes that used every step) against episodes that reached the goal::

    python -m examples.navnet.diagnose --checkpoint runs/C-dagger2/best.pt --data runs/data/C-dagger3 --episodes 25

prints, per outcome, the mean belief on the true pose over the last ``--tail`` steps
(``belief_on_true_pose``), how often the belief's mode is the true pose (``mode_is_true_pose``),
the share of steps whose action equals the expert's label (``agrees_with_expert``) and the
share of revisited poses (``revisited_poses``). A mislocalised failure has a low belief on
the true pose; an actor failure has a sharp, correct belief and low agreement.

The options are the fields of :class:`~examples.navnet.evaluation.diagnosis.DiagnoseConfig`,
and the work is :func:`~examples.navnet.evaluation.diagnosis.run`; this file is the command
line around them.
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

from examples.common.cli import run_cli
from examples.common.config_cli import ConfigError, build_parser as parser_of, parse_config
from examples.navnet.evaluation.diagnosis import DiagnoseConfig, run

__all__ = ["build_parser", "main"]

PROG = "python -m examples.navnet.diagnose"


def build_parser():
    """The command-line interface: one option per field of :class:`DiagnoseConfig`."""
    return parser_of(DiagnoseConfig, prog=PROG, description=DiagnoseConfig.__doc__)


def main(argv: Optional[Sequence[str]] = None) -> dict:
    """Entry point: prints and returns the statistics.

    A config the dataclass refuses, or one that cannot run here (an unreadable checkpoint, a
    dataset without expert labels), is a usage error (exit status 2).
    """
    parser = build_parser()
    config = parse_config(parser, DiagnoseConfig, argv)
    try:
        return run(config)
    except ConfigError as err:
        parser.error(str(err))


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG))
