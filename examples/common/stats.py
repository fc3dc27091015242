"""Uncertainty of closed-loop success rates, and paired comparisons on the same start poses.

With 200 test episodes one episode is half a percentage point, and two policies that reach
98.0 % and 98.5 % cannot be told apart. NavNet and the expert run from the same environments
and start poses, so the fair comparison is paired: only the episodes where exactly one of them
succeeds carry information (McNemar's exact test; scipy's binomial test does the arithmetic).
"""

from __future__ import annotations

from typing import Sequence

from scipy.stats import binomtest

__all__ = ["success_interval", "paired_comparison"]


def success_interval(successes: int, episodes: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate.

    Example:
        >>> lo, hi = success_interval(196, 200)
        >>> round(lo, 3), round(hi, 3)
        (0.95, 0.992)
    """
    if isinstance(episodes, bool) or int(episodes) != episodes or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    if isinstance(successes, bool) or int(successes) != successes or not 0 <= successes <= episodes:
        raise ValueError(f"successes must be an int in [0, episodes={episodes}], got {successes!r}")
    ci = binomtest(int(successes), int(episodes)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def paired_comparison(first: Sequence[bool], second: Sequence[bool]) -> dict:
    """Outcome counts of two policies on the same episodes and McNemar's exact two-sided p-value.

    Args:
        first, second: success of each episode, in the same episode order.

    Returns:
        dict with "both", "first_only", "second_only", "neither" and "p_value" (probability,
        if both policies succeed equally often, of a split of the discordant episodes at
        least this uneven; 1.0 when there are none).

    Example:
        >>> paired_comparison([True, True, False, True], [True, False, False, False])
        {'both': 1, 'first_only': 2, 'second_only': 0, 'neither': 1, 'p_value': 0.5}
    """
    first, second = [bool(v) for v in first], [bool(v) for v in second]
    if len(first) != len(second):
        raise ValueError(f"first and second must have the same length, got {len(first)} and {len(second)}")
    pairs = list(zip(first, second))
    counts = {"both": pairs.count((True, True)), "first_only": pairs.count((True, False)),
              "second_only": pairs.count((False, True)), "neither": pairs.count((False, False))}
    discordant = counts["first_only"] + counts["second_only"]
    p = binomtest(counts["first_only"], discordant, 0.5).pvalue if discordant else 1.0
    return {**counts, "p_value": float(p)}
