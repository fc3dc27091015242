"""The clairvoyant QMDP expert alone: its typed config and ``run(config)``, the paper's Table I metrics.

One episode per environment, from the start pose drawn with ``numpy.random.default_rng([seed,
attempt])`` (attempt 0 by default, the first dataset attempt). Tune the expert's design on the
train split; the test range is for the final numbers only.

:class:`EvaluateExpertConfig` describes one such evaluation: ``python -m
examples.navnet.evaluate_expert`` generates its command line from it
(:mod:`examples.common.config_cli`; a field's name is its option's, ``seed_offset`` for
``--seed-offset``). Its expert fields are those of
:class:`~examples.navnet.expert.ExpertConfig`, with the same defaults. It checks itself once,
when made.

Example:
    >>> config = EvaluateExpertConfig(task="A", split="val", envs=3, seed_offset=5)
    >>> config.environment_seeds(), config.expert_config().gamma
    (range(1000005, 1000008), 0.99)
    >>> EvaluateExpertConfig(task="A", gamma=1.0)
    Traceback (most recent call last):
    ...
    ValueError: --gamma: expected a number in [0, 1), got 1.0
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, fields
from typing import Optional

import numpy as np

from examples.common.cli import (discount, non_negative_float, non_negative_int, planning_steps_count, positive_int,
                                 workers_count)
from examples.common.config_cli import check_choice, check_field, config_to_dict, flag_of, option
from examples.common.splits import SPLIT_OFFSETS, SPLIT_SIZE
from examples.navnet.expert import ExpertConfig
from examples.navnet.world.episodes import ALL_TASKS, make_layout, sample_start

__all__ = ["EvaluateExpertConfig", "run", "evaluate", "PAPER_QMDP", "boolean", "open_unit_half", "SENSING_MAPS"]

#: The paper's clairvoyant QMDP results (Table I): success rate, collision rate, steps to goal.
PAPER_QMDP = {
    "A": {"success_rate": 0.811, "collision_rate": 0.0, "mean_steps": 32.8},
    "B": {"success_rate": 0.841, "collision_rate": 0.0, "mean_steps": 31.1},
    "C": {"success_rate": 0.626, "collision_rate": 0.0, "mean_steps": 32.1},
}
#: The maps the expert's filter can compute its observation model on (``ExpertConfig.sensing_map``).
SENSING_MAPS = ("collision", "floor")
_EXPERT = ExpertConfig()  # the expert's defaults, which the options share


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


#: Number-valued fields and the command line's parser of each (which ``__post_init__`` applies too).
_NUMBERS = (("envs", positive_int), ("seed_offset", non_negative_int), ("attempt", non_negative_int),
            ("workers", workers_count), ("noise", open_unit_half), ("goal_reward", non_negative_float),
            ("step_cost", non_negative_float), ("collision_penalty", non_negative_float), ("gamma", discount),
            ("num_iterations", planning_steps_count))


@dataclass(frozen=True)
class EvaluateExpertConfig:
    """Evaluate the clairvoyant QMDP expert and print the paper's Table I metrics as JSON."""

    task: Optional[str] = option(None, "task: 'grid' or A, B, C", choices=ALL_TASKS, required=True)
    split: str = option("train", "seed range of the environments (tune on train; test is for the final numbers)",
                        choices=tuple(SPLIT_OFFSETS))
    envs: int = option(200, "number of environments (one episode each)", type=positive_int)
    seed_offset: int = option(0, "first environment inside the split's seed range (--seed-offset + --envs <= "
                                 f"{SPLIT_SIZE})", type=non_negative_int)
    attempt: int = option(0, "which dataset attempt's start pose to use (0: the first attempt of generate)",
                          type=non_negative_int)
    workers: int = option(1, "worker processes (at most MAX_WORKERS; never more than --envs start)", type=workers_count)
    noise: float = option(_EXPERT.noise, "bit flip probability of the cone sensor model the filter uses, in (0, 0.5)",
                          type=open_unit_half)
    goal_reward: float = option(_EXPERT.goal_reward, "reward of the expert's planner for entering the goal cell",
                                type=non_negative_float)
    step_cost: float = option(_EXPERT.step_cost, "cost of every action in the expert's planner",
                              type=non_negative_float)
    collision_penalty: float = option(_EXPERT.collision_penalty,
                                      "cost of a blocked forward move in the expert's planner",
                                      type=non_negative_float)
    gamma: float = option(_EXPERT.gamma, "discount of the expert's planner, in [0, 1)", type=discount)
    num_iterations: int = option(_EXPERT.num_iterations, "value-iteration steps K of the expert's planner",
                                 type=planning_steps_count)
    allow_stay: bool = option(_EXPERT.allow_stay, "let the expert choose 'stay' (true/false)", type=boolean,
                              metavar="BOOL", action="store")  # a value, not a switch: --allow-stay true
    sensing_map: str = option(_EXPERT.sensing_map, "map of the filter's observation model: the true occupancy "
                                                   "(collision) or the floor map", choices=SENSING_MAPS)

    def __post_init__(self) -> None:
        if self.task is None:
            raise ValueError("--task is required")
        check_choice(self.task, ALL_TASKS, "task")
        check_choice(self.split, tuple(SPLIT_OFFSETS), "split")
        check_choice(self.sensing_map, SENSING_MAPS, "sensing_map")
        for name, parse in _NUMBERS:
            value = check_field(parse, getattr(self, name), name)
            if value is None:
                raise ValueError(f"{flag_of(name)}: expected a number, got None")
            object.__setattr__(self, name, value)
        if not isinstance(self.allow_stay, bool):
            raise ValueError(f"--allow-stay: expected True or False, got {self.allow_stay!r}")
        if self.seed_offset + self.envs > SPLIT_SIZE:
            raise ValueError(f"--seed-offset {self.seed_offset} + --envs {self.envs} must stay within the "
                             f"{self.split} split's {SPLIT_SIZE} seeds")
        try:
            self.expert_config()
        except ValueError as err:
            raise ValueError(f"expert settings: {err}") from None

    def expert_config(self) -> ExpertConfig:
        """The expert the options describe."""
        return ExpertConfig(**{f.name: getattr(self, f.name) for f in fields(ExpertConfig)})

    def environment_seeds(self) -> range:
        """The environments to run: ``envs`` from ``seed_offset`` in the split's seed range."""
        first = SPLIT_OFFSETS[self.split] + self.seed_offset
        return range(first, first + self.envs)

    def to_dict(self) -> dict:
        """Plain JSON data."""
        return config_to_dict(self)


