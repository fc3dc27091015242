"""argparse value types and the error handling shared by the command-line tools of the examples.

Each type turns a command-line string into a checked value, or raises
:class:`argparse.ArgumentTypeError`, which argparse reports as ``argument --name: ...``.
:func:`run_cli` runs a tool's ``main`` and turns its expected failures (bad data, a bad
checkpoint, a full disk, Ctrl-C) into a one-line error and a non-zero exit status.
"""

from __future__ import annotations

import argparse
import math
import numbers
import sys
from pathlib import Path
from typing import Callable, Optional, Sequence

__all__ = ["positive_int", "non_negative_int", "positive_float", "non_negative_float", "finite_float", "fraction",
           "probability", "int_in", "float_in", "workers_count", "planning_steps_count", "MAX_WORKERS",
           "MAX_PLANNING_STEPS", "MAX_THREADS", "MAX_EPOCHS", "threads_count", "epochs_count", "seed_value", "discount",
           "check_discount", "device", "check_output_dir", "run_cli",
           "EXIT_FAILURE", "EXIT_INTERRUPTED"]

#: Exit status of an expected failure (bad data or checkpoint, an OS error such as a full disk).
EXIT_FAILURE = 1
#: Exit status after Ctrl-C (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130


def _number(kind: Callable[[str], float], what: str, ok: Callable[[float], bool]) -> Callable[[str], float]:
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value

    parse.__name__ = what.replace(" ", "_")  # argparse names the type in some messages
    return parse


#: An integer >= 1.
positive_int = _number(int, "a positive integer", lambda v: v >= 1)
#: An integer >= 0.
non_negative_int = _number(int, "a non-negative integer", lambda v: v >= 0)
#: A finite number > 0.
positive_float = _number(float, "a positive finite number", lambda v: v > 0 and math.isfinite(v))
#: A finite number >= 0.
non_negative_float = _number(float, "a non-negative finite number", lambda v: v >= 0 and math.isfinite(v))
#: A number in [0, 1).
fraction = _number(float, "a number in [0, 1)", lambda v: 0.0 <= v < 1.0)
#: A number in [0, 1].
probability = _number(float, "a probability in [0, 1]", lambda v: 0.0 <= v <= 1.0)
#: Any finite number.
finite_float = _number(float, "a finite number", math.isfinite)


#: Upper bounds that keep any input from running forever or asking for more memory than a
#: machine has. Worker processes: each imports torch (about 200 MB) before it does any work.
MAX_WORKERS = 64
#: Value-iteration steps of a planner: the examples plan with 10 to a few hundred.
MAX_PLANNING_STEPS = 10_000


def int_in(low: int, high: int) -> Callable[[str], int]:
    """An integer in ``[low, high]``, as an argparse type.

    Example:
        >>> int_in(1, 64)("8")
        8
        >>> int_in(1, 64)("1000")
        Traceback (most recent call last):
        ...
        argparse.ArgumentTypeError: expected an integer in [1, 64], got 1000
    """
    return _number(int, f"an integer in [{low}, {high}]", lambda v: low <= v <= high)


def float_in(low: float, high: float, *, open_low: bool = False) -> Callable[[str], float]:
    """A finite number in ``[low, high]`` (``(low, high]`` with ``open_low``), as an argparse type."""
    bracket = "(" if open_low else "["
    return _number(float, f"a number in {bracket}{low:g}, {high:g}]",
                   lambda v: (low < v if open_low else low <= v) and v <= high)


#: torch threads of a process: more than a machine's cores only slows it down.
MAX_THREADS = 256
#: Epochs of a training run (or of one of its stages): the examples train for tens.
MAX_EPOCHS = 10_000

#: Worker processes: an integer in [1, MAX_WORKERS] (a pool also never starts more than it has jobs).
workers_count = int_in(1, MAX_WORKERS)
#: Value-iteration steps ``K``: an integer in [1, MAX_PLANNING_STEPS].
planning_steps_count = int_in(1, MAX_PLANNING_STEPS)
#: torch threads: an integer in [1, MAX_THREADS].
threads_count = int_in(1, MAX_THREADS)
#: Epochs: an integer in [0, MAX_EPOCHS] (a stage may be skipped).
epochs_count = int_in(0, MAX_EPOCHS)
#: A seed that torch and NumPy both take: an integer in [0, 2**32 - 1].
seed_value = int_in(0, 2**32 - 1)


def _is_discount(value: float) -> bool:
    return 0.0 <= value < 1.0  # NaN is refused too


#: A planning discount (``gamma``): a number in [0, 1).
discount = _number(float, "a number in [0, 1)", _is_discount)


def check_discount(value, name: str = "gamma"):
    """``value`` if it is a planning discount, a number in [0, 1); else a ValueError naming ``name``.

    The one check of ``gamma`` in the configs that hold one (a network's, the expert's, a training
    run's, which names its flag); a command line's ``--gamma`` option parses with :data:`discount`.

    Example:
        >>> check_discount(0.99)
        0.99
        >>> check_discount(1.5)
        Traceback (most recent call last):
        ...
        ValueError: gamma must be in [0, 1), got 1.5
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):  # numpy numbers are Real too
        raise ValueError(f"{name} must be a number in [0, 1), got {value!r}")
    if not _is_discount(float(value)):
        raise ValueError(f"{name} must be in [0, 1), got {value}")
    return value


def device(text: str) -> str:
    """A torch device that exists here: ``auto`` (CUDA if available, else CPU), ``cpu``, ``cuda`` or ``cuda:N``.

    Returned as given (``auto`` stays ``auto``); an unavailable device is an argument error
    that says so, before any checkpoint is read (:func:`~examples.common.devices.check_device`).
    """
    from examples.common.devices import DeviceError, check_device

    try:
        return check_device(text)
    except DeviceError as err:
        raise argparse.ArgumentTypeError(str(err).replace("expected a device ", "expected ")) from None


def check_output_dir(parser: argparse.ArgumentParser, flag: str, path: Path) -> None:
    """A usage error unless ``path`` is a directory or can be created as one (nothing is created)."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            parser.error(f"{flag} {path} exists and is not a directory")
        return
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                parser.error(f"{flag} {path}: {parent} is a file, not a directory")
            return


def run_cli(main: Callable, prog: str, argv: Optional[Sequence[str]] = None) -> int:
    """Run a tool's ``main(argv)``; its exit status, with expected failures reported in one line.

    Bad data (:class:`~examples.common.integrity.DataError`), a bad checkpoint
    (``CheckpointError``), a bad shipped network (``PretrainedError``), a device this machine
    lacks (``DeviceError``) and OS errors (a missing file, a full disk) print
    ``PROG: error: MESSAGE`` and give :data:`EXIT_FAILURE`; Ctrl-C gives
    :data:`EXIT_INTERRUPTED`. Anything else is a bug and keeps its traceback. A ``main`` that
    returns an int returns its status; one that returns anything else succeeded.
    """
    from examples.common.cards import PretrainedError
    from examples.common.devices import DeviceError
    from examples.common.integrity import CheckpointError, DataError

    try:
        status = main(argv)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:  # noqa: BLE001 - re-raised unless expected
        if not isinstance(err, (DataError, CheckpointError, PretrainedError, DeviceError, OSError)):
            raise
        print(f"{prog}: error: {err}", file=sys.stderr)
        return EXIT_FAILURE
    return status if isinstance(status, int) else 0
