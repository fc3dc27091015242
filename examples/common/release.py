"""The release skeleton of the examples: a trained network into the shipped folder, as weights and a card.

A release writes ``FOLDER/<name>.pt``, a weights-only file (the network's config and its
tensors, no optimiser state, loadable with ``weights_only=True``), and ``FOLDER/<name>.json``,
its model card (:mod:`examples.common.cards`): what the network is, the data and the command
it was trained with, the epoch chosen on validation and the log of every epoch, what it
measured, and the outcomes on a few validation episodes that the tests check the file
reproduces. An example's ``release`` module is a binding: its config adds how many test and
regression episodes to measure (:class:`ReleaseConfig`), and its ``main`` measures them and
calls :func:`write_release` with :func:`training_record`.

A release that ships its own weights format and measures the shipped file itself (NavNet's:
its checkpoint with the task and the history, evaluated from the folder) takes the same steps
one at a time: its config adds its own options to :class:`ReleaseTarget` (the options every
release has) and calls :func:`check_release`, then :func:`release_folder`, its own weights
file, then :func:`write_release_card`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from examples.common.cards import ModelCard, is_card_name, write_card
from examples.common.config_cli import check_fields, option
from examples.common.integrity import sha256_file
from examples.common.runs import read_log, write_weights_file

__all__ = ["ReleaseConfig", "ReleaseTarget", "check_release", "release_folder", "training_record", "write_release",
           "write_release_card"]


def check_release(config: Any, *, required: Sequence[str] = (), paths: Sequence[str] = (),
                  texts: Sequence[str] = ("description",)) -> None:
    """The checks of every release config, for its ``__post_init__``: ``required`` set, ``paths`` as paths,
    ``name`` a card's name (when set) and ``texts`` text, each message naming the option."""
    check_fields(config, required=required, paths=paths)
    if config.name is not None and not is_card_name(config.name):
        raise ValueError(f"--name must be letters, digits, '_' and '-' (the card's file name), got {config.name!r}")
    for name in texts:
        if not isinstance(getattr(config, name), str):
            raise ValueError(f"--{name}: expected text, got {getattr(config, name)!r}")


@dataclass(frozen=True)
class ReleaseTarget:
    """What every release names: the shipped name, the folder it writes to, a line on what it ships.

    A binding may declare a field again to say more in its help or to change its default;
    :func:`check_release` checks them.
    """

    name: str | None = option(None, "the shipped name", required=True)
    folder: Path | None = option(None, "where to write (default: the shipped folder)", type=Path)
    description: str = option("", "one line on what this network is, recorded on the card")


@dataclass(frozen=True)
class ReleaseConfig(ReleaseTarget):
    """What VIN's and QMDP-net's releases take; an example's config adds its counts of test and regression episodes."""

    checkpoint: Path | None = option(None, "train.py's best.pt", positional=True, type=Path)
    train: Path | None = option(None, "the training dataset (its manifest is summarised on the card)",
                                required=True, type=Path)
    val: Path | None = option(None, "the validation dataset the checkpoint was selected on", required=True,
                              type=Path)
    run: Path | None = option(None, "the run directory (its log.jsonl is summarised on the card)", type=Path)
    command: str = option("", "the training command, recorded on the card")

    def __post_init__(self) -> None:
        check_release(self, required=("checkpoint", "name", "train", "val"),
                      paths=("checkpoint", "train", "val", "run", "folder"), texts=("command", "description"))


def training_record(config: ReleaseConfig, weights: Mapping[str, Any], *, data: Mapping[str, Any], selection: str,
                    epoch_fields: Sequence[str]) -> dict:
    """The card's ``training``: the data, the command and settings, the selected epoch, the run's log.

    ``weights`` is the checkpoint as read (its ``epoch`` and ``settings``, which train.py's
    ``best.pt`` records); the log is ``RUN/log.jsonl``, each epoch cut to ``epoch_fields``.
    """
    history = read_log(config.run)
    return {"data": dict(data), "command": config.command, "settings": weights.get("settings"),
            "selected_epoch": weights.get("epoch"), "selection": selection,
            "wall_clock_seconds": history[-1]["elapsed"] if history else None,
            "epochs": [{k: row[k] for k in epoch_fields if k in row} for row in history]}


def release_folder(config: Any, default_folder: Path) -> Path:
    """Where ``config`` releases to (its ``folder``, else ``default_folder``), created if missing."""
    folder = Path(config.folder or default_folder)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def write_release_card(config: Any, folder: Path, card_type: type[ModelCard], weights: Path, *,
                       network_config: Mapping[str, Any], parameters: int, training: dict, results: dict,
                       regression: dict, **fields: Any) -> ModelCard:
    """Write the card of the weights file ``weights`` (already in ``folder``): ``FOLDER/<name>.json``; the card.

    The card names the file and its checksum as it is on disk, and ``config.name`` and
    ``config.description``; ``fields`` are the card type's own.
    """
    weights = Path(weights)
    card = card_type(name=config.name, file=weights.name, sha256=sha256_file(weights), config=dict(network_config),
                     parameters=parameters, training=training, results=results, regression=regression,
                     description=config.description, **fields)
    write_card(Path(folder) / f"{config.name}.json", card.to_dict())
    return card


def write_release(config: ReleaseConfig, default_folder: Path, card_type: type[ModelCard], network: torch.nn.Module,
                  *, training: dict, results: dict, regression: dict, **fields: Any) -> ModelCard:
    """Write ``network`` (a module with a ``config.to_dict()``) and its card; the card.

    ``fields`` are the card type's own (VIN's ``gridworld``, QMDP-net's ``pomdp``). Each file is
    written atomically, the weights first: the card names the checksum of what is on disk.
    """
    folder = release_folder(config, default_folder)
    network_config = network.config.to_dict()
    weights = write_weights_file(folder / f"{config.name}.pt", network_config, network.state_dict())
    card = write_release_card(config, folder, card_type, weights, network_config=network_config,
                              parameters=sum(p.numel() for p in network.parameters()), training=training,
                              results=results, regression=regression, **fields)
    print(f"wrote {weights} and {folder / (config.name + '.json')}")
    return card
