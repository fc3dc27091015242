"""The bookkeeping of a training loop that selects on validation: one log row, one best epoch, one resume.

VIN's and QMDP-net's loops share all of it; NavNet's loop logs :func:`epoch_row`'s rows, selects
through :func:`record_epoch` and writes its files in the order of :func:`save_epoch` (its
checkpoints keep their own layout, the one its shipped weights have). A run's progress is plain
data, ``{"epoch", "history", "best", "seconds"}`` (:func:`new_state`), held by ``OUT/last.pt``
beside the weights, the optimiser and the settings. Every epoch's row has one layout
(:func:`epoch_row`), and the best epoch is the one whose key, computed by the example from its
validation summary, is largest as a tuple (smallest, for a loss: ``lower=True``); a tie keeps
the earlier epoch, so selection never depends on the test data or on luck in the order of equal
scores. :func:`finish_epoch` writes ``best.pt`` (weights only) when the epoch is the best so far,
then ``last.pt``, then the log from the checkpoint's history: a run killed between two writes and
resumed neither repeats nor drops a line.

Example:
    >>> best = None
    >>> for epoch, key in enumerate([(0.5, 0.9), (0.75, 0.1), (0.75, 0.1)], 1):
    ...     if is_better(key, best):
    ...         best = {"epoch": epoch, "key": list(key)}
    >>> best["epoch"]
    2
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from examples.common.checkpoints import load_checkpoint, refuse_changed_settings, save_checkpoint
from examples.common.runs import write_log, write_weights_file

__all__ = [
    "epoch_row",
    "finish_epoch",
    "is_better",
    "new_state",
    "out_of_time",
    "record_epoch",
    "resume",
    "save_epoch",
]

PathLike = str | Path
_CHECKPOINT_ENTRIES = ("settings", "model", "optimizer", "state")


def new_state() -> dict:
    """The progress of a run that has not trained yet."""
    return {"epoch": 0, "history": [], "best": None, "seconds": 0.0}


def epoch_row(epoch: int, lr: float, train: Mapping[str, Any], val: Mapping[str, Any], *, train_seconds: float,
              val_seconds: float, elapsed: float, **extra: Any) -> dict:
    """One line of ``log.jsonl``: the epoch, ``extra`` (e.g. the stage), the learning rate, ``train_*``, ``val_*``,
    the seconds of each and the run's wall clock so far.

    Example:
        >>> epoch_row(1, 0.01, {"loss": 0.5}, {"success": 1.0}, train_seconds=2.004, val_seconds=1, elapsed=3.04)
        {'epoch': 1, 'lr': 0.01, 'train_loss': 0.5, 'val_success': 1.0, 'train_seconds': 2.0, 'val_seconds': 1, \
'elapsed': 3.0}
    """
    return {"epoch": epoch, **extra, "lr": lr, **{f"train_{k}": v for k, v in train.items()},
            **{f"val_{k}": v for k, v in val.items()}, "train_seconds": round(train_seconds, 2),
            "val_seconds": round(val_seconds, 2), "elapsed": round(elapsed, 1)}


def is_better(key: Sequence[float], best: Mapping[str, Any] | None, *, lower: bool = False) -> bool:
    """Whether an epoch scoring ``key`` beats the ``best`` record so far (None: there is none): strictly larger.

    With ``lower`` (a loss), strictly smaller, and without a record smaller than infinity: a
    loss that is NaN or infinite is never the best, so a run whose every epoch diverged selects
    none.

    Example:
        >>> is_better([0.5], {"key": [0.5]}, lower=True), is_better([float("nan")], None, lower=True)
        (False, False)
    """
    if lower:
        bound = tuple(best["key"]) if best is not None else (math.inf,) * len(key)
        return tuple(key) < bound  # NaN compares false: it never improves
    return best is None or tuple(key) > tuple(best["key"])


def record_epoch(state: dict, row: Mapping[str, Any], *, key: Sequence[float], val: Mapping[str, Any] | None = None,
                 lower: bool = False) -> bool:
    """Record a finished epoch in ``state`` (its ``epoch``, ``history`` and ``best``); whether it is the best so far.

    The best record is ``{"epoch", "key", "val"}``: the epoch, its key (as floats) and its
    validation summary ``val``; :func:`is_better` (with ``lower``) decides.
    """
    state["epoch"] = row["epoch"]
    state["history"].append(dict(row))
    improved = is_better(key, state["best"], lower=lower)
    if improved:
        state["best"] = {"epoch": row["epoch"], "key": [float(k) for k in key], "val": dict(val or {})}
    return improved


def save_epoch(improved: bool, *, best: Callable[[], Any], last: Callable[[], Any], log: Callable[[], Any]) -> None:
    """Write a finished epoch's files in the order resuming relies on: ``best()`` (if ``improved``), ``last()``,
    ``log()``.

    A run killed before ``last()`` finished resumes before this epoch and runs it again, writing
    the same ``best.pt``; the log is written from the checkpoint's history, so it neither
    repeats nor drops a line.
    """
    if improved:
        best()
    last()
    log()


def finish_epoch(out: PathLike, state: dict, row: Mapping[str, Any], *, key: Sequence[float],
                 val: Mapping[str, Any], network: torch.nn.Module, network_config: Mapping[str, Any],
                 optimizer: torch.optim.Optimizer, settings: Mapping[str, Any], checkpoint_format: str) -> bool:
    """Record a finished epoch in ``state`` and write its files; whether it is the best so far.

    ``best.pt`` is a weights-only file (:func:`~examples.common.runs.write_weights_file`) with the
    epoch, its validation summary ``val`` and the run's settings; ``last.pt`` holds ``settings``,
    the model, the optimiser and ``state``.
    """
    out = Path(out)
    improved = record_epoch(state, row, key=key, val=val)
    save_epoch(
        improved,
        best=lambda: write_weights_file(out / "best.pt", network_config, network.state_dict(), epoch=row["epoch"],
                                        val=state["best"]["val"], settings=dict(settings)),
        last=lambda: save_checkpoint(out / "last.pt", {"settings": dict(settings), "model": network.state_dict(),
                                                       "optimizer": optimizer.state_dict(), "state": state},
                                     format=checkpoint_format),
        log=lambda: write_log(out, state["history"]))  # after the checkpoint, from its history
    return improved


def resume(out: PathLike, *, network: torch.nn.Module, optimizer: torch.optim.Optimizer,
           settings: Mapping[str, Any], checkpoint_format: str, kind: str, resumable: Iterable[str] = (),
           added: Mapping[str, Any] | None = None) -> dict:
    """The progress in ``OUT/last.pt``, its weights and optimiser loaded; :func:`new_state` without one.

    ``added`` names the settings a checkpoint written before they existed lacks, each with the
    value that trains as such a checkpoint did (an option that is off), so that it resumes.

    Raises:
        CheckpointError: the file is not ``checkpoint_format`` (refused unread if it holds
            pickled objects), or was trained with other settings than ``settings`` (each named;
            those in ``resumable`` may change).
    """
    last = Path(out) / "last.pt"
    if not last.is_file():
        return new_state()
    ckpt = load_checkpoint(last, format=checkpoint_format, kind=kind, required=_CHECKPOINT_ENTRIES)
    refuse_changed_settings(last, {**(added or {}), **ckpt["settings"]}, settings, resumable=resumable)
    network.load_state_dict(ckpt["model"])
    optimizer.load_state_dict(ckpt["optimizer"])
    state = ckpt["state"]
    print(f"resuming {out} after epoch {state['epoch']}")
    return state


def out_of_time(max_minutes: float | None, start: float, epoch: int) -> bool:
    """Whether this process has trained past ``max_minutes`` since ``start`` (``time.time()``); says so if it has."""
    if max_minutes is None or time.time() - start <= 60 * max_minutes:
        return False
    print(f"stopping after epoch {epoch}: --max-minutes {max_minutes:g} passed (rerun to resume)")
    return True
