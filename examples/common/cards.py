"""Shipped weights and their model cards: ``<name>.pt`` beside ``<name>.json`` in one folder.

In the manner of torchvision's ``Weights`` and Hugging Face's model cards, every shipped
network is a weights file and a card that says what it is, how it was made and what it
measured. :class:`ModelCard` holds what every card has and checks it once; an example's card
type adds its own fields. :class:`Registry` lists, reads, verifies and loads the cards of one
folder; each example's ``pretrained`` package binds one to its folder as
``list / card / verify / load``.

A card can only name a file in its own folder (no ``..``, no absolute path, no link that
leaves the folder), its fields are checked before they are used, its SHA-256 is compared
before the file is read, and the file is read with ``weights_only=True``: a card or weights
file from elsewhere can make a load fail, never run code.

Example:
    >>> import tempfile
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True, kw_only=True)
    ... class DemoCard(ModelCard):
    ...     FORMAT = "demo-model-card"
    >>> folder = Path(tempfile.mkdtemp())
    >>> torch.save({"config": {}, "state_dict": {}}, folder / "A.pt")
    >>> card = DemoCard(name="A", file="A.pt", sha256=sha256_file(folder / "A.pt"), config={}, parameters=0)
    >>> write_card(folder / "A.json", card.to_dict())
    >>> registry = Registry(DemoCard)
    >>> registry.list(folder)
    ['A']
    >>> registry.load_weights(folder, "A")[0]
    {'config': {}, 'state_dict': {}}
"""

from __future__ import annotations

import json
import re
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path, PurePath
from typing import Any, ClassVar, Optional, Sequence, Union

import torch

from examples.common.checkpoints import read_plain
from examples.common.devices import DeviceError, check_device
from examples.common.integrity import CheckpointError, atomic_write, sha256_file

__all__ = ["PretrainedError", "ModelCard", "Registry", "card_names", "file_in_folder", "write_card", "is_card_name"]

PathLike = Union[str, Path]
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
_SHA256 = re.compile(r"[0-9a-fA-F]{64}")


def is_card_name(name: Any) -> bool:
    """Whether ``name`` can name a card: letters, digits, ``_`` and ``-``, not starting with ``_`` or ``-``."""
    return isinstance(name, str) and _NAME.fullmatch(name) is not None


class PretrainedError(ValueError):
    """A shipped network that is missing, corrupted, or not what its card says (the message says which)."""


def _check_type(value: Any, kind: type, what: str, source: str) -> None:
    """PretrainedError unless ``value`` is a ``kind`` (a bool is no int here, though Python says it is)."""
    if (isinstance(value, bool) and kind is not bool) or not isinstance(value, kind):
        raise PretrainedError(f"{source}: {what} must be a {kind.__name__}, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class ModelCard:
    """What every model card holds (``<name>.json``); an example's card type adds its own fields.

    A subclass sets ``FORMAT`` (the card's ``"format"`` tag) and ``KIND`` (what it is, in words),
    and may override :meth:`check` to check its own fields and :meth:`field_from_data` to build
    objects from them (both raising :class:`PretrainedError`).

    Attributes:
        name: the network's name (``load(name)``).
        file: the weights' file name, in the card's folder.
        sha256: hex digest of that file (either case).
        config: the network's config as a dict (the weights file holds the same).
        parameters: number of trained parameters.
        training: the data, the command and its wall clock, what was selected on validation.
        results: measured results by split.
        regression: outcomes on a few validation environments that the tests check the file reproduces.
        description: one line on what this network is.
    """

    FORMAT: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1
    KIND: ClassVar[str] = ""  # what the card is, in words ("a NavNet model card"); default: FORMAT

    name: str
    file: str
    sha256: str
    config: dict
    parameters: int
    training: dict = field(default_factory=dict)
    results: dict = field(default_factory=dict)
    regression: dict = field(default_factory=dict)
    description: str = ""

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "card") -> "ModelCard":
        """The card ``data`` describes (PretrainedError naming ``source`` and the field at fault)."""
        if not isinstance(data, dict) or data.get("format") != cls.FORMAT:
            found = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise PretrainedError(f"{source} is not a {cls.KIND or cls.FORMAT} (format tag {found!r}, "
                                  f"expected {cls.FORMAT!r})")
        if data.get("version") != cls.VERSION:
            raise PretrainedError(f"{source} has card version {data.get('version')!r}; this code reads {cls.VERSION}")
        own = [f for f in fields(cls) if f.init]
        missing = [f.name for f in own if f.name not in data and f.default is MISSING and f.default_factory is MISSING]
        if missing:
            raise PretrainedError(f"{source} lacks {', '.join(map(repr, missing))}")
        card = cls(**{f.name: cls.field_from_data(f.name, data[f.name], source) for f in own if f.name in data})
        card.check(source)
        return card

    @classmethod
    def field_from_data(cls, name: str, value: Any, source: str) -> Any:
        """The value of field ``name`` from the card's JSON ``value``: the JSON value itself, unless a subclass
        builds an object from it (raising PretrainedError on bad data)."""
        return value

    def check(self, source: str = "card") -> None:
        """Raise PretrainedError unless every field has the type and form a card needs."""
        _check_type(self.name, str, "name", source)
        if not _NAME.fullmatch(self.name):
            raise PretrainedError(f"{source}: name must be letters, digits, '_' and '-', got {self.name!r}")
        _check_type(self.file, str, "file", source)
        _check_type(self.sha256, str, "sha256", source)
        if not _SHA256.fullmatch(self.sha256):
            raise PretrainedError(f"{source}: sha256 must be 64 hex digits, got {self.sha256!r}")
        _check_type(self.parameters, int, "parameters", source)
        if self.parameters < 0:
            raise PretrainedError(f"{source}: parameters must be >= 0, got {self.parameters}")
        for name in ("config", "training", "results", "regression"):
            _check_type(getattr(self, name), dict, name, source)
        _check_type(self.description, str, "description", source)

    def to_dict(self) -> dict[str, Any]:
        """The card as JSON data, with its format tag and version."""
        out: dict[str, Any] = {"format": self.FORMAT, "version": self.VERSION}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.to_dict() if hasattr(value, "to_dict") else value
        return out


