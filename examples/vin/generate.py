"""Generate grid-world maps and shortest-path demonstrations for VIN: sharded and resumable.

The paper's sizes are the defaults: 5,000 training maps with 7 demonstrations each; validation
and test 1,000 maps with 7 start cells each. Each shard is one seed block, written atomically;
a rerun skips the complete shards, and a rerun with other settings into the same directory is
refused.

Example::

    python -m examples.vin.generate data/vin/8/train --size 8 --split train
    python -m examples.vin.generate data/vin/8/val --size 8 --split val
    python -m examples.vin.generate data/vin/8/test --size 8 --split test
    python -m examples.vin.generate data/vin/28/test-reference --size 28 --split test \
        --distribution reference-test
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from examples.common.cli import int_in, run_cli
from examples.common.config_cli import build_parser as parser_of
from examples.common.config_cli import check_fields, option, parse_config
from examples.common.shards import generate_in_blocks
from examples.common.splits import SPLIT_SIZE, split_seeds
from examples.vin.data import dataset_settings, write_block, write_dataset_manifest
from examples.vin.gridworld import DISTRIBUTIONS, GridworldConfig

__all__ = ["GenerateConfig", "generate", "build_parser", "main", "DEFAULT_MAPS"]

PROG = "python -m examples.vin.generate"
DEFAULT_MAPS = {"train": 5000, "val": 1000, "test": 1000}
SIZES = (8, 16, 28)
SPLITS = ("train", "val", "test")
#: Demonstrations (start cells) per map: a map has at most size x size of them.
MAX_TRAJECTORIES = 1000
#: Maps per shard: a shard is made and written in memory.
MAX_MAPS_PER_SHARD = 10_000


def generate(root, config: GridworldConfig, *, split: str, maps: int, maps_per_shard: int = 500, first: int = 0,
             progress: bool = True) -> dict:
    """Write (or complete) the dataset ``root``; returns its manifest.

    Raises:
        DataError: ``root`` already holds a dataset (or shards) made with other settings.
    """
    if maps < 1:
        raise ValueError(f"maps must be >= 1, got {maps}")
    seeds = split_seeds(split, maps, first)
    args = {"split": split, "maps": maps, "maps_per_shard": maps_per_shard, "first": first}
    settings = dataset_settings(config, **args)
    return generate_in_blocks(
        root, settings, seeds, maps_per_shard,
        lambda index, block: write_block(root, index, block, config, settings),
        lambda **extra: write_dataset_manifest(root, config, **args, **extra),
        progress=progress, desc=f"{split} shards")


@dataclass(frozen=True)
class GenerateConfig:
    """Generate grid-world maps and shortest-path demonstrations for VIN."""

    out: Path | None = option(None, "dataset directory (created; an interrupted run resumes)", positional=True,
                              type=Path)
    size: int = option(8, "map size (the paper's 8, 16, 28)", type=int, choices=SIZES)
    split: str = option("train", "which split's seeds", choices=SPLITS)
    distribution: str = option("project", "map distribution: the project's (default, the shipped networks' data), "
                                          "or the reference generator's with the paper's settings or its test.py's",
                               choices=DISTRIBUTIONS)
    maps: int | None = option(None, "maps (default: 5000 train, 1000 val and test)", type=int_in(1, SPLIT_SIZE))
    trajectories: int = option(7, "demonstrations per map", type=int_in(1, MAX_TRAJECTORIES))
    first: int = option(0, "first seed within the split's range", type=int_in(0, SPLIT_SIZE - 1))
    maps_per_shard: int = option(500, "maps per shard file (one shard is held in memory)",
                                 type=int_in(1, MAX_MAPS_PER_SHARD))
    quiet: bool = option(False, "no progress bar")

    def __post_init__(self) -> None:
        check_fields(self, required=("out",), paths=("out",), choices=(("size", SIZES), ("split", SPLITS),
                                                                        ("distribution", DISTRIBUTIONS)),
                     numbers=(("maps", int_in(1, SPLIT_SIZE)), ("trajectories", int_in(1, MAX_TRAJECTORIES)),
                              ("first", int_in(0, SPLIT_SIZE - 1)), ("maps_per_shard", int_in(1, MAX_MAPS_PER_SHARD))),
                     switches=("quiet",))
        if self.first + self.map_count > SPLIT_SIZE:
            raise ValueError(f"--first {self.first} + --maps {self.map_count} leave the {self.split} split's "
                             f"{SPLIT_SIZE} seeds")

    @property
    def map_count(self) -> int:
        """``maps``, or the split's default."""
        return self.maps if self.maps is not None else DEFAULT_MAPS[self.split]


def build_parser() -> argparse.ArgumentParser:
    return parser_of(GenerateConfig, prog=PROG, description=__doc__.split("\n")[0])


def main(argv=None) -> int:
    config = parse_config(build_parser(), GenerateConfig, argv)
    world = GridworldConfig.named(config.distribution, config.size, trajectories=config.trajectories)
    manifest = generate(config.out, world, split=config.split, maps=config.map_count,
                        maps_per_shard=config.maps_per_shard, first=config.first, progress=not config.quiet)
    c = manifest["counts"]
    print(f"{config.out}: {c['envs']} maps, {c['kept']} demonstrations, {c['steps']} samples, "
          f"{c['bytes'] / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main, PROG))
