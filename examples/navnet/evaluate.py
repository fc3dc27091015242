"""Closed-loop evaluation on held-out environments, in the layout of the paper's Table I.

Each trained network (and the clairvoyant QMDP expert) drives the robot in the simulator on
test environments (seeds ``examples.common.splits.SPLIT_OFFSETS["test"] + [offset, offset + envs)``, never
used for training or validation), from the same start poses for every policy::

    python -m examples.navnet.evaluate --checkpoint A=runs/A/best.pt --checkpoint B=runs/B/best.pt \\
        --checkpoint C=runs/C/best.pt --envs 200 --out results/

Outputs in ``--out``: ``results.json`` (every metric and setting, each episode's outcome, the
success rates' 95 % Wilson intervals and, per task, NavNet against the expert on the same
episodes with McNemar's exact test; ``examples/common/stats.py``), ``table.md`` (also printed), and episode
pictures ``episode_<task>_<k>.gif`` / ``.png`` (camera view, map with the path, belief heatmap).

``--seeds`` runs chosen environments instead, for instance an earlier run's failures again,
with pictures or an ablation (the start poses and action seeds are those of the full run)::

    python -m examples.navnet.evaluate --split val --seeds 1000309 1000964 --checkpoint C=runs/C-map/calibrated.pt \
        --true-cones --no-expert --pictures 2 --out failures/

The options are the fields of :class:`~examples.navnet.evaluation.stage.EvaluateConfig`, and
the work is :func:`~examples.navnet.evaluation.stage.run`; this file is the command line around them.
"""

from __future__ import annotations

from typing import Optional, Sequence

from examples.common.cli import run_cli
from examples.common.config_cli import ConfigError, build_parser as parser_of, parse_config
from examples.navnet.evaluation.closed_loop import PolicySpec, evaluate, evaluate_in_workers, held_out_seeds, start_pose
from examples.navnet.evaluation.pictures import episode_frames
from examples.navnet.evaluation.stage import EvaluateConfig, run
from examples.navnet.evaluation.table import PAPER_TABLE, format_paired, format_table

__all__ = ["build_parser", "main", "EvaluateConfig", "run", "evaluate", "evaluate_in_workers", "start_pose",
           "held_out_seeds", "format_table", "format_paired", "episode_frames", "PAPER_TABLE", "PolicySpec"]

PROG = "python -m examples.navnet.evaluate"


def build_parser():
    """The command-line interface: one option per field of :class:`EvaluateConfig`."""
    return parser_of(EvaluateConfig, prog=PROG, description=EvaluateConfig.__doc__)


def main(argv: Optional[Sequence[str]] = None) -> dict:
    """Entry point; returns the results dict (also written to OUT/results.json)."""
    parser = build_parser()
    config = parse_config(parser, EvaluateConfig, argv)
    try:
        return run(config)
    except ConfigError as err:
        parser.error(str(err))


if __name__ == "__main__":
    raise SystemExit(run_cli(main, PROG))
