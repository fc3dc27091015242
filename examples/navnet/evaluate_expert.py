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

from examples.navnet.data import SPLIT_OFFSETS
from examples.navnet.episodes import ALL_TASKS, make_layout, sample_start

__all__ = ["PAPER_QMDP", "evaluate", "main"]

#: The paper's clairvoyant QMDP results (Table I): success rate, collision rate, steps to goal.
PAPER_QMDP = {
    "A": {"success_rate": 0.811, "collision_rate": 0.0, "mean_steps": 32.8},
    "B": {"success_rate": 0.841, "collision_rate": 0.0, "mean_steps": 31.1},
    "C": {"success_rate": 0.626, "collision_rate": 0.0, "mean_steps": 32.1},
}


def _episode(job: tuple) -> tuple:
    import torch

    from examples.navnet.expert import ClairvoyantExpert, ExpertConfig
    from examples.navnet.rollout import run_episode

    torch.set_num_threads(1)
    task, seed, attempt, config = job
    layout = make_layout(task, seed)
    start = sample_start(layout, task, np.random.default_rng([seed, attempt]))
    res = run_episode(layout, task, ClairvoyantExpert(ExpertConfig(**config)), start)
    return res.success, res.collided, res.collisions, res.steps


def evaluate(task: str, seeds, config: dict, *, attempt: int = 0, workers: int = 1) -> dict:
    """Run one expert episode per seed and summarise (``rollout.summarize`` metrics)."""
    from examples.navnet.rollout import EpisodeResult, summarize

    jobs = [(task, int(s), attempt, config) for s in seeds]
    if workers > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            rows = pool.map(_episode, jobs, chunksize=4)
    else:
        rows = list(map(_episode, jobs))
    empty = np.zeros((0, 3))
    results = [EpisodeResult(s, c, n, t, empty, empty[:, 0], empty, (0, 0, 0)) for s, c, n, t in rows]
    return summarize(results)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI."""
    from examples.navnet.expert import ExpertConfig

    p = argparse.ArgumentParser(prog="python -m examples.navnet.evaluate_expert", description=__doc__.split("\n")[0])
    p.add_argument("--task", choices=ALL_TASKS, required=True)
    p.add_argument("--split", choices=tuple(SPLIT_OFFSETS), default="train")
    p.add_argument("--envs", type=int, default=200)
    p.add_argument("--seed-offset", type=int, default=0)
    p.add_argument("--attempt", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    for f in fields(ExpertConfig):
        flag = "--" + f.name.replace("_", "-")
        if f.type in ("bool", bool):
            p.add_argument(flag, type=lambda s: s.lower() in ("1", "true", "yes"), default=f.default, metavar="BOOL")
        elif f.name == "sensing_map":
            p.add_argument(flag, choices=("collision", "floor"), default=f.default)
        else:
            p.add_argument(flag, type=type(f.default), default=f.default)
    args = p.parse_args(argv)
    if args.envs < 1:
        p.error(f"--envs must be >= 1, got {args.envs}")
    config = asdict(ExpertConfig(**{f.name: getattr(args, f.name) for f in fields(ExpertConfig)}))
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
    sys.exit(main())
