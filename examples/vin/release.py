"""Write a trained VIN into the shipped networks: a weights-only file and a measured model card.

It measures the checkpoint on the validation maps it was selected on and on the test maps (drawn
from the test seeds, as ``evaluate --pretrained`` draws them), records the rollouts of the first
``--regression-maps`` validation maps for the regression test, and writes ``FOLDER/<name>.pt``
and ``FOLDER/<name>.json`` (:mod:`examples.common.release`, the skeleton QMDP-net's release shares).

A network trained on several directories (``train.py`` takes several of one map size) is
released with all of them: the card lists each directory with its map distribution, and
measures on the ``--val`` directories pooled, and on each. The test and regression maps are
drawn as the first ``--val`` directory's, whose map distribution is the card's ``gridworld``.

Example::

    python -m examples.vin.release runs/vin/8/best.pt --name 8 --train data/vin/8/train \\
        --val data/vin/8/val --run runs/vin/8
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import torch

from examples.common.checkpoints import read_weights
from examples.common.cli import int_in, run_cli
from examples.common.config_cli import all_paths, check_fields, option, parse_config
from examples.common.config_cli import build_parser as parser_of
from examples.common.release import ReleaseConfig as BaseReleaseConfig
from examples.common.release import check_release, training_record, write_release
from examples.vin import pretrained
from examples.vin.data import GridworldDataset, held_out
from examples.vin.evaluate import MAX_HELD_OUT_MAPS, load_checkpoint
from examples.vin.gridworld import PAPER_SUCCESS
from examples.vin.metrics import measure
from examples.vin.model import VIN

__all__ = ["ReleaseConfig", "build_parser", "main", "regression_rollouts"]

PROG = "python -m examples.vin.release"
#: What the card keeps of each epoch of ``log.jsonl``.
EPOCH_FIELDS = ("epoch", "lr", "train_loss", "train_accuracy", "val_accuracy", "val_success", "val_traj_diff",
                "val_success_by_data", "elapsed")
_COUNTS = (("test_maps", int_in(1, MAX_HELD_OUT_MAPS)), ("regression_maps", int_in(1, 1000)))


@dataclass(frozen=True)
class ReleaseConfig(BaseReleaseConfig):
    """Write a trained VIN into the shipped networks."""

    name: str | None = option(None, "the shipped name (the map size: 8, 16, 28)", required=True)
    train: Path | tuple[Path, ...] | None = option(
        None, "the training dataset, or the several it was trained on (their manifests are summarised on the card)",
        required=True, type=Path, nargs="+")
    val: Path | tuple[Path, ...] | None = option(
        None, "the validation dataset the checkpoint was selected on, or the several (the first one's map "
              "distribution draws the test maps)", required=True, type=Path, nargs="+")
    test_maps: int = option(1000, "test maps measured (drawn from the test seeds)", type=_COUNTS[0][1])
    regression_maps: int = option(5, "validation maps whose rollouts the card keeps for the regression test",
                                  type=_COUNTS[1][1])

    def __post_init__(self) -> None:  # the common checks, with one or several training and validation directories
        check_fields(self, path_lists=("train", "val"))
        check_release(self, required=("checkpoint", "name", "train", "val"), paths=("checkpoint", "run", "folder"),
                      texts=("command", "description"))
        check_fields(self, numbers=_COUNTS)


def regression_rollouts(net: VIN, config, maps: int) -> dict:
    """Per-episode success and paths of ``net`` on the first ``maps`` validation maps."""
    data = held_out(config, maps, split="val")
    result = measure(net, data, keep_paths=True)
    return {"split": "val", "seeds": data.seeds.tolist(), "episode_success": result["episode_success"],
            "paths": [p.tolist() for p in result["paths"]]}


def _summary(m: dict) -> dict:
    return {k: v for k, v in m.items() if k not in ("episode_success", "paths")}


def _data_record(sets: list[GridworldDataset]) -> dict | list[dict]:
    """What the card keeps of a flag's datasets: one's manifest summary, as ever, or a list of several, each with
    its directory and map distribution."""
    records = [{**{k: d.manifest[k] for k in ("split", "first", "maps")}, "counts": d.manifest["counts"]}
               for d in sets]
    if len(sets) == 1:
        return records[0]
    return [{"directory": str(d.root), "gridworld": d.config.to_dict(), **r} for d, r in zip(sets, records)]


def build_parser() -> argparse.ArgumentParser:
    return parser_of(ReleaseConfig, prog=PROG, description=__doc__.split("\n")[0])


def main(argv=None) -> int:
    config = parse_config(build_parser(), ReleaseConfig, argv)
    torch.set_num_threads(1)
    weights = read_weights(config.checkpoint, kind="a VIN weights file (train.py's best.pt)")
    net = load_checkpoint(config.checkpoint)
    train = [GridworldDataset(d) for d in all_paths(config.train)]
    vals = [GridworldDataset(d) for d in all_paths(config.val)]
    val = GridworldDataset.concatenate(vals, what="the --val directories")
    grid = val.config
    results = {"val": _summary(measure(net, val)), "test": _summary(measure(net, held_out(grid, config.test_maps)))}
    # the pooled validation figures selected the epoch; each directory's besides
    by_data = {str(d.root): _summary(measure(net, d)) for d in vals} if len(vals) > 1 else {}
    for split, m in {**results, **by_data}.items():
        print(f"{config.name} {split}: accuracy {100 * m['accuracy']:.2f} %, success {100 * m['success']:.2f} %")
    if by_data:
        results["val_by_data"] = by_data
    data = {"train": _data_record(train), "val": _data_record(vals)}
    training = training_record(config, weights, data=data, epoch_fields=EPOCH_FIELDS,
                               selection="best validation success (then accuracy) over the epochs")
    write_release(config, pretrained.FOLDER, pretrained.ModelCard, net, gridworld=grid.to_dict(), training=training,
                  results={**results, "paper_success": PAPER_SUCCESS.get(grid.size)},
                  regression=regression_rollouts(net, grid, config.regression_maps))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main, PROG))
