"""Generate QMDP expert demonstrations of the grid POMDP: sharded and resumable.

The reference code's sizes are the defaults: training 10,000 environments x 5 episodes, test
500 x 1. Each shard is one seed block, generated batched (all its environments planned and
rolled out at once) and written atomically; a rerun skips the complete shards, and a rerun with
other settings into the same directory is refused.

Example::

    python -m examples.qmdpnet.generate data/qmdpnet/grid10/train --split train --size 10
    python -m examples.qmdpnet.generate data/qmdpnet/grid10/val --split val --envs 500 --trajectories 1
    python -m examples.qmdpnet.generate data/qmdpnet/grid10/test --split test --envs 500 --trajectories 1
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import torch

from examples.common.cli import float_in, int_in, run_cli, threads_count
from examples.common.config_cli import build_parser as parser_of
from examples.common.config_cli import check_fields, option, parse_config
from examples.common.shards import generate_in_blocks
from examples.common.splits import SPLIT_SIZE, split_seeds
from examples.qmdpnet.data import dataset_settings, write_block, write_dataset_manifest
from examples.qmdpnet.pomdp import MAX_SIZE, GridConfig

__all__ = ["GenerateConfig", "generate", "build_parser", "main", "grid_size", "move_probability",
           "observation_accuracy"]

PROG = "python -m examples.qmdpnet.generate"
SPLITS = ("train", "val", "test")
#: Episodes per environment.
MAX_TRAJECTORIES = 1000
#: Environments per shard: a shard's environments are planned and rolled out at once, in memory.
MAX_ENVS_PER_SHARD = 10_000

#: ``--size``: what :class:`~examples.qmdpnet.pomdp.GridConfig` takes.
grid_size = int_in(4, MAX_SIZE)
#: ``--p-move``: a probability in (0, 1].
move_probability = float_in(0.0, 1.0, open_low=True)
#: ``--p-obs``: a bit is more often right than wrong, in (0.5, 1].
observation_accuracy = float_in(0.5, 1.0, open_low=True)


def generate(root, config: GridConfig, *, split: str, envs: int, trajectories: int, envs_per_shard: int = 250,
             first: int = 0, progress: bool = True) -> dict:
    """Write (or complete) the dataset ``root``; returns its manifest.

    Raises:
        DataError: ``root`` already holds a dataset (or shards) made with other settings.
    """
    seeds = split_seeds(split, envs, first)
    args = {"split": split, "envs": envs, "trajectories": trajectories, "envs_per_shard": envs_per_shard, "first": first}
    settings = dataset_settings(config, **args)
    return generate_in_blocks(
        root, settings, seeds, envs_per_shard,
        lambda index, block: write_block(root, index, block, config, trajectories, settings),
        lambda **extra: write_dataset_manifest(root, config, **args, **extra),
        progress=progress, desc=f"{split} shards")


@dataclass(frozen=True)
class GenerateConfig:
    """Generate QMDP expert demonstrations of the grid POMDP."""

    out: Path | None = option(None, "dataset directory (created; an interrupted run resumes)", positional=True,
                              type=Path)
    split: str = option("train", "which split's seeds", choices=SPLITS)
    size: int = option(10, f"grid size N, 4 to {MAX_SIZE}", type=grid_size)
    envs: int | None = option(None, "environments (default: 10000 train, 500 val/test)", type=int_in(1, SPLIT_SIZE))
    trajectories: int | None = option(None, "episodes per environment (default: 5 train, 1 val/test)",
                                      type=int_in(1, MAX_TRAJECTORIES))
    first: int = option(0, "first seed within the split's range", type=int_in(0, SPLIT_SIZE - 1))
    envs_per_shard: int = option(250, "environments per shard file (one shard is planned and held in memory)",
                                 type=int_in(1, MAX_ENVS_PER_SHARD))
    p_move: float = option(GridConfig.p_move, "move success probability, in (0, 1] (1: deterministic)",
                           type=move_probability)
    p_obs: float = option(GridConfig.p_obs, "observation bit accuracy, in (0.5, 1] (1: noise free)",
                          type=observation_accuracy)
    threads: int = option(1, "torch threads", type=threads_count)
    quiet: bool = option(False, "no progress bar")

    def __post_init__(self) -> None:
        check_fields(self, required=("out",), paths=("out",), choices=(("split", SPLITS),), switches=("quiet",),
                     numbers=(("size", grid_size), ("envs", int_in(1, SPLIT_SIZE)),
                              ("trajectories", int_in(1, MAX_TRAJECTORIES)), ("first", int_in(0, SPLIT_SIZE - 1)),
                              ("envs_per_shard", int_in(1, MAX_ENVS_PER_SHARD)), ("p_move", move_probability),
                              ("p_obs", observation_accuracy), ("threads", threads_count)))
        if self.first + self.env_count > SPLIT_SIZE:
            raise ValueError(f"--first {self.first} + --envs {self.env_count} leave the {self.split} split's "
                             f"{SPLIT_SIZE} seeds")

    @property
    def env_count(self) -> int:
        """``envs``, or the split's default."""
        return self.envs if self.envs is not None else (10_000 if self.split == "train" else 500)

    @property
    def trajectory_count(self) -> int:
        """``trajectories``, or the split's default."""
        return self.trajectories if self.trajectories is not None else (5 if self.split == "train" else 1)


def build_parser() -> argparse.ArgumentParser:
    return parser_of(GenerateConfig, prog=PROG, description=__doc__.split("\n")[0])


def main(argv=None) -> int:
    config = parse_config(build_parser(), GenerateConfig, argv)
    torch.set_num_threads(config.threads)
    pomdp = GridConfig(size=config.size, p_move=config.p_move, p_obs=config.p_obs)
    manifest = generate(config.out, pomdp, split=config.split, envs=config.env_count,
                        trajectories=config.trajectory_count, envs_per_shard=config.envs_per_shard,
                        first=config.first, progress=not config.quiet)
    c = manifest["counts"]
    print(f"{config.out}: {c['envs']} environments, {c['kept']} episodes, expert successes "
          f"{manifest.get('successes', 0)} ({100 * manifest.get('successes', 0) / max(c['kept'], 1):.1f} %), "
          f"{c['steps']} steps, {c['bytes'] / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main, PROG))
