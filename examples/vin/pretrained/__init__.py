"""Trained VINs that ship with the project: ``<name>.pt`` (weights only) and ``<name>.json`` (the card).

One per map size (``"8"``, ``"16"``, ``"28"``). The card records the grid world the network was
trained on, its config, the data and the training command with its wall clock, the epoch chosen
on validation maps, the measured validation and test results beside the paper's, and the
rollouts of a few validation maps that the test suite checks the weights reproduce.
:func:`load` checks the file's SHA-256 against the card before building the network::

    python -m examples.vin.evaluate --pretrained          # every shipped size

Example:
    >>> from examples.vin import pretrained
    >>> all(pretrained.card(n).name == n for n in pretrained.list())
    True
"""

from __future__ import annotations

import builtins
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Union

import torch

from examples.common.cards import card_names, read_card, verify_weights
from examples.vin.gridworld import GridworldConfig
from examples.vin.model import VIN, VINConfig

__all__ = ["FOLDER", "CARD_FORMAT", "ModelCard", "PretrainedError", "list", "card", "verify", "load"]

FOLDER = Path(__file__).resolve().parent
CARD_FORMAT = "vin-model-card"
CARD_VERSION = 1
ORDER = ("8", "16", "28")


class PretrainedError(ValueError):
    """A shipped network that is missing, corrupted, or not what its card says."""


@dataclass(frozen=True)
class ModelCard:
    """``<name>.json``: what a shipped VIN is and what it measured.

    Attributes:
        name: ``load(name)``: the map size as a string.
        file: the weights' file name, beside the card.
        sha256: hex digest of that file.
        gridworld: the :class:`~examples.vin.gridworld.GridworldConfig` of its maps.
        config: its :class:`~examples.vin.model.VINConfig`.
        parameters: number of trained parameters.
        training: data, command, wall clock, the epoch chosen on validation.
        results: measured results by split ("val", "test"), the paper's beside them.
        regression: {"seeds": [...], "episode_success": [...], "paths": [...]}: rollouts on validation maps.
        description: one line.
    """

    name: str
    file: str
    sha256: str
    gridworld: dict
    config: dict
    parameters: int
    training: dict = field(default_factory=dict)
    results: dict = field(default_factory=dict)
    regression: dict = field(default_factory=dict)
    description: str = ""

    @classmethod
    def from_dict(cls, data: dict, *, source: str = "card") -> "ModelCard":
        if not isinstance(data, dict) or data.get("format") != CARD_FORMAT or data.get("version") != CARD_VERSION:
            raise PretrainedError(f"{source} is not a {CARD_FORMAT} of version {CARD_VERSION}")
        missing = [k for k in ("name", "file", "sha256", "gridworld", "config", "parameters") if k not in data]
        if missing:
            raise PretrainedError(f"{source} lacks {', '.join(map(repr, missing))}")
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})

    def to_dict(self) -> dict[str, Any]:
        return {"format": CARD_FORMAT, "version": CARD_VERSION, **asdict(self)}

    @property
    def gridworld_config(self) -> GridworldConfig:
        return GridworldConfig(**self.gridworld)


def _folder(folder) -> Path:
    return FOLDER if folder is None else Path(folder)


def list(folder: Union[str, Path, None] = None) -> builtins.list[str]:  # noqa: A001 (torchvision's name)
    """Names of the shipped networks: 8, 16, 28 first."""
    return card_names(_folder(folder), ORDER)


def card(name: str, folder: Union[str, Path, None] = None) -> ModelCard:
    """The card of ``name`` (PretrainedError naming what ships if there is none)."""
    return read_card(_folder(folder), str(name), lambda data, source: ModelCard.from_dict(data, source=source),
                     PretrainedError)


def verify(name: str, folder: Union[str, Path, None] = None) -> ModelCard:
    """Check that the weights of ``name`` exist and have the card's SHA-256; returns the card."""
    c = card(name, folder)
    verify_weights(_folder(folder) / c.file, c.sha256, str(name), PretrainedError)
    return c


def load(name: str, folder: Union[str, Path, None] = None) -> VIN:
    """The shipped network ``name``, verified, in eval mode."""
    c = verify(name, folder)
    data = torch.load(_folder(folder) / c.file, map_location="cpu", weights_only=True)
    if data.get("config") != c.config:
        raise PretrainedError(f"the weights of {name!r} hold the config {data.get('config')}, its card {c.config}")
    net = VIN(VINConfig(**data["config"]))
    net.load_state_dict(data["state_dict"])
    return net.eval()
