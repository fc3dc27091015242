"""Evaluate the clairvoyant QMDP expert and print the paper's Table I metrics as JSON.

Usage::

    python -m examples.navnet.evaluate_expert --task A --split test --envs 200 --workers 2

One episode per environment, from the start pose drawn with ``numpy.random.default_rng([seed,
attempt])`` (attempt 0 by default, the first dataset attempt). Use ``--split train`` while tuning
the expert's design; the test range is for the final numbers only.

The options are the fields of
:class:`~examples.navnet.evaluation.expert_evaluation.EvaluateExpertConfig`, and the work is
:func:`~examples.navnet.evaluation.expert_evaluation.run`; this file is the command line around them.
"""

from __future__ import annotations

import sys
from typing import Optional, Sequence

from examples.common.cli import run_cli
from examples.common.config_cli import build_parser as parser_of, parse_config
from examples.navnet.evaluation.expert_evaluation import EvaluateExpertConfig, run

__all__ = ["build_parser", "main"]

PROG = "python -m examples.navnet.evaluate_expert"


def build_parser():
    """The command-line interface: one option per field of :class:`EvaluateExpertConfig`, each range-checked."""
    return parser_of(EvaluateExpertConfig, prog=PROG, description=EvaluateExpertConfig.__doc__)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point: prints the metrics as one JSON line; exit status 0 (a refused config exits with status 2)."""
    run(parse_config(build_parser(), EvaluateExpertConfig, argv))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, PROG))
