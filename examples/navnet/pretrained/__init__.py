"""Trained NavNet policies that ship with the project, loaded like torchvision's weights.

Each shipped policy is two files in this folder: ``<name>.pt``, a NavNet checkpoint holding
the network's config and weights only (no optimiser state, loadable with
``weights_only=True``), and ``<name>.json``, its model card (:class:`ModelCard`): the config,
the training data and recipe stages that made it, the wall clock of each stage, the
parameter count, the file's sha256, and the validation and test results measured with the
card's evaluation settings (K, action rule, test-time rules). :func:`load` checks the sha256
and builds the policy with those settings::

    python -m examples.navnet.evaluate --pretrained          # Table I from every shipped policy
    python -m examples.navnet.evaluate --pretrained A        # one of them

Example:
    >>> from examples.navnet import pretrained
    >>> names = pretrained.list()                  # what ships, e.g. ['grid', 'A']
    >>> all(pretrained.card(n).name == n for n in names)
    True
    >>> policy = pretrained.load(names[0]) if names else None   # a ready NavNetPolicy
"""

from __future__ import annotations

import builtins
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from examples.common.cards import ModelCard as BaseCard
from examples.common.cards import PretrainedError, Registry
from examples.common.devices import DeviceError, check_device
from examples.common.integrity import CheckpointError, sha256_file

from ..model.checkpoint import load_model as _load_checkpoint_model
from ..model.config import NavNetConfig
from ..model.navnet import NavNet
from ..model.policy import NavNetPolicy
from ..model.test_time import TestTimeSettings

__all__ = [
    "FOLDER",
    "ModelCard",
    "PretrainedError",
    "card",
    "list",
    "load",
    "load_model",
    "sha256_of",
    "table_names",
    "verify",
    "weights_path",
]

#: Where the shipped files live.
FOLDER = Path(__file__).resolve().parent
CARD_FORMAT = "navnet-model-card"


@dataclass(frozen=True, kw_only=True)
class ModelCard(BaseCard):
    """What a shipped policy is, how it was made and what it measured (``<name>.json``).

    Besides what every card holds (:class:`examples.common.cards.ModelCard`: ``config`` is the
    :class:`NavNetConfig`; ``training`` the data and the recipe's ``stages``, each with its
    command, wall clock and what it produced; ``results`` the closed-loop Table I metrics by
    split; ``regression`` per-episode outcomes on a few fixed validation environments):

    Attributes:
        task: the task it drives in (``"grid"``, ``"A"``, ``"B"``, ``"C"``).
        evaluation: the test-time settings its results were measured with
            (:class:`~examples.navnet.model.TestTimeSettings`).
    """

    FORMAT = CARD_FORMAT
    KIND = "NavNet model card"

    task: str
    evaluation: TestTimeSettings

    @classmethod
    def field_from_data(cls, name: str, value: Any, source: str) -> Any:
        if name != "evaluation":
            return value
        if isinstance(value, TestTimeSettings):
            return value
        if not isinstance(value, dict):
            raise PretrainedError(f"{source}: evaluation must be a dict of test-time settings, got {value!r}")
        try:
            return TestTimeSettings(**value)
        except (TypeError, ValueError) as err:
            raise PretrainedError(f"{source}: invalid evaluation settings: {err}") from err

    def check(self, source: str = "card") -> None:
        super().check(source)
        if self.task not in ("grid", "A", "B", "C"):
            raise PretrainedError(f"{source}: task must be one of grid, A, B, C, got {self.task!r}")
        if not isinstance(self.evaluation, TestTimeSettings):
            raise PretrainedError(f"{source}: evaluation must be TestTimeSettings, got {self.evaluation!r}")
        try:
            NavNetConfig.from_dict(dict(self.config))
        except (TypeError, ValueError) as err:
            raise PretrainedError(f"{source}: invalid network config: {err}") from None


def _folder(folder: str | Path | None) -> Path:
    return FOLDER if folder is None else Path(folder)


_REGISTRY = Registry(ModelCard, order=("grid", "A", "B", "C"))


def list(folder: str | Path | None = None) -> builtins.list[str]:
    """Names of the shipped policies, in curriculum order (grid, A, B, C, then the rest by name)."""
    return _REGISTRY.list(_folder(folder))


def table_names(folder: str | Path | None = None) -> builtins.list[str]:
    """The shipped policies of Table I: the one named after each of the tasks A, B and C."""
    return [n for n in list(folder) if n in ("A", "B", "C")]


def card(name: str, folder: str | Path | None = None) -> ModelCard:
    """The model card of ``name`` (PretrainedError naming the choices if there is none)."""
    return _REGISTRY.card(_folder(folder), name)


def weights_path(name: str, folder: str | Path | None = None) -> Path:
    """The weights file of ``name``, inside the card's folder."""
    return _REGISTRY.weights_path(_folder(folder), name)


#: Hex sha256 of a file, read in blocks.
sha256_of = sha256_file


def verify(name: str, folder: str | Path | None = None) -> ModelCard:
    """Check that ``name``'s file exists and has its card's sha256; returns the card."""
    return _REGISTRY.verify(_folder(folder), name)


def load_model(name: str, device: str | torch.device = "cpu", *,
               folder: str | Path | None = None) -> tuple[NavNet, ModelCard]:
    """The verified network of ``name``, its planner set up as the card's evaluation says: ``(model, card)``."""
    try:
        check_device(device)
    except DeviceError as err:
        raise PretrainedError(f"cannot load {name!r}: {err}") from None
    c = verify(name, folder)
    try:
        model, data = _load_checkpoint_model(weights_path(name, folder), device,
                                             config_changes=c.evaluation.network_changes() or None)
    except CheckpointError as err:
        raise PretrainedError(f"the weights of {name!r} do not load: {err}") from err
    if NavNetConfig.from_dict(dict(data["config"])) != NavNetConfig.from_dict(dict(c.config)):
        raise PretrainedError(f"the weights of {name!r} hold another network config than its card")
    if data["task"] != c.task:
        raise PretrainedError(f"the weights of {name!r} are for task {data['task']!r}, its card says {c.task!r}")
    return model, c


def load(name: str, device: str | torch.device = "cpu", *, record: bool = False,
         folder: str | Path | None = None) -> NavNetPolicy:
    """A ready closed-loop policy: the verified network of ``name`` with its card's evaluation settings.

    Args:
        name: one of :func:`list`.
        device: where to run the network.
        record: keep every belief for pictures (:attr:`NavNetPolicy.beliefs`).
        folder: where the files are (default: this package's folder).

    Raises:
        PretrainedError: no such policy, a missing or corrupted file, or a file that is not what
            its card describes.
    """
    model, c = load_model(name, device, folder=folder)
    return c.evaluation.policy(model, device, record=record)