def _episode(job: tuple) -> tuple:
    import torch

    from examples.navnet.expert import ClairvoyantExpert
    from examples.navnet.world.rollout import run_episode

    torch.set_num_threads(1)
    task, seed, attempt, config = job
    layout = make_layout(task, seed)
    start = sample_start(layout, task, np.random.default_rng([seed, attempt]))
    res = run_episode(layout, task, ClairvoyantExpert(ExpertConfig(**config)), start)
    return res.success, res.collided, res.collisions, res.steps


def evaluate(task: str, seeds, config: dict, *, attempt: int = 0, workers: int = 1) -> dict:
    """Run one expert episode per seed and summarise (``rollout.summarize`` metrics).

    ``config`` holds the :class:`~examples.navnet.expert.ExpertConfig` fields (``asdict``).
    """
    from examples.navnet.world.rollout import EpisodeResult, summarize

    jobs = [(task, int(s), attempt, config) for s in seeds]
    workers = min(workers, len(jobs))  # a pool of more processes than jobs only costs memory
    if workers > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            rows = pool.map(_episode, jobs, chunksize=4)
    else:
        rows = list(map(_episode, jobs))
    empty = np.zeros((0, 3))
    results = [EpisodeResult(s, c, n, t, empty, empty[:, 0], empty, (0, 0, 0)) for s, c, n, t in rows]
    return summarize(results)


def run(config: EvaluateExpertConfig) -> dict:
    """The expert of ``config`` on its environments: its metrics beside the paper's, also printed as JSON."""
    expert = asdict(config.expert_config())
    seeds = config.environment_seeds()
    t0 = time.time()
    stats = evaluate(config.task, seeds, expert, attempt=config.attempt, workers=config.workers)
    out = {
        "task": config.task,
        "split": config.split,
        "seeds": [seeds.start, seeds.stop],
        "expert": expert,
        **stats,
        "paper_qmdp": PAPER_QMDP.get(config.task),
        "seconds": round(time.time() - t0, 1),
    }
    print(json.dumps(out))
    return out