def card_names(folder: PathLike, order: Optional[Sequence[str]] = None) -> list[str]:
    """The names of the cards in ``folder``: those in ``order`` first, in that order, then the rest sorted."""
    rank = {name: k for k, name in enumerate(order or ())}
    return sorted((p.stem for p in Path(folder).glob("*.json")), key=lambda n: (rank.get(n, len(rank)), n))


def write_card(path: PathLike, data: dict) -> None:
    """Write a card's dict to ``path`` as JSON, atomically."""
    with atomic_write(path, "w") as handle:
        json.dump(data, handle, indent=1)
        handle.write("\n")


def file_in_folder(folder: PathLike, file: str, source: str) -> Path:
    """The path of the file a card names, which must be a plain file name inside ``folder``.

    Raises:
        PretrainedError: ``file`` is empty, absolute, holds a directory part (``..`` or ``/``),
            or is a link that leads out of ``folder``.
    """
    if not isinstance(file, str) or not file or file in (".", "..") or PurePath(file).name != file \
            or "\\" in file or PurePath(file).is_absolute():
        raise PretrainedError(f"{source}: file must be a file name in the card's folder, got {file!r}")
    folder = Path(folder)
    path = folder / file
    if path.resolve().parent != folder.resolve():
        raise PretrainedError(f"{source}: file {file!r} is a link that leads out of the card's folder "
                              f"(to {str(path.resolve())!r})")
    return path


class Registry:
    """Reads the cards and weights of a folder: what an example's ``pretrained`` package binds.

    Every method takes the folder first, so that an example can point its bindings at
    another folder (a release being made, a test's files).

    Args:
        card_type: the example's :class:`ModelCard` type.
        order: names listed first, in this order (the rest follow sorted).
    """

    def __init__(self, card_type: type[ModelCard], order: Sequence[str] = ()) -> None:
        self.card_type = card_type
        self.order = tuple(order)

    def list(self, folder: PathLike) -> list[str]:
        """Names of the cards in ``folder``."""
        return card_names(folder, self.order)

    def card(self, folder: PathLike, name: str) -> ModelCard:
        """The checked card of ``name`` (PretrainedError naming what ships if there is none)."""
        folder = Path(folder)
        if not isinstance(name, str) or not _NAME.fullmatch(name) or not (folder / f"{name}.json").is_file():
            raise PretrainedError(f"no shipped policy named {name!r}; shipped: {', '.join(self.list(folder)) or 'none'}")
        path = folder / f"{name}.json"
        source = f"model card {str(path)!r}"
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise PretrainedError(f"{source} is not readable JSON: {err}") from None
        card = self.card_type.from_dict(data, source=source)
        if card.name != name:
            raise PretrainedError(f"{source} names the policy {card.name!r}, not {name!r}")
        return card

    def weights_path(self, folder: PathLike, name: str) -> Path:
        """The weights file of ``name``, inside ``folder``."""
        folder = Path(folder)
        return file_in_folder(folder, self.card(folder, name).file, f"model card {str(folder / f'{name}.json')!r}")

    def verify(self, folder: PathLike, name: str) -> ModelCard:
        """Check that the weights of ``name`` exist and have its card's SHA-256; returns the card."""
        card = self.card(folder, name)
        path = self.weights_path(folder, name)
        if not path.is_file():
            raise PretrainedError(f"the weights of {name!r} ({str(path)!r}) are missing")
        found = sha256_file(path)
        if found != card.sha256.lower():
            raise PretrainedError(f"the weights of {name!r} ({str(path)!r}) are corrupted or not the shipped file: "
                                  f"sha256 {found[:16]}..., its card records {card.sha256[:16].lower()}...")
        return card

    def load_weights(self, folder: PathLike, name: str, *,
                     device: Union[str, torch.device] = "cpu") -> tuple[dict[str, Any], ModelCard]:
        """The verified weights file of ``name`` read with ``weights_only=True`` onto ``device``: ``(data, card)``.

        Raises:
            PretrainedError: no such card, a bad card, a missing, corrupted or unreadable file,
                or a ``device`` this machine does not have (said as such).
        """
        try:
            check_device(device)
        except DeviceError as err:
            raise PretrainedError(f"cannot load {name!r}: {err}") from None
        card = self.verify(folder, name)
        try:
            data = read_plain(self.weights_path(folder, name), map_location=device)
        except CheckpointError as err:
            raise PretrainedError(f"the weights of {name!r} do not load: {err}") from None
        return data, card
