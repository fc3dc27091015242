"""Shipped weights and their model cards: ``<name>.pt`` beside ``<name>.json`` in one folder.

Each example keeps its own card type (what its cards record differs); reading, naming,
verifying and writing them is the same everywhere and lives here.

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> folder = Path(tempfile.mkdtemp())
    >>> _ = (folder / "A.pt").write_bytes(b"weights")
    >>> write_card(folder / "A.json", {"name": "A", "file": "A.pt", "sha256": sha256_file(folder / "A.pt")})
    >>> card_names(folder)
    ['A']
    >>> verify_weights(folder / "A.pt", read_card(folder, "A", lambda d, s: d, ValueError)["sha256"], "A", ValueError)
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Callable, Optional, Sequence, TypeVar

from examples.common.integrity import sha256_file

__all__ = ["card_names", "read_card", "verify_weights", "write_card", "sha256_file"]

Card = TypeVar("Card")


def card_names(folder: Path, order: Optional[Sequence[str]] = None) -> list[str]:
    """The names of the cards in ``folder``: those in ``order`` first, in that order, then the rest sorted."""
    rank = {name: k for k, name in enumerate(order or ())}
    return sorted((p.stem for p in Path(folder).glob("*.json")), key=lambda n: (rank.get(n, len(rank)), n))


def read_card(folder: Path, name: str, parse: Callable[[dict, str], Card], error: type[Exception],
              shipped: Optional[Sequence[str]] = None) -> Card:
    """Read and parse ``folder/<name>.json``; ``error`` names what ships when there is no such card.

    Args:
        folder: where the cards are.
        name: the card's name (no path).
        parse: ``(data, source) -> card``, the example's card type (raises ``error`` on bad data).
        error: the exception type to raise.
        shipped: the names to list in the error (default: every card in ``folder``).
    """
    path = Path(folder) / f"{name}.json"
    if not isinstance(name, str) or not name or "/" in name or not path.is_file():
        names = card_names(folder) if shipped is None else shipped
        raise error(f"no shipped policy named {name!r}; shipped: {', '.join(names) or 'none'}")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise error(f"model card {str(path)!r} is not readable JSON: {err}") from err
    card = parse(data, f"model card {str(path)!r}")
    found = data.get("name") if isinstance(data, dict) else None
    if found != name:
        raise error(f"model card {str(path)!r} names the policy {found!r}, not {name!r}")
    return card


def verify_weights(path: Path, sha256: str, name: str, error: type[Exception]) -> None:
    """Raise ``error`` unless the weights file ``path`` exists and has the digest ``sha256``."""
    path = Path(path)
    if not path.is_file():
        raise error(f"the weights of {name!r} ({str(path)!r}) are missing")
    found = sha256_file(path)
    if found != sha256:
        raise error(f"the weights of {name!r} ({str(path)!r}) are corrupted or not the shipped file: "
                    f"sha256 {found[:16]}..., its card records {sha256[:16]}...")


def write_card(path: Path, data: dict) -> None:
    """Write a card's dict to ``path`` as JSON, atomically (a temporary file, then a rename)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as handle:
            json.dump(data, handle, indent=1)
            handle.write("\n")
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a card is for everyone to read
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
