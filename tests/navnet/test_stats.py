"""Success-rate intervals and paired comparisons against closed-form references."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from examples.common.stats import paired_comparison, success_interval


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def mcnemar_exact(b: int, c: int) -> float:
    n = b + c
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2**n
    return min(1.0, 2 * tail)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 400).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_interval_matches_the_formula(kn):
    k, n = kn
    lo, hi = success_interval(k, n)
    ref = wilson(k, n)
    assert lo == pytest.approx(ref[0], abs=1e-9) and hi == pytest.approx(ref[1], abs=1e-9)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.booleans()), max_size=60))
def test_paired_comparison_counts_and_exact_p(pairs):
    first, second = [a for a, _ in pairs], [b for _, b in pairs]
    res = paired_comparison(first, second)
    assert res["both"] + res["first_only"] + res["second_only"] + res["neither"] == len(pairs)
    assert res["both"] + res["first_only"] == sum(first)
    assert res["both"] + res["second_only"] == sum(second)
    assert res["p_value"] == pytest.approx(mcnemar_exact(res["first_only"], res["second_only"]), rel=1e-9)
    swapped = paired_comparison(second, first)
    assert swapped["p_value"] == pytest.approx(res["p_value"]) and swapped["first_only"] == res["second_only"]


def test_known_values():
    assert paired_comparison([True] * 10, [False] * 10)["p_value"] == pytest.approx(2 / 1024)
    assert paired_comparison([True, False], [True, False])["p_value"] == 1.0


def test_bad_arguments():
    with pytest.raises(ValueError, match="episodes must be a positive int"):
        success_interval(0, 0)
    with pytest.raises(ValueError, match=r"successes must be an int in \[0, episodes=5\]"):
        success_interval(6, 5)
    with pytest.raises(ValueError, match="same length"):
        paired_comparison([True], [True, False])
