"""argparse value types shared by the NavNet command-line tools.

Each one turns a command-line string into a checked value, or raises
:class:`argparse.ArgumentTypeError`, which argparse reports as ``argument --name: ...``.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable

__all__ = ["positive_int", "non_negative_int", "positive_float", "non_negative_float", "fraction", "probability"]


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
