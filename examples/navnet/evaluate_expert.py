"""Evaluate the clairvoyant QMDP expert and print the paper's Table I metrics as JSON.

Usage::

    python -m examples.navnet.evaluate_expert --task A --split test --envs 200 --workers 2

One episode per environment, from the start pose drawn with ``numpy.random.default_rng([seed,
attempt])`` (attempt 0 by default, the first dataset attempt). Use ``--split train`` while tuning
the expert's design; the test range is for the final numbers only.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from dataclasses import asdict, fields

import numpy as np

from examples.common.cli import fraction, non_negative_float, non_negative_int, positive_int, run_cli
from examples.navnet.data import SPLIT_OFFSETS, SPLIT_SIZE
from examples.navnet.world.episodes import ALL_TASKS, make_layout, sample_start

__all__ = ["PAPER_QMDP", "evaluate", "build_parser", "main"]

#: The paper's clairvoyant QMDP results (Table I): success rate, collision rate, steps to goal.
PAPER_QMDP = {
    "A": {"success_rate": 0.811, "collision_rate": 0.0, "mean_steps": 32.8},
    "B": {"success_rate": 0.841, "collision_rate": 0.0, "mean_steps": 31.1},
    "C": {"success_rate": 0.626, "collision_rate": 0.0, "mean_steps": 32.1},
}


def boolean(text: str) -> bool:
    """``true``/``false`` (also 1/0, yes/no) as a bool; anything else is an argument error."""
    value = text.strip().lower()
    if value in ("1", "true", "yes"):
        return True
    if value in ("0", "false", "no"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def open_unit_half(text: str) -> float:
    """A number in (0, 0.5)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 0.5), got {text!r}") from None
    if not 0.0 < value < 0.5:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 0.5), got {value}")
    return value


def _episode(job: tuple) -> tuple:
    import torch

    from examples.navnet.expert import ClairvoyantExpert, ExpertConfig
    from examples.navnet.evaluation.rollout import run_episode

    torch.set_num_threads(1)
    task, seed, attempt, config = job
    layout = make_layout(task, seed)
    start = sample_start(layout, task, np.random.default_rng([seed, attempt]))
    res = run_episode(layout, task, ClairvoyantExpert(ExpertConfig(**config)), start)
    return res.success, res.collided, res.collisions, res.steps


def evaluate(task: str, seeds, config: dict, *, attempt: int = 0, workers: int = 1) -> dict:
    """Run one expert episode per seed and summarise (``rollout.summarize`` metrics)."""
    from examples.navnet.evaluation.rollout import EpisodeResult, summarize

    jobs = [(task, int(s), attempt, config) for s in seeds]
    if workers > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            rows = pool.map(_episode, jobs, chunksize=4)
    else:
        rows = list(map(_episode, jobs))
    empty = np.zeros((0, 3))
    results = [EpisodeResult(s, c, n, t, empty, empty[:, 0], empty, (0, 0, 0)) for s, c, n, t in rows]
    return summarize(results)


#: Help text and value type of each ``ExpertConfig`` flag (the dataclass validates the ranges again).
_EXPERT_FLAGS = {
    "noise": (open_unit_half, "bit flip probability of the cone sensor model the filter uses, in (0, 0.5)"),
    "goal_reward": (non_negative_float, "reward of the expert's planner for entering the goal cell"),
    "step_cost": (non_negative_float, "cost of every action in the expert's planner"),
    "collision_penalty": (non_negative_float, "cost of a blocked forward move in the expert's planner"),
    "gamma": (fraction, "discount of the expert's planner, in [0, 1)"),
    "num_iterations": (positive_int, "value-iteration steps K of the expert's planner"),
    "allow_stay": (boolean, "let the expert choose 'stay' (true/false)"),
    "sensing_map": (None, "map of the filter's observation model: the true occupancy (collision) or the floor map"),
}


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface (every flag is range-checked while parsing)."""
    from examples.navnet.expert import ExpertConfig

    p = argparse.ArgumentParser(prog="python -m examples.navnet.evaluate_expert", description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--task", choices=ALL_TASKS, required=True, help="task: 'grid' or A, B, C")
    p.add_argument("--split", choices=tuple(SPLIT_OFFSETS), default="train",
                   help="seed range of the environments (tune on train; test is for the final numbers)")
    p.add_argument("--envs", type=positive_int, default=200, help="number of environments (one episode each)")
    p.add_argument("--seed-offset", type=non_negative_int, default=0,
                   help="first environment inside the split's seed range (--seed-offset + --envs <= "
                        f"{SPLIT_SIZE})")
    p.add_argument("--attempt", type=non_negative_int, default=0,
                   help="which dataset attempt's start pose to use (0: the first attempt of generate)")
    p.add_argument("--workers", type=positive_int, default=1, help="worker processes")
    for f in fields(ExpertConfig):
        kind, text = _EXPERT_FLAGS[f.name]
        flag = "--" + f.name.replace("_", "-")
        if f.name == "sensing_map":
            p.add_argument(flag, choices=("collision", "floor"), default=f.default, help=text)
        else:
            p.add_argument(flag, type=kind, default=f.default, help=text,
                           metavar="BOOL" if kind is boolean else None)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the CLI."""
    from examples.navnet.expert import ExpertConfig

    p = build_parser()
    args = p.parse_args(argv)
    if args.seed_offset + args.envs > SPLIT_SIZE:
        p.error(f"--seed-offset {args.seed_offset} + --envs {args.envs} must stay within the {args.split} split's "
                f"{SPLIT_SIZE} seeds")
    try:
        config = asdict(ExpertConfig(**{f.name: getattr(args, f.name) for f in fields(ExpertConfig)}))
    except ValueError as err:
        p.error(f"expert settings: {err}")
    first = SPLIT_OFFSETS[args.split] + args.seed_offset
    t0 = time.time()
    stats = evaluate(args.task, range(first, first + args.envs), config, attempt=args.attempt, workers=args.workers)
    out = {
        "task": args.task,
        "split": args.split,
        "seeds": [first, first + args.envs],
        "expert": config,
        **stats,
        "paper_qmdp": PAPER_QMDP.get(args.task),
        "seconds": round(time.time() - t0, 1),
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main, "python -m examples.navnet.evaluate_expert"))
