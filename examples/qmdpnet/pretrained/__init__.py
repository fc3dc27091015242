"""Trained QMDP-nets that ship with the project: ``<name>.pt`` (weights only) and ``<name>.json`` (the card).

The card records the POMDP the policy was trained on, the network's config, the data and the
training command with its wall clock, what was selected on validation data, the measured test
results beside the expert's on the same episodes, and per-episode outcomes on a few validation
environments that the test suite checks the weights reproduce. :func:`load` checks the file's
SHA-256 against the card before building the network::

    python -m examples.qmdpnet.evaluate --pretrained          # every shipped policy

Example:
    >>> from examples.qmdpnet import pretrained
    >>> names = pretrained.list()
    >>> all(pretrained.card(n).name == n for n in names)
    True
"""

from __future__ import annotations

import builtins
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Union

import torch

from examples.common.cards import card_names, read_card, verify_weights
from examples.qmdpnet.model import QMDPNet, QMDPNetConfig

__all__ = ["FOLDER", "CARD_FORMAT", "ModelCard", "PretrainedError", "list", "card", "verify", "load"]

FOLDER = Path(__file__).resolve().parent
CARD_FORMAT = "qmdpnet-model-card"
CARD_VERSION = 1


class PretrainedError(ValueError):
    """A shipped policy that is missing, corrupted, or not what its card says."""


@dataclass(frozen=True)
class ModelCard:
    """``<name>.json``: what a shipped QMDP-net is and what it measured.

    Attributes:
        name: ``load(name)``.
        file: the weights' file name, beside the card.
        sha256: hex digest of that file.
        pomdp: the :class:`~examples.qmdpnet.pomdp.GridConfig` it was trained and evaluated on.
        config: its :class:`~examples.qmdpnet.model.QMDPNetConfig`.
        parameters: number of trained parameters.
        training: data, command, wall clock, selection.
        results: measured results by split ("val", "test"), the expert's on the same episodes beside them.
        regression: {"seeds": [...], "success": [...]}: per-episode outcomes on validation seeds.
        description: one line.
    """

    name: str
    file: str
    sha256: str
    pomdp: dict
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
        known = {f.name for f in fields(cls)}
        missing = [k for k in ("name", "file", "sha256", "pomdp", "config", "parameters") if k not in data]
        if missing:
            raise PretrainedError(f"{source} lacks {', '.join(map(repr, missing))}")
        return cls(**{k: v for k, v in data.items() if k in known})

    def to_dict(self) -> dict[str, Any]:
        return {"format": CARD_FORMAT, "version": CARD_VERSION, **asdict(self)}


def _folder(folder) -> Path:
    return FOLDER if folder is None else Path(folder)


def list(folder: Union[str, Path, None] = None) -> builtins.list[str]:  # noqa: A001 (torchvision's name)
    """Names of the shipped policies, sorted."""
    return card_names(_folder(folder))


def card(name: str, folder: Union[str, Path, None] = None) -> ModelCard:
    """The card of ``name`` (PretrainedError naming what ships if there is none)."""
    return read_card(_folder(folder), name, lambda data, source: ModelCard.from_dict(data, source=source),
                     PretrainedError)


def verify(name: str, folder: Union[str, Path, None] = None) -> ModelCard:
    """Check that the weights of ``name`` exist and have the card's SHA-256; returns the card."""
    c = card(name, folder)
    verify_weights(_folder(folder) / c.file, c.sha256, name, PretrainedError)
    return c


def load(name: str, folder: Union[str, Path, None] = None) -> QMDPNet:
    """The shipped network ``name``, verified, in eval mode."""
    c = verify(name, folder)
    data = torch.load(_folder(folder) / c.file, map_location="cpu", weights_only=True)
    if data["config"] != c.config:
        raise PretrainedError(f"the weights of {name!r} hold the config {data['config']}, its card {c.config}")
    net = QMDPNet(QMDPNetConfig(**data["config"]))
    net.load_state_dict(data["state_dict"])
    return net.eval()
