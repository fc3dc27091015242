"""soft_index: weighted sums that replace indexing, against hard indexing and an einsum reference."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

import algoprior as ap

from ._strategies import seeds


@st.composite
def indexing_cases(draw):
    """(values, dim, int indices, float weights) with 1-3 leading dims and 0-2 trailing dims."""
    rng = np.random.default_rng(draw(seeds))
    dim = draw(st.integers(0, 2))
    lead = tuple(draw(st.lists(st.integers(1, 3), min_size=dim, max_size=dim)))
    size = draw(st.integers(1, 4))
    rest = tuple(draw(st.lists(st.integers(1, 3), min_size=0, max_size=2)))
    values = torch.as_tensor(rng.normal(size=lead + (size,) + rest))
    index = torch.as_tensor(rng.integers(0, size, size=lead), dtype=torch.int64)
    weights = torch.as_tensor(rng.normal(size=lead + (size,)))
    return values, dim, index, weights


def _hard_reference(values, dim, index):
    rest = values.ndim - dim - 1
    idx = index.reshape(index.shape + (1,) * (rest + 1)).expand(index.shape + (1,) + values.shape[dim + 1 :])
    return torch.gather(values, dim, idx).squeeze(dim)


def _soft_reference(values, dim, weights):
    rest = values.ndim - dim - 1
    return (values * weights.reshape(weights.shape + (1,) * rest)).sum(dim)


@given(case=indexing_cases())
def test_int_indices_equal_hard_indexing(case):
    values, dim, index, _ = case
    out = ap.soft_index(values, index, dim)
    # exact, not approximately equal: an int index must select, not multiply-and-add
    assert torch.equal(out, _hard_reference(values, dim, index))


@given(case=indexing_cases())
def test_one_hot_weights_equal_int_indices(case, assert_close):
    values, dim, index, _ = case
    one_hot = torch.nn.functional.one_hot(index, values.shape[dim]).to(values.dtype)
    assert_close(ap.soft_index(values, one_hot, dim), ap.soft_index(values, index, dim))


@given(case=indexing_cases())
def test_weights_match_einsum_reference(case, assert_close):
    values, dim, _, weights = case
    out = ap.soft_index(values, weights, dim)
    assert out.shape == values.shape[:dim] + values.shape[dim + 1 :]
    assert_close(out, _soft_reference(values, dim, weights))


def test_worked_example():
    values = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    assert torch.equal(ap.soft_index(values, torch.tensor([2, 0]), 1), torch.tensor([3.0, 4.0]))
    weights = torch.tensor([[0.5, 0.5, 0.0], [0.0, 0.0, 1.0]])
    torch.testing.assert_close(ap.soft_index(values, weights, 1), torch.tensor([1.5, 6.0]))


@pytest.mark.parametrize("dtype_", [torch.float32, torch.float64])
def test_dtypes(dtype_):
    values = torch.randn(2, 3, 4, dtype=dtype_)
    weights = torch.softmax(torch.randn(2, 3, dtype=dtype_), dim=-1)
    assert ap.soft_index(values, weights, 1).dtype == dtype_


def test_gradcheck():
    gen = torch.Generator().manual_seed(0)
    values = torch.randn(2, 3, 4, dtype=torch.float64, generator=gen, requires_grad=True)
    weights = torch.randn(2, 3, dtype=torch.float64, generator=gen, requires_grad=True)
    assert torch.autograd.gradcheck(lambda v, w: ap.soft_index(v, w, 1), (values, weights))
    index = torch.tensor([2, 0])
    assert torch.autograd.gradcheck(lambda v: ap.soft_index(v, index, 1), (values,))


class TestBadInput:
    def test_weights_wrong_shape_no_broadcasting(self):
        values = torch.randn(2, 3, 4)
        with pytest.raises(ValueError, match="weights"):
            ap.soft_index(values, torch.ones(1, 3) / 3, 1)  # would broadcast over the batch
        with pytest.raises(ValueError, match="weights"):
            ap.soft_index(values, torch.ones(2, 4) / 4, 1)
        with pytest.raises(ValueError, match="weights"):
            ap.soft_index(values, torch.ones(3) / 3, 1)

    def test_int_indices_wrong_shape(self):
        values = torch.randn(2, 3, 4)
        with pytest.raises(ValueError, match="weights"):
            ap.soft_index(values, torch.tensor([0]), 1)
        with pytest.raises(ValueError, match="weights"):
            ap.soft_index(values, torch.tensor([[0, 1]]), 1)

    def test_int_indices_out_of_range(self):
        values = torch.randn(2, 3, 4)
        with pytest.raises(ValueError, match="weights|index"):
            ap.soft_index(values, torch.tensor([0, 3]), 1)

    def test_dim_out_of_range(self):
        with pytest.raises(ValueError, match="dim"):
            ap.soft_index(torch.randn(2, 3), torch.tensor([0, 1]), 2)
