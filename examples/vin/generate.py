"""Generate grid-world maps and shortest-path demonstrations for VIN: sharded and resumable.

The paper's sizes are the defaults: 5,000 training maps with 7 demonstrations each; validation
and test 1,000 maps with 7 start cells each. Each shard is one seed block, written atomically;
a rerun skips the complete shards, and a rerun with other settings into the same directory is
refused.

Example::

    python -m examples.vin.generate data/vin/8/train --size 8 --split train
    python -m examples.vin.generate data/vin/8/val --size 8 --split val
    python -m examples.vin.generate data/vin/8/test --size 8 --split test
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from tqdm import tqdm

from examples.common.shards import MANIFEST, DataError, resume_plan, seed_blocks
from examples.common.cli import non_negative_int, positive_int, run_cli
from examples.vin.data import dataset_settings, split_seeds, write_block, write_dataset_manifest
from examples.vin.gridworld import GridworldConfig

__all__ = ["generate", "main", "DEFAULT_MAPS"]

DEFAULT_MAPS = {"train": 5000, "val": 1000, "test": 1000}


def generate(root, config: GridworldConfig, *, split: str, maps: int, maps_per_shard: int = 500, first: int = 0,
             progress: bool = True) -> dict:
    """Write (or complete) the dataset ``root``; returns its manifest.

    Raises:
        DataError: ``root`` already holds a dataset (or shards) made with other settings.
    """
    root = Path(root)
    seeds = split_seeds(split, maps, first)
    args = {"split": split, "maps": maps, "maps_per_shard": maps_per_shard, "first": first}
    settings = dataset_settings(config, **args)
    manifest_path = root / MANIFEST
    if manifest_path.is_file():
        old = json.loads(manifest_path.read_text())
        differ = [k for k, v in settings.items() if old.get(k) != v]
        if differ:
            raise DataError(f"{root} holds a dataset with other settings ({', '.join(differ)}); use a new directory")
    blocks = seed_blocks(seeds.start, maps, maps_per_shard)
    todo = set(resume_plan(root, len(blocks), settings))
    write_dataset_manifest(root, config, **args, complete=not todo)
    start = time.time()
    for index, lo, hi in tqdm([b for b in blocks if b[0] in todo], desc=f"{split} shards", disable=not progress,
                              initial=len(blocks) - len(todo), total=len(blocks)):
        write_block(root, index, range(lo, hi), config, settings)
        todo.discard(index)
        write_dataset_manifest(root, config, **args, complete=not todo)
    return write_dataset_manifest(root, config, **args, complete=True, seconds_this_run=round(time.time() - start, 1))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m examples.vin.generate", description=__doc__.split("\n")[0])
    parser.add_argument("out", help="dataset directory (created; an interrupted run resumes)")
    parser.add_argument("--size", type=int, choices=[8, 16, 28], default=8, help="map size (the paper's 8, 16, 28)")
    parser.add_argument("--split", choices=["train", "val", "test"], default="train")
    parser.add_argument("--maps", type=positive_int, default=None,
                        help="maps (default: 5000 train, 1000 val and test)")
    parser.add_argument("--trajectories", type=positive_int, default=7, help="demonstrations per map (default 7)")
    parser.add_argument("--first", type=non_negative_int, default=0, help="first seed within the split's range")
    parser.add_argument("--maps-per-shard", type=positive_int, default=500, help="maps per shard file")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    config = GridworldConfig.paper(args.size, trajectories=args.trajectories)
    maps = args.maps if args.maps is not None else DEFAULT_MAPS[args.split]
    manifest = generate(args.out, config, split=args.split, maps=maps, maps_per_shard=args.maps_per_shard,
                        first=args.first, progress=not args.quiet)
    c = manifest["counts"]
    print(f"{args.out}: {c['envs']} maps, {c['kept']} demonstrations, {c['steps']} samples, {c['bytes'] / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main, "python -m examples.vin.generate"))
