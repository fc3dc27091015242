"""Train VIN on shortest-path demonstrations (the paper's recipe: RMSProp, stepped learning rates).

Each epoch visits every training map once, in batches of ``--maps-per-batch`` maps with all their
demonstrations' states (value iteration runs once per map; 3 maps are about the 12 x 10 states of
the reference's updates); the loss is the cross-entropy of
the expert's move. The learning rate steps through ``--lrs`` (the reference's 0.01, 0.005,
0.002, 0.001), ``--epochs-per-stage`` epochs each (the paper: 30). After every epoch the greedy policy is rolled
out on the validation maps; the checkpoint with the best validation success (then accuracy)
is ``best.pt``. Only validation maps are used for any choice.

``OUT/last.pt`` holds everything to resume (weights, optimiser, epoch, history); rerunning the
same command continues after the last finished epoch, with the same shuffles (seeded by the
epoch), so an interrupted run ends where an uninterrupted one does. ``OUT/log.jsonl`` has one
line per epoch (:mod:`examples.common.epochs`, as QMDP-net's). The options are the fields of
:class:`TrainConfig` (``--config FILE`` reads them from JSON or TOML).

Example::

    python -m examples.vin.train data/vin/8/train --val data/vin/8/val --out runs/vin/8 --k 10
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from examples.common.cli import (
    MAX_EPOCHS,
    int_in,
    planning_steps_count,
    positive_float,
    run_cli,
    seed_value,
    threads_count,
)
from examples.common.config_cli import build_parser as parser_of
from examples.common.config_cli import check_fields, config_to_dict, option, parse_config
from examples.common.epochs import epoch_row, finish_epoch, out_of_time, resume
from examples.common.integrity import DataError
from examples.common.splits import SPLIT_SIZE
from examples.vin.data import GridworldDataset
from examples.vin.gridworld import PAPER_K
from examples.vin.metrics import measure, summary_line
from examples.vin.model import INITS, VIN, VINConfig

__all__ = ["TrainConfig", "train", "lr_at", "build_parser", "main", "RESUMABLE"]

PROG = "python -m examples.vin.train"
CHECKPOINT_FORMAT = "vin-training-checkpoint"
#: Channels of a convolution: the paper's VIN has 150 and 10.
channels = int_in(1, 4096)
#: Maps per update: each brings its l_h x size x size activations through K steps.
MAX_MAPS_PER_BATCH = 1000
#: Learning-rate stages (``--lrs``): the reference has 4.
MAX_STAGES = 100
#: What a resumed run may change: where it writes, how long this process runs, its threads and output.
RESUMABLE = ("out", "max_minutes", "threads", "quiet")
#: Fields a resumed run compares as the network's config (``k`` resolved from the map size).
_NETWORK_FIELDS = ("k", "l_h", "l_q")
#: What the log and the best record keep of a validation summary.
_VAL_FIELDS = ("accuracy", "loss", "success", "reached", "collision_rate", "traj_diff", "episodes")


def _lrs(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated learning rates, got {text!r}") from None
    if not values or any(not (v > 0 and math.isfinite(v)) for v in values):
        raise argparse.ArgumentTypeError(f"expected positive finite learning rates, got {text!r}")
    if len(values) > MAX_STAGES:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_STAGES} learning rates, got {len(values)}")
    return values


@dataclass(frozen=True)
class TrainConfig:
    """Train VIN on shortest-path demonstrations."""

    train: Path | None = option(None, "training dataset directory (examples.vin.generate --split train)",
                                positional=True, type=Path)
    val: Path | None = option(None, "validation dataset directory (--split val)", required=True, type=Path)
    out: Path | None = option(None, "run directory (resumed if it holds last.pt)", required=True, type=Path)
    k: int | None = option(None, "value-iteration steps (default: the paper's 10/20/36)",
                           type=planning_steps_count)
    l_h: int = option(150, "channels of the first convolution", type=channels)
    l_q: int = option(10, "channels of the Q layer", type=channels)
    lrs: tuple[float, ...] = option((0.01, 0.005, 0.002, 0.001),
                                    "RMSProp learning rate of each stage, comma-separated", type=_lrs)
    epochs_per_stage: int = option(30, "epochs at each learning rate", type=int_in(1, MAX_EPOCHS))
    maps_per_batch: int = option(3, "maps per update, with all their states (3: about the reference's 120 states "
                                    "per update)", type=int_in(1, MAX_MAPS_PER_BATCH))
    init: str = option("reference", "initialisation: the reference's N(0, 0.01^2) or torch's layer defaults",
                       choices=INITS)
    val_maps: int | None = option(None, "validation maps used (default all)", type=int_in(1, SPLIT_SIZE))
    seed: int = option(0, "initialisation and shuffling seed", type=seed_value)
    max_minutes: float | None = option(None, "stop after the epoch that passes this wall clock (rerun to resume)",
                                       type=positive_float)
    threads: int = option(1, "torch threads", type=threads_count)
    quiet: bool = option(False, "no progress bars or epoch lines")

    def __post_init__(self) -> None:
        lrs = _lrs(self.lrs) if isinstance(self.lrs, str) else self.lrs
        if not isinstance(lrs, (list, tuple)):
            raise ValueError(f"--lrs: expected learning rates, got {lrs!r}")
        try:
            lrs = tuple(_lrs(",".join(str(float(v)) for v in lrs)))
        except (TypeError, ValueError, argparse.ArgumentTypeError) as err:
            raise ValueError(f"--lrs: {err}") from None
        object.__setattr__(self, "lrs", lrs)
        check_fields(self, required=("train", "val", "out"), paths=("train", "val", "out"),
                     numbers=(("k", planning_steps_count), ("l_h", channels), ("l_q", channels),
                              ("epochs_per_stage", int_in(1, MAX_EPOCHS)),
                              ("maps_per_batch", int_in(1, MAX_MAPS_PER_BATCH)), ("val_maps", int_in(1, SPLIT_SIZE)),
                              ("seed", seed_value), ("max_minutes", positive_float), ("threads", threads_count)),
                     choices=(("init", INITS),), switches=("quiet",))
        if self.epochs > MAX_EPOCHS:
            raise ValueError(f"--epochs-per-stage {self.epochs_per_stage} x {len(self.lrs)} stages of --lrs is "
                             f"{self.epochs} epochs; at most {MAX_EPOCHS}")

    @property
    def epochs(self) -> int:
        return self.epochs_per_stage * len(self.lrs)


def lr_at(epoch: int, lrs, epochs_per_stage: int) -> float:
    """The learning rate of (0-based) ``epoch``: stage ``epoch // epochs_per_stage`` of ``lrs``."""
    return lrs[min(epoch // epochs_per_stage, len(lrs) - 1)]


def _settings(config: TrainConfig, network: VINConfig) -> dict:
    """What a resumed run must share with its checkpoint, keyed by the name of its flag: the network's
    config and every field but the :data:`RESUMABLE` ones."""
    skip = RESUMABLE + _NETWORK_FIELDS
    return {**network.to_dict(), **{k: v for k, v in config_to_dict(config).items() if k not in skip}}


def train(config: TrainConfig) -> dict:
    """Run (or resume) training; returns the last log entry."""
    torch.set_num_threads(config.threads)
    out = config.out
    data = GridworldDataset(config.train)
    val = GridworldDataset(config.val, limit=config.val_maps)
    if val.manifest["split"] != "val":
        raise DataError(f"--val holds {val.manifest['split']!r} maps: choices are made on validation data only "
                        "(examples.vin.generate --split val)")
    if val.config.size != data.config.size:
        raise DataError(f"--val holds {val.config.size}x{val.config.size} maps, the training data "
                        f"{data.config.size}x{data.config.size}")
    out.mkdir(parents=True, exist_ok=True)  # after the data are read: a bad --train or --val leaves nothing behind
    k = config.k if config.k is not None else PAPER_K.get(data.config.size, 2 * data.config.size)
    network = VINConfig(k=k, l_h=config.l_h, l_q=config.l_q)
    settings = _settings(config, network)
    torch.manual_seed(config.seed)
    net = VIN(network, init=config.init)
    optimizer = torch.optim.RMSprop(net.parameters(), lr=config.lrs[0], alpha=0.9, eps=1e-6)
    state = resume(out, network=net, optimizer=optimizer, settings=settings, checkpoint_format=CHECKPOINT_FORMAT,
                   kind="a VIN training checkpoint", resumable=RESUMABLE)
    start = time.time()
    seconds_before = state["seconds"]
    while state["epoch"] < config.epochs:
        epoch = state["epoch"]
        lr = lr_at(epoch, config.lrs, config.epochs_per_stage)
        for group in optimizer.param_groups:
            group["lr"] = lr
        net.train()
        t0 = time.time()
        total, correct, n = 0.0, 0, 0
        rng = np.random.default_rng([config.seed, epoch])
        batches = data.batches(config.maps_per_batch, rng=rng)
        steps = -(-len(data) // config.maps_per_batch)
        bar = tqdm(batches, total=steps, desc=f"epoch {epoch + 1}/{config.epochs}", disable=config.quiet,
                   leave=False)
        for batch in bar:
            logits = net(batch["grids"], batch["goals"], batch["sample_env"], batch["positions"])
            loss = F.cross_entropy(logits, batch["actions"])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += loss.item() * len(batch["actions"])
            correct += int((logits.argmax(1) == batch["actions"]).sum())
            n += len(batch["actions"])
            bar.set_postfix(loss=f"{total / n:.4f}", acc=f"{correct / n:.3f}")
        t1 = time.time()
        m = measure(net, val)
        summary = {name: m[name] for name in _VAL_FIELDS}
        state["seconds"] = seconds_before + time.time() - start
        row = epoch_row(epoch + 1, lr, {"loss": total / n, "accuracy": correct / n}, summary,
                        train_seconds=t1 - t0, val_seconds=time.time() - t1, elapsed=state["seconds"])
        finish_epoch(out, state, row, key=(m["success"], m["accuracy"]), val=summary, network=net,
                     network_config=network.to_dict(), optimizer=optimizer, settings=settings,
                     checkpoint_format=CHECKPOINT_FORMAT)
        if not config.quiet:
            print(f"epoch {epoch + 1} (lr {lr:g}): loss {total / n:.4f}; val {summary_line(m)} "
                  f"[{row['train_seconds']:.0f} + {row['val_seconds']:.0f} s]", flush=True)
        if out_of_time(config.max_minutes, start, epoch + 1):
            break
    return state["history"][-1] if state["history"] else {}


def build_parser() -> argparse.ArgumentParser:
    return parser_of(TrainConfig, prog=PROG, description=__doc__.split("\n")[0])


def main(argv=None) -> int:
    config = parse_config(build_parser(), TrainConfig, argv)
    last = train(config)
    if last:
        print(f"{config.out}: {last['epoch']} epochs, val success {100 * last['val_success']:.2f} %, "
              f"{last['elapsed'] / 60:.1f} min")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main, PROG))
