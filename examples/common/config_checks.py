"""Checks of a config field's value with the parser its command-line option uses.

A stage config (:mod:`examples.common.config_cli`) is made both from a command line, where
``argparse`` has already parsed every value, and in Python, where nothing has. Its
``__post_init__`` runs each value through the option's own parser, so the two ways accept
the same values and refuse the others with a message that names the option.

Example:
    >>> from examples.common.cli import positive_int
    >>> checked(positive_int, 3, "envs")
    3
    >>> checked(positive_int, 0, "envs")
    Traceback (most recent call last):
    ...
    ValueError: --envs: expected a positive integer, got 0
    >>> checked_choice("val", ("train", "val"), "split")
    'val'
"""

from __future__ import annotations

import argparse
from typing import Any, Callable, Sequence

from examples.common.config_cli import flag_of

__all__ = ["checked", "checked_choice"]


def checked(parse: Callable[[str], Any], value: Any, name: str) -> Any:
    """``value`` as the option's parser reads it (an int stays an int, a float a float); None stays None.

    Raises:
        ValueError: ``value`` is not a number, or the parser refuses it; the message names the option.
    """
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{flag_of(name)}: expected a number, got {value!r}")
    try:
        return parse(str(value))  # str(float) round-trips exactly
    except argparse.ArgumentTypeError as err:
        raise ValueError(f"{flag_of(name)}: {err}") from None


def checked_choice(value: Any, choices: Sequence, name: str) -> Any:
    """``value`` if it is one of ``choices`` (None stays None), else a ValueError naming the option."""
    if value is not None and value not in choices:
        raise ValueError(f"{flag_of(name)} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value
