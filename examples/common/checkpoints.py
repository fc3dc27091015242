"""Checkpoint files that never run code: plain data in, ``torch.load(weights_only=True)`` out.

A checkpoint is a dict of tensors and plain Python data (numbers, strings, None, lists,
tuples and dicts of them) with a ``"format"`` tag and a ``"version"``. :func:`save_checkpoint`
refuses anything else when the file is written, so that every checkpoint loads with
``weights_only=True``, which unpickles no objects and so cannot be made to run code by a
crafted file. :func:`load_checkpoint` is the one reader; :func:`refuse_changed_settings` is
the one check that a resumed run continues the training it claims to.

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> path = Path(tempfile.mkdtemp()) / "last.pt"
    >>> _ = save_checkpoint(path, {"epoch": 3, "settings": {"lr": 0.01}}, format="demo-checkpoint")
    >>> load_checkpoint(path, format="demo-checkpoint", required=("epoch",))["epoch"]
    3
    >>> changed_settings({"lr": 0.01, "epochs": 2}, {"lr": 0.5, "epochs": 4}, resumable=("epochs",))
    ['lr']
"""

from __future__ import annotations

import math
import pickle
import random
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Union

import numpy as np
import torch

from examples.common.devices import check_device
from examples.common.integrity import CheckpointError, atomic_write

__all__ = ["plain", "save_checkpoint", "read_plain", "read_weights", "read_network", "load_checkpoint", "changed_settings",
           "refuse_changed_settings", "rng_state", "set_rng_state"]

PathLike = Union[str, Path]


def plain(value: Any, where: str = "checkpoint") -> Any:
    """``value`` as data ``weights_only=True`` loads: numpy numbers as Python numbers, paths as strings.

    Tensors, ``None``, bools, numbers and strings are kept; lists, tuples and dicts (with
    string or number keys) are converted item by item.

    Raises:
        TypeError: naming where in ``value`` an object of another type is.

    Example:
        >>> plain({"loss": np.float32(0.5), "seeds": (np.int64(1), 2), "out": Path("runs")})
        {'loss': 0.5, 'seeds': (1, 2), 'out': 'runs'}
    """
    if value is None or isinstance(value, (bool, int, float, str, torch.Tensor)):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (list, tuple)):
        items = [plain(v, f"{where}[{k}]") for k, v in enumerate(value)]
        return items if isinstance(value, list) else tuple(items)
    if isinstance(value, Mapping):
        out = {}
        for key, item in value.items():
            key = plain(key, where)
            if not isinstance(key, (str, int)):
                raise TypeError(f"{where} has a key of type {type(key).__name__}; expected a string or an integer")
            out[key] = plain(item, f"{where}[{key!r}]")
        return out
    raise TypeError(f"{where} is a {type(value).__module__}.{type(value).__name__}, which a checkpoint cannot "
                    "hold: only tensors and plain data load with weights_only=True")


def save_checkpoint(path: PathLike, payload: Mapping[str, Any], *, format: str, version: int = 1) -> Path:
    """Write ``payload`` with its ``format`` tag and ``version`` to ``path``, atomically.

    Raises:
        TypeError: ``payload`` holds an object that is not a tensor or plain data (see :func:`plain`).
    """
    path = Path(path)
    data = plain({**payload, "format": format, "version": version})
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as handle:
        torch.save(data, handle)
    return path


def read_plain(path: PathLike, map_location: Union[str, torch.device] = "cpu") -> Any:
    """The tensors and plain data of a torch file, read with ``weights_only=True`` (no object is unpickled).

    Every torch file the examples read goes through here.

    Raises:
        FileNotFoundError: there is no file at ``path``.
        DeviceError: ``map_location`` is not available here (said before the file is read).
        CheckpointError: the file is truncated or corrupted, not a torch file, or holds pickled
            objects (refused unread: unpickling them could run code).
    """
    path = Path(path)
    if isinstance(map_location, (str, torch.device)):
        check_device(map_location)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {str(path)!r} does not exist")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError:
        # torch's own message advises weights_only=False, which is what a crafted file wants
        raise CheckpointError(f"{str(path)!r} is not a readable checkpoint: it holds pickled objects other than "
                              "tensors and plain data, which are never unpickled") from None
    except Exception as err:  # torch raises many types for truncated or foreign files
        first_line = str(err).splitlines()[0] if str(err) else ""
        raise CheckpointError(f"{str(path)!r} is not a readable checkpoint (truncated, corrupted or not a torch "
                              f"file): {type(err).__name__}: {first_line}") from None


def read_weights(path: PathLike, map_location: Union[str, torch.device] = "cpu", *,
                 kind: str = "a weights file") -> dict[str, Any]:
    """A weights file ``{"config": dict, "state_dict": dict, ...}`` read with :func:`read_plain`.

    Raises:
        FileNotFoundError, DeviceError: as :func:`read_plain`.
        CheckpointError: the file is unreadable (as :func:`read_plain`) or not such a dict.
    """
    data = read_plain(path, map_location)
    if not (isinstance(data, dict) and isinstance(data.get("config"), dict) and isinstance(data.get("state_dict"), dict)):
        raise CheckpointError(f"{str(path)!r} is not {kind} (a dict with a 'config' and a 'state_dict')")
    return data


