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

import torch

from examples.common.shards import generate_in_blocks
from examples.qmdpnet.data import dataset_settings, split_seeds, write_block, write_dataset_manifest
from examples.qmdpnet.pomdp import GridConfig

__all__ = ["generate", "main"]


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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m examples.qmdpnet.generate", description=__doc__.split("\n")[0])
    parser.add_argument("out", help="dataset directory (created; an interrupted run resumes)")
    parser.add_argument("--split", choices=["train", "val", "test"], default="train")
    parser.add_argument("--size", type=int, default=10, help="grid size N (default 10)")
    parser.add_argument("--envs", type=int, default=None, help="environments (default: 10000 train, 500 val/test)")
    parser.add_argument("--trajectories", type=int, default=None, help="episodes per environment (default: 5 train, 1 val/test)")
    parser.add_argument("--first", type=int, default=0, help="first seed within the split's range")
    parser.add_argument("--envs-per-shard", type=int, default=250)
    parser.add_argument("--p-move", type=float, default=GridConfig.p_move, help="move success probability (1: deterministic)")
    parser.add_argument("--p-obs", type=float, default=GridConfig.p_obs, help="observation bit accuracy (1: noise free)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    envs = args.envs if args.envs is not None else (10_000 if args.split == "train" else 500)
    trajectories = args.trajectories if args.trajectories is not None else (5 if args.split == "train" else 1)
    config = GridConfig(size=args.size, p_move=args.p_move, p_obs=args.p_obs)
    manifest = generate(args.out, config, split=args.split, envs=envs, trajectories=trajectories,
                        envs_per_shard=args.envs_per_shard, first=args.first, progress=not args.quiet)
    c = manifest["counts"]
    print(f"{args.out}: {c['envs']} environments, {c['kept']} episodes, expert successes "
          f"{manifest.get('successes', 0)} ({100 * manifest.get('successes', 0) / max(c['kept'], 1):.1f} %), "
          f"{c['steps']} steps, {c['bytes'] / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
