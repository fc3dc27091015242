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
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional, Sequence


from examples.navnet import data
from examples.common.cli import positive_int, run_cli
from examples.navnet.evaluation.diagnosis import diagnose

__all__ = ["build_parser", "diagnose", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(prog="python -m examples.navnet.diagnose", description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", type=Path, required=True, help="the network (ideally the one that drove --data)")
    p.add_argument("--data", type=Path, required=True, help="a rollout dataset of generate --learner")
    p.add_argument("--episodes", type=positive_int, default=25, help="episodes per outcome (default 25)")
    p.add_argument("--tail", type=positive_int, default=20, help="last steps averaged for the belief (default 20)")
    p.add_argument("--allow-incomplete", action="store_true",
                   help="read a dataset whose generation did not finish, with a warning (refused without it)")
    return p


def main(argv: Optional[Sequence[str]] = None) -> dict:
    """Entry point: prints and returns the statistics."""
    from examples.navnet.model import CheckpointError, load_model

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        model, _ = load_model(args.checkpoint)
    except (CheckpointError, FileNotFoundError) as err:
        parser.error(f"--checkpoint: {err}")
    try:
        manifest, warnings = data.verify_dataset(args.data, allow_incomplete=args.allow_incomplete)
    except (FileNotFoundError, ValueError) as err:
        parser.error(f"--data: {err}")
    for warning in warnings:
        print(f"[diagnose] warning: {warning}", file=sys.stderr)
    if not manifest.get("learner"):
        parser.error(f"--data {args.data}: expert demonstrations carry no labels to compare with; "
                     "give a rollout dataset of generate --learner")
    model.eval()
    result = diagnose(model, args.data, episodes=args.episodes, tail=args.tail)
    print(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    sys.exit(run_cli(main, "python -m examples.navnet.diagnose"))