def read_network(path: PathLike, build: Callable[[dict], torch.nn.Module], *, name: str, kind: str) -> torch.nn.Module:
    """The network of a weights file (:func:`read_weights`): ``build(config)`` with the file's state
    dict loaded, in eval mode.

    Raises:
        CheckpointError: as :func:`read_weights`, or the file's config or state dict do not build
            a network of this code (``name`` names it in the message).
    """
    data = read_weights(path, kind=kind)
    try:
        net = build(data["config"])
        net.load_state_dict(data["state_dict"])
    except (TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"{str(path)!r} holds no {name} this code builds: {err}") from None
    return net.eval()


def load_checkpoint(path: PathLike, *, format: str, version: int = 1, required: Iterable[str] = (),
                    map_location: Union[str, torch.device] = "cpu", kind: str = "") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint` with ``weights_only=True``.

    Args:
        path: the file.
        format: the format tag it must carry.
        version: the version it must carry.
        required: entries it must hold.
        map_location: where its tensors go; checked first, so a missing device says so.
        kind: what the file should be, for messages (default ``"a <format>"``).

    Raises:
        FileNotFoundError: there is no file at ``path``.
        DeviceError: ``map_location`` is not available here.
        CheckpointError: the file is truncated or corrupted, holds pickled objects (refused
            unread: unpickling them could run code), or is not of ``format`` and ``version``,
            or lacks a ``required`` entry.
    """
    path = Path(path)
    data = read_plain(path, map_location)
    kind = kind or f"a {format}"
    found = data.get("format") if isinstance(data, dict) else type(data).__name__
    if found != format:
        raise CheckpointError(f"{str(path)!r} is not {kind} (format tag {found!r}, expected {format!r})")
    if data.get("version") != version:
        raise CheckpointError(f"{str(path)!r} has checkpoint version {data.get('version')!r}; this code reads "
                              f"version {version}")
    missing = [key for key in required if key not in data]
    if missing:
        raise CheckpointError(f"{str(path)!r} lacks the {', '.join(map(repr, missing))} entr"
                              f"{'ies' if len(missing) > 1 else 'y'}")
    return data


def _same(a: Any, b: Any) -> bool:
    """Equal as recorded data (tuples equal lists; NaN equals NaN, so a NaN setting is not 'changed')."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


_ABSENT = "(not recorded)"


def changed_settings(recorded: Mapping[str, Any], given: Mapping[str, Any],
                     resumable: Iterable[str] = ()) -> list[str]:
    """The names of the settings that differ between a checkpoint and this run, except ``resumable`` ones.

    A setting only one side has counts as changed.
    """
    skip = set(resumable)
    names = [k for k in given if k not in skip] + [k for k in recorded if k not in skip and k not in given]
    return [k for k in names if k not in recorded or k not in given or not _same(plain(recorded[k]), plain(given[k]))]


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def refuse_changed_settings(path: PathLike, recorded: Mapping[str, Any], given: Mapping[str, Any], *,
                            resumable: Iterable[str] = (), flag: Callable[[str], str] = _flag,
                            error: type[Exception] = CheckpointError) -> None:
    """Raise ``error`` listing each setting (its flag, then and now) a resumed run changes.

    A resumed run restores the weights, the optimiser and the position in the schedule, so it
    can only continue the same training; any other change would be mixed in silently.
    ``resumable`` names the settings that may change (how long to train, threads, progress bars).

    Example:
        >>> refuse_changed_settings("last.pt", {"lr": 0.01, "seed": 0}, {"lr": 0.5, "seed": 0})
        Traceback (most recent call last):
        ...
        examples.common.integrity.CheckpointError: last.pt was trained with other settings: --lr 0.01 (now 0.5). \
A resumed run continues the same training: repeat its settings, or start a new run in another --out
    """
    changed = changed_settings(recorded, given, resumable)
    if changed:
        listed = "; ".join(f"{flag(k)} {recorded.get(k, _ABSENT)} (now {given.get(k, _ABSENT)})" for k in changed)
        raise error(f"{path} was trained with other settings: {listed}. A resumed run continues the same "
                    "training: repeat its settings, or start a new run in another --out")


def rng_state() -> dict[str, Any]:
    """torch, numpy (legacy global) and Python RNG states as plain data (loadable with ``weights_only=True``)."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached": float(cached)},
        "python": {"version": int(version), "internal": list(internal),
                   "gauss": None if gauss is None else float(gauss)},
    }


def set_rng_state(state: Mapping[str, Any]) -> None:
    """Inverse of :func:`rng_state`."""
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["internal"]), p["gauss"]))
