"""Write a trained QMDP-net into the shipped policies: weights-only file and a measured model card.

It evaluates the checkpoint closed loop beside the expert on the validation episodes and on the
test episodes (the seeds as ``evaluate`` draws them), records per-episode outcomes on the first
``--regression-envs`` validation seeds for the regression test, and writes
``FOLDER/<name>.pt`` and ``FOLDER/<name>.json`` (:mod:`examples.common.release`, the skeleton
VIN's release shares).

Example::

    python -m examples.qmdpnet.release runs/qmdpnet/grid10/best.pt --name grid10 \\
        --train data/qmdpnet/grid10/train --val data/qmdpnet/grid10/val --run runs/qmdpnet/grid10
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import torch

import algoprior as ap
from examples.common.checkpoints import read_weights
from examples.common.cli import int_in, run_cli
from examples.common.config_cli import build_parser as parser_of
from examples.common.config_cli import check_fields, option, parse_config
from examples.common.release import ReleaseConfig as BaseReleaseConfig
from examples.common.release import training_record, write_release
from examples.common.splits import split_seeds
from examples.qmdpnet import pretrained
from examples.qmdpnet.data import GridDataset, episodes_of
from examples.qmdpnet.evaluate import (
    MAX_HELD_OUT_ENVS,
    PAPER_TABLE,
    _jsonable,
    compare,
    format_report,
    held_out_episodes,
)
from examples.qmdpnet.model import NetPolicy
from examples.qmdpnet.rollout import rollout
from examples.qmdpnet.train import load_weights

__all__ = ["ReleaseConfig", "EPOCH_FIELDS", "regression_outcomes", "build_parser", "main"]

PROG = "python -m examples.qmdpnet.release"
#: What the card keeps of each epoch of ``log.jsonl`` (the fields a log has).
EPOCH_FIELDS = ("epoch", "stage", "lr", "train_loss", "train_accuracy", "val_episodes", "val_successes",
                "val_success_rate", "val_collision_rate", "val_collision_rate_successes", "val_mean_steps",
                "val_mean_steps_with_stay", "train_seconds", "val_seconds", "elapsed")
_COUNTS = (("test_envs", int_in(1, MAX_HELD_OUT_ENVS)), ("regression_envs", int_in(1, 1000)))


@dataclass(frozen=True)
class ReleaseConfig(BaseReleaseConfig):
    """Write a trained QMDP-net into the shipped policies."""

    test_envs: int = option(500, "test environments measured (one episode each, from the test seeds)",
                            type=_COUNTS[0][1])
    regression_envs: int = option(20, "validation seeds whose outcomes the card keeps for the regression test",
                                  type=_COUNTS[1][1])

    def __post_init__(self) -> None:
        super().__post_init__()
        check_fields(self, numbers=_COUNTS)


def regression_outcomes(net, config, envs: int) -> dict:
    """Per-episode success of ``net`` on the first ``envs`` validation seeds (one episode each)."""
    episodes = held_out_episodes(config, envs, split="val")
    with ap.validation(False), torch.no_grad():
        out = rollout(NetPolicy(net.eval()), episodes, config)
    return {"split": "val", "seeds": episodes["seed"].tolist(), "success": out["success"].tolist(),
            "steps": out["steps"].tolist()}


def _seeds(split: str, envs: int, first: int = 0) -> list[int]:
    seeds = split_seeds(split, envs, first)
    return [seeds.start, seeds.stop]


def build_parser() -> argparse.ArgumentParser:
    return parser_of(ReleaseConfig, prog=PROG, description=__doc__.split("\n")[0])


def main(argv=None) -> int:
    config = parse_config(build_parser(), ReleaseConfig, argv)
    torch.set_num_threads(1)
    net = load_weights(config.checkpoint)
    weights = read_weights(config.checkpoint, kind="a QMDP-net weights file (train.py's best.pt)")
    train, val = GridDataset(config.train), GridDataset(config.val)
    pomdp = val.config
    results = {"val": compare(net, episodes_of(val), pomdp),
               "test": compare(net, held_out_episodes(pomdp, config.test_envs), pomdp)}
    for split in results:
        results[split].pop("outcomes")
        print(format_report(results[split], pomdp, title=f"{config.name}, {split}\n\n"))
    keys = ("split", "first", "envs", "trajectories")
    data = {"train": {k: train.manifest[k] for k in keys},
            "train_seeds": _seeds("train", train.manifest["envs"], train.manifest["first"]),
            "train_counts": train.manifest["counts"], "train_expert_successes": train.manifest.get("successes"),
            "val": {k: val.manifest[k] for k in keys},
            "val_seeds": _seeds("val", val.manifest["envs"], val.manifest["first"]),
            "test_seeds": _seeds("test", config.test_envs),
            "generate": "python -m examples.qmdpnet.generate DIR --split SPLIT --size N --envs E "
                        "--trajectories T --p-move P --p-obs Q (the values above and in pomdp)"}
    training = training_record(config, weights, data=data, epoch_fields=EPOCH_FIELDS,
                               selection="best closed-loop validation success (then fewer collisions, fewer steps) "
                                         "over the epochs")
    write_release(config, pretrained.FOLDER, pretrained.ModelCard, net, pomdp=pomdp.to_dict(), training=training,
                  results={**_jsonable(results), "paper_success": PAPER_TABLE.get(pomdp.size),
                           "paper_success_note": "the earlier docs' quote of the paper's Table 1 for this grid size, "
                                                 "not verified against the paper (nor which p_move, p_obs its row is)"},
                  regression=regression_outcomes(net, pomdp, config.regression_envs))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main, PROG))
