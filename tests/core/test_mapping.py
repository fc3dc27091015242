"""Occupancy mapping: belief_scatter against a dense footprint matrix and as the adjoint of reading
a map through the footprint; log_odds_update's clamps, gate and mask; gradients; input errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

import algoprior as ap
from algoprior._validation import InputTypeError

from ._strategies import seeds


@st.composite
def scatter_cases(draw):
    """(belief (B, L, M, N), values (B, E), offsets (L, E, 2)) in float64, offsets within +-3."""
    rng = np.random.default_rng(draw(seeds))
    b, l, m, n, e = (draw(st.integers(1, hi)) for hi in (2, 4, 6, 6, 5))
    belief = rng.random((b, l, m, n))
    belief /= belief.sum(axis=(1, 2, 3), keepdims=True)
    values = rng.normal(size=(b, e))
    offsets = rng.integers(-3, 4, size=(l, e, 2))
    return torch.from_numpy(belief), torch.from_numpy(values), torch.from_numpy(offsets)


def footprint_matrix(offsets: np.ndarray, m: int, n: int) -> np.ndarray:
    """``F[l, i, j, e, p, q] = 1`` where sensor cell ``e`` of pose ``(l, i, j)`` is grid cell ``(p, q)``."""
    num_l, num_e, _ = offsets.shape
    out = np.zeros((num_l, m, n, num_e, m, n))
    for l, i, j, e in np.ndindex(num_l, m, n, num_e):
        p, q = i + offsets[l, e, 0], j + offsets[l, e, 1]
        if 0 <= p < m and 0 <= q < n:
            out[l, i, j, e, p, q] = 1.0
    return out


@given(scatter_cases())
def test_matches_the_dense_footprint(case):
    belief, values, offsets = case
    _, _, m, n = belief.shape
    want = np.einsum("blij,be,lijepq->bpq", belief.numpy(), values.numpy(), footprint_matrix(offsets.numpy(), m, n))
    np.testing.assert_allclose(ap.belief_scatter(belief, values, offsets).numpy(), want, rtol=1e-12, atol=1e-12)


@given(scatter_cases(), seeds)
def test_is_the_adjoint_of_reading_through_the_footprint(case, seed):
    """<scatter(b, v), X> = sum_s b(s) sum_e v_e X[s + offset_l(e)] (off-grid reads count 0)."""
    belief, values, offsets = case
    bsz, num_l, m, n = belief.shape
    x = torch.from_numpy(np.random.default_rng(seed).normal(size=(bsz, m, n)))
    padded = torch.nn.functional.pad(x, (3, 3, 3, 3))
    read = torch.zeros(bsz, num_l, m, n, values.shape[1], dtype=torch.float64)
    for l in range(num_l):
        for e, (di, dj) in enumerate(offsets[l].tolist()):
            read[:, l, :, :, e] = padded[:, 3 + di: 3 + di + m, 3 + dj: 3 + dj + n]
    lhs = (ap.belief_scatter(belief, values, offsets) * x).sum((1, 2))
    rhs = torch.einsum("blij,blije,be->b", belief, read, values)
    torch.testing.assert_close(lhs, rhs, rtol=1e-12, atol=1e-12)


def test_gradcheck():
    g = torch.Generator().manual_seed(0)
    belief = torch.rand(2, 3, 4, 5, generator=g, dtype=torch.float64, requires_grad=True)
    values = torch.randn(2, 4, generator=g, dtype=torch.float64, requires_grad=True)
    offsets = torch.randint(-2, 3, (3, 4, 2), generator=g)
    assert torch.autograd.gradcheck(lambda b, v: ap.belief_scatter(b, v, offsets), (belief, values))
    log_odds = torch.randn(2, 4, 5, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda lo, b, v: ap.log_odds_update(lo, b, v, offsets), (log_odds, belief, values))


@given(scatter_cases())
def test_unbounded_update_adds_the_scatter(case):
    belief, values, offsets = case
    log_odds = torch.zeros(belief.shape[0], *belief.shape[2:], dtype=torch.float64)
    torch.testing.assert_close(ap.log_odds_update(log_odds, belief, values, offsets),
                               ap.belief_scatter(belief, values, offsets))


def test_clamps_gate_and_mask():
    offsets = torch.tensor([[[0, 1]]])
    belief = torch.zeros(2, 1, 1, 4)
    belief[0, 0, 0, 0] = 1.0  # sure: (0, 0) facing east
    belief[1, 0, 0, :] = 0.25  # spread over the row
    writable = torch.ones(2, 1, 4, dtype=torch.bool)
    writable[0, 0, 1] = False
    logits = torch.full((2, 1), 10.0)
    out = ap.log_odds_update(torch.zeros(2, 1, 4), belief, logits, offsets, evidence_limit=2.0, log_odds_limit=3.0,
                             min_confidence=0.5, writable=writable)
    assert out.abs().sum() == 0  # map 0: the one cell it sees is masked; map 1: gated (0.25 < 0.5)
    writable[0, 0, 1] = True
    out = ap.log_odds_update(torch.zeros(2, 1, 4), belief, logits, offsets, evidence_limit=2.0, log_odds_limit=3.0,
                             min_confidence=0.5, writable=writable)
    assert out[0, 0].tolist() == [0.0, 2.0, 0.0, 0.0]  # one reading moves a cell by at most evidence_limit
    twice = ap.log_odds_update(out, belief, logits, offsets, evidence_limit=2.0, log_odds_limit=3.0)
    assert twice[0, 0, 1] == 3.0  # and the map saturates at log_odds_limit
    assert twice[1, 0].tolist() == [0.0, 0.5, 0.5, 0.5]  # ungated: a quarter of 2.0 from each pose to its left


@pytest.mark.parametrize("call, error, match", [
    (lambda: ap.belief_scatter(torch.zeros(1, 2, 3, 3, dtype=torch.long), torch.zeros(1, 1), torch.zeros(2, 1, 2, dtype=torch.long)),
     InputTypeError, "belief must be a floating point tensor"),
    (lambda: ap.belief_scatter(torch.zeros(1, 2, 3, 3), torch.zeros(1, 1, dtype=torch.float64), torch.zeros(2, 1, 2, dtype=torch.long)),
     InputTypeError, "values has dtype torch.float64 but belief has dtype torch.float32"),
    (lambda: ap.belief_scatter(torch.zeros(1, 2, 3, 3), torch.zeros(1, 1), torch.zeros(2, 1, 2)),
     InputTypeError, "offsets must be an int64 tensor"),
    (lambda: ap.belief_scatter(torch.zeros(1, 2, 3, 3), torch.zeros(1, 1), torch.zeros(3, 1, 2, dtype=torch.long)),
     ValueError, r"offsets must have shape \(L, E, 2\) = \(2, E, 2\)"),
    (lambda: ap.belief_scatter(torch.zeros(1, 2, 3, 3), torch.zeros(2, 1), torch.zeros(2, 1, 2, dtype=torch.long)),
     ValueError, r"values must have shape \(B, E\) = \(1, 1\)"),
    (lambda: ap.belief_scatter(torch.zeros(2, 3, 3), torch.zeros(1, 1), torch.zeros(2, 1, 2, dtype=torch.long)),
     ValueError, r"belief must have shape \(B, L, M, N\)"),
    (lambda: ap.log_odds_update(torch.zeros(1, 3, 4), torch.zeros(1, 2, 3, 3), torch.zeros(1, 1), torch.zeros(2, 1, 2, dtype=torch.long)),
     ValueError, r"log_odds must have shape \(B, M, N\) = \(1, 3, 3\)"),
    (lambda: ap.log_odds_update(torch.zeros(1, 3, 3), torch.zeros(1, 2, 3, 3), torch.zeros(1, 1), torch.zeros(2, 1, 2, dtype=torch.long),
                                writable=torch.ones(1, 3, 3)),
     InputTypeError, "writable must be a bool tensor"),
    (lambda: ap.log_odds_update(torch.zeros(1, 3, 3), torch.zeros(1, 2, 3, 3), torch.zeros(1, 1), torch.zeros(2, 1, 2, dtype=torch.long),
                                min_confidence=2.0),
     ValueError, "min_confidence must be in"),
    (lambda: ap.log_odds_update(torch.zeros(1, 3, 3), torch.zeros(1, 2, 3, 3), torch.zeros(1, 1), torch.zeros(2, 1, 2, dtype=torch.long),
                                evidence_limit=0.0),
     ValueError, "must be positive"),
])
def test_bad_input_names_the_argument(call, error, match):
    with pytest.raises(error, match=match):
        call()
