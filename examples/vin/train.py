"""Train VIN on shortest-path demonstrations (the paper's recipe: RMSProp, stepped learning rates).

Each epoch visits every training map once, in batches of ``--maps-per-batch`` maps with all their
demonstrations' states (value iteration runs once per map; 3 maps are about the 12 x 10 states of
the reference's updates); the loss is the cross-entropy of
the expert's move. The learning rate steps through ``--lrs`` (the reference's 0.01, 0.005,
0.002, 0.001), ``--epochs-per-stage`` epochs each (the paper: 30). After every epoch the greedy policy is rolled
out on the validation maps; the checkpoint with the best validation success (then accuracy)
is ``best.pt``. Only validation maps are used for any choice.

Several training directories of one map size (e.g. two map distributions) are one training
set: an epoch visits every map of every directory once, in one shuffle. Several ``--val``
directories are measured as one (the success that selects is pooled over all their episodes)
and each directory's success is logged as well (``val_success_by_data``). ``--init-weights``
starts from a trained network's weights (``best.pt``, ``last.pt`` or a shipped file), with any
``--k``: VIN's weights do not depend on K. The optimiser starts afresh.

``OUT/last.pt`` holds everything to resume (weights, optimiser, epoch, history); rerunning the
same command continues after the last finished epoch, with the same shuffles (seeded by the
epoch), so an interrupted run ends where an uninterrupted one does. ``OUT/log.jsonl`` has one
line per epoch (:mod:`examples.common.epochs`, as QMDP-net's). The options are the fields of
:class:`TrainConfig` (``--config FILE`` reads them from JSON or TOML).

Example::

    python -m examples.vin.train data/vin/8/train --val data/vin/8/val --out runs/vin/8 --k 10
    python -m examples.vin.train data/vin/28/train data/vin/28-reference-test/train \
        --val data/vin/28/val data/vin/28-reference-test/val --out runs/vin/28-mixed \
        --init-weights examples/vin/pretrained/28.pt --k 36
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

from examples.common.checkpoints import read_plain
from examples.common.cli import (
    MAX_EPOCHS,
    int_in,
    planning_steps_count,
    positive_float,
    run_cli,
    seed_value,
    threads_count,
)
from examples.common.config_cli import all_paths, check_fields, config_to_dict, option, parse_config
from examples.common.config_cli import build_parser as parser_of
from examples.common.epochs import epoch_row, finish_epoch, out_of_time, resume
from examples.common.integrity import CheckpointError, DataError, sha256_file
from examples.common.splits import SPLIT_SIZE
from examples.vin.data import GridworldDataset
from examples.vin.gridworld import PAPER_K
from examples.vin.metrics import measure, summary_line
from examples.vin.model import INITS, VIN, VINConfig

__all__ = ["RESUMABLE", "TrainConfig", "build_network", "build_parser", "initial_weights", "lr_at", "main", "train"]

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
#: Settings that checkpoints written before them lack, with the value that trained as those did.
_ADDED_SETTINGS = {"init_weights": None}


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

    # One directory stays a Path (not a one-item tuple): the settings a run records read as before.
    train: Path | tuple[Path, ...] | None = option(
        None, "training dataset directory (examples.vin.generate --split train), or several of one map size "
              "trained as one set", positional=True, type=Path, nargs="*")
    val: Path | tuple[Path, ...] | None = option(
        None, "validation dataset directory (--split val), or several of one map size: success is pooled over "
              "their episodes, and logged for each", required=True, type=Path, nargs="+")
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
    init_weights: Path | None = option(None, "start from the weights of this file (train.py's best.pt or last.pt, "
                                             "a shipped examples/vin/pretrained/*.pt) with any --k; --l-h and --l-q "
                                             "must be its own; the optimiser starts afresh", type=Path,
                                       metavar="FILE")
    val_maps: int | None = option(None, "validation maps used of each --val directory (default all)",
                                  type=int_in(1, SPLIT_SIZE))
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
        check_fields(self, required=("train", "val", "out"), paths=("out", "init_weights"),
                     path_lists=("train", "val"),
                     numbers=(("k", planning_steps_count), ("l_h", channels), ("l_q", channels),
                              ("epochs_per_stage", int_in(1, MAX_EPOCHS)),
                              ("maps_per_batch", int_in(1, MAX_MAPS_PER_BATCH)), ("val_maps", int_in(1, SPLIT_SIZE)),
                              ("seed", seed_value), ("max_minutes", positive_float), ("threads", threads_count)),
                     choices=(("init", INITS),), switches=("quiet",))
        if self.epochs > MAX_EPOCHS:
            raise ValueError(f"--epochs-per-stage {self.epochs_per_stage} x {len(self.lrs)} stages of --lrs is "
                             f"{self.epochs} epochs; at most {MAX_EPOCHS}")
        for label, dirs in (("train", self.train_dirs), ("--val", self.val_dirs)):
            twice = sorted({str(d) for d in dirs if dirs.count(d) > 1})
            if twice:  # an epoch visits each map once, and each --val directory has its own figure
                raise ValueError(f"{label}: each directory once, got {', '.join(twice)} more than once")

    @property
    def epochs(self) -> int:
        return self.epochs_per_stage * len(self.lrs)

    @property
    def train_dirs(self) -> tuple[Path, ...]:
        """The training directories, one or several."""
        return all_paths(self.train)

    @property
    def val_dirs(self) -> tuple[Path, ...]:
        """The validation directories, one or several."""
        return all_paths(self.val)


def lr_at(epoch: int, lrs, epochs_per_stage: int) -> float:
    """The learning rate of (0-based) ``epoch``: stage ``epoch // epochs_per_stage`` of ``lrs``."""
    return lrs[min(epoch // epochs_per_stage, len(lrs) - 1)]


def _settings(config: TrainConfig, network: VINConfig, init_sha256: str | None = None) -> dict:
    """What a resumed run must share with its checkpoint, keyed by the name of its flag: the network's
    config and every field but the :data:`RESUMABLE` ones; ``--init-weights`` with the file's SHA-256,
    so that a resumed run started from the same weights, not only from the same path."""
    skip = RESUMABLE + _NETWORK_FIELDS
    settings = {**network.to_dict(), **{k: v for k, v in config_to_dict(config).items() if k not in skip}}
    if config.init_weights is not None:
        settings["init_weights"] = {"file": str(config.init_weights), "sha256": init_sha256}
    return settings


def _validation_sets(config: TrainConfig) -> list[GridworldDataset]:
    """The ``--val`` directories, each cut to ``--val-maps``; refused unless they hold validation maps."""
    sets = [GridworldDataset(d, limit=config.val_maps) for d in config.val_dirs]
    for d in sets:
        if d.manifest["split"] != "val":
            raise DataError(f"--val {d.root} holds {d.manifest['split']!r} maps: choices are made on validation "
                            "data only (examples.vin.generate --split val)")
    return sets


def initial_weights(path: Path, network: VINConfig) -> dict:
    """The state dict of ``path`` for a ``network`` to start from: train.py's ``best.pt`` or ``last.pt``,
    or a shipped weights file.

    VIN's weights do not depend on K, so the file's K need not be ``network``'s; its channels must.

    Raises:
        CheckpointError: the file is none of those, or its channels are not ``network``'s.
    """
    data = read_plain(path)
    if isinstance(data, dict) and data.get("format") == CHECKPOINT_FORMAT:  # last.pt: the settings hold the sizes
        sizes, weights = data.get("settings"), data.get("model")
    else:  # best.pt or a shipped file
        sizes, weights = (data.get("config"), data.get("state_dict")) if isinstance(data, dict) else (None, None)
    if not (isinstance(sizes, dict) and {"l_h", "l_q"} <= sizes.keys() and isinstance(weights, dict)):
        raise CheckpointError(f"--init-weights {path} is not a VIN's weights (train.py's best.pt or last.pt, or a "
                              "shipped .pt)")
    found, wanted = (sizes.get("l_h"), sizes.get("l_q")), (network.l_h, network.l_q)
    if found != wanted:
        raise CheckpointError(f"--init-weights {path} holds a VIN of --l-h {found[0]} --l-q {found[1]}; this run "
                              f"has --l-h {wanted[0]} --l-q {wanted[1]} (give the file's; --k may differ)")
    return weights


def build_network(config: TrainConfig, network: VINConfig, weights: dict | None = None) -> VIN:
    """The network a run starts from: initialised from ``--seed``, then given ``weights`` if any
    (:func:`initial_weights`)."""
    torch.manual_seed(config.seed)
    net = VIN(network, init=config.init)
    if weights is not None:
        try:
            net.load_state_dict(weights)
        except RuntimeError as err:
            raise CheckpointError(f"--init-weights {config.init_weights} does not fit a VIN of {network}: "
                                  f"{str(err).splitlines()[0]}") from None
    return net


def _success_by_data(m: dict, names: list[str], sets: list[GridworldDataset]) -> dict:
    """Success on each validation set, from the episodes of :func:`measure` on all of them (ordered by map,
    so by set)."""
    bounds = np.cumsum([0] + [len(d.steps) for d in sets])
    success = np.asarray(m["episode_success"], dtype=float)
    return {name: float(success[lo:hi].mean()) for name, lo, hi in zip(names, bounds[:-1], bounds[1:])}


def train(config: TrainConfig) -> dict:
    """Run (or resume) training; returns the last log entry."""
    torch.set_num_threads(config.threads)
    out = config.out
    data = GridworldDataset.concatenate([GridworldDataset(d) for d in config.train_dirs],
                                        what="the train directories")
    val_sets = _validation_sets(config)
    val = GridworldDataset.concatenate(val_sets, what="the --val directories")
    if val.config.size != data.config.size:
        raise DataError(f"--val holds {val.config.size}x{val.config.size} maps, the training data "
                        f"{data.config.size}x{data.config.size}")
    k = config.k if config.k is not None else PAPER_K.get(data.config.size, 2 * data.config.size)
    network = VINConfig(k=k, l_h=config.l_h, l_q=config.l_q)
    init = None if config.init_weights is None else initial_weights(config.init_weights, network)
    # after the data and --init-weights are read: a bad one leaves nothing behind
    out.mkdir(parents=True, exist_ok=True)
    settings = _settings(config, network, None if init is None else sha256_file(config.init_weights))
    net = build_network(config, network, init)
    optimizer = torch.optim.RMSprop(net.parameters(), lr=config.lrs[0], alpha=0.9, eps=1e-6)
    state = resume(out, network=net, optimizer=optimizer, settings=settings, checkpoint_format=CHECKPOINT_FORMAT,
                   kind="a VIN training checkpoint", resumable=RESUMABLE, added=_ADDED_SETTINGS)
    val_names = [str(d) for d in config.val_dirs]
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
        if len(val_sets) > 1:
            summary["success_by_data"] = _success_by_data(m, val_names, val_sets)
        state["seconds"] = seconds_before + time.time() - start
        row = epoch_row(epoch + 1, lr, {"loss": total / n, "accuracy": correct / n}, summary,
                        train_seconds=t1 - t0, val_seconds=time.time() - t1, elapsed=state["seconds"])
        finish_epoch(out, state, row, key=(m["success"], m["accuracy"]), val=summary, network=net,
                     network_config=network.to_dict(), optimizer=optimizer, settings=settings,
                     checkpoint_format=CHECKPOINT_FORMAT)
        if not config.quiet:
            by_data = "".join(f"; {name} {100 * v:.2f} %" for name, v in summary.get("success_by_data", {}).items())
            print(f"epoch {epoch + 1} (lr {lr:g}): loss {total / n:.4f}; val {summary_line(m)}{by_data} "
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
