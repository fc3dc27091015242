"""Defects fixed in 0.2 (issue 20, section A): each test fails on 0.1."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch

import algoprior as ap

F64 = torch.float64


def _matrix():
    return torch.tensor([[[0.7, 0.3], [0.2, 0.8]], [[0.1, 0.9], [0.5, 0.5]]], dtype=F64)


# --------------------------------------------------------------------------- A1: zeros in log space
def test_log_space_gradient_of_a_zero_action_weight_is_finite_and_analytic():
    T, b = _matrix(), torch.tensor([[0.6, 0.4]], dtype=F64)
    w = torch.tensor([[1.0, 0.0]], dtype=F64, requires_grad=True)
    ap.TabularTransition.from_matrix(T).log_predict(b.log(), w).sum().backward()
    # d/dw_a sum_s' log(sum_a w_a b'_a(s')) = sum_s' b'_a(s') / b'_mix(s')
    pred = torch.einsum("s,ast->at", b[0], T)
    expected = (pred / pred[0]).sum(-1)
    torch.testing.assert_close(w.grad[0], expected)
    w_lin = w.detach().clone().requires_grad_()
    ap.TabularTransition.from_matrix(T).predict(b, w_lin).log().sum().backward()
    torch.testing.assert_close(w.grad, w_lin.grad)


def test_log_space_gradient_through_zeros_of_a_matrix_matches_linear_space():
    T = torch.tensor([[[1.0, 0.0], [0.2, 0.8]], [[0.0, 1.0], [0.5, 0.5]]], dtype=F64, requires_grad=True)
    b = torch.tensor([[0.6, 0.4], [0.3, 0.7]], dtype=F64)
    act = torch.tensor([1, 0])
    ap.tabular_log_predict(b.log(), T, act).sum().backward()
    g_log = T.grad.clone()
    T.grad = None
    ap.tabular_predict(b, T, act).log().sum().backward()
    assert torch.isfinite(g_log).all()
    torch.testing.assert_close(g_log, T.grad)


@pytest.mark.parametrize("boundary", ["zero", "wrap"])
@pytest.mark.parametrize("spatial", [False, True])
def test_wall_masked_kernel_from_logits_has_finite_log_space_gradients(boundary, spatial):
    g = torch.Generator().manual_seed(0)
    B, A, L, M, N, k = 2, 2, 2, 3, 4, 3
    shape = (B, A, L, M, N, L, k, k) if spatial else (A, L, L, k, k)
    logits = torch.randn(shape, dtype=F64, generator=g, requires_grad=True)
    wall = torch.rand(shape, generator=g, dtype=F64) < 0.3
    wall[..., k // 2, k // 2] = False  # staying is always possible

    def kernel(lg):
        masked = lg.masked_fill(wall, -math.inf)
        return torch.softmax(masked.flatten(-3), -1).reshape(shape)

    belief = torch.softmax(torch.randn(B, L * M * N, dtype=F64, generator=g), -1).view(B, L, M, N)
    action = torch.tensor([0, 1])
    weights = torch.tensor([[0.25, 0.75], [1.0, 0.0]], dtype=F64)
    for act in (action, weights):
        logits.grad = None
        out = ap.GridTransition.from_kernel(kernel(logits), boundary=boundary).log_predict(belief.log(), act)
        (out.exp() * torch.arange(out.numel(), dtype=F64).view(out.shape)).sum().backward()
        g_log = logits.grad.clone()
        logits.grad = None
        out = ap.GridTransition.from_kernel(kernel(logits), boundary=boundary).predict(belief, act)
        (out * torch.arange(out.numel(), dtype=F64).view(out.shape)).sum().backward()
        assert torch.isfinite(g_log).all()
        torch.testing.assert_close(g_log, logits.grad)


def test_gradcheck_log_predict_with_zero_weights_and_kernel_entries():
    kernel = torch.zeros(2, 1, 1, 3, 3, dtype=F64)
    kernel[0, 0, 0, 1, 1], kernel[0, 0, 0, 1, 2] = 0.5, 0.5
    kernel[1, 0, 0, 2, 1] = 1.0
    log_b = torch.softmax(torch.randn(1, 9, dtype=F64), -1).view(1, 1, 3, 3).log().requires_grad_()
    w = torch.tensor([[0.6, 0.4]], dtype=F64, requires_grad=True)

    def f(lb, ker, wt):  # gradcheck perturbs the zeros too: keep them >= 0
        return ap.grid_log_predict(lb, ker.abs(), wt.abs())

    assert torch.autograd.gradcheck(f, (log_b, kernel.requires_grad_(), w))


# --------------------------------------------------------------------------- A2: negative weights
def test_negative_soft_action_weights_are_rejected_by_the_linear_filter():
    T = ap.TabularTransition.from_matrix(_matrix())
    b = torch.tensor([[0.5, 0.5]], dtype=F64)
    bad = torch.tensor([[1.5, -0.5]], dtype=F64)
    with pytest.raises(ValueError, match="action must be non-negative"):
        ap.histogram_step(b, T, bad, torch.ones(1, 2, dtype=F64))
    with pytest.raises(ValueError, match="actions must be non-negative"):
        ap.histogram_filter(b, T, bad[None], torch.ones(1, 1, 2, dtype=F64))
    grid = ap.GridTransition.from_kernel(torch.full((2, 1, 1, 3, 3), 1 / 9, dtype=F64))
    with pytest.raises(ValueError, match="action must be non-negative"):
        ap.HistogramFilter(grid)(torch.full((1, 1, 3, 3), 1 / 9, dtype=F64), bad, torch.ones(1, 1, 3, 3, dtype=F64))


# --------------------------------------------------------------------------- A3: hold_blocked
def test_hold_blocked_checks_its_mask():
    values = torch.zeros(2, 4)
    with pytest.raises(ValueError, match=r"blocked must have shape \(B, s0\) = \(2, 4\), got \(1, 4\)"):
        ap.hold_blocked(values, torch.zeros(1, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="blocked must have shape"):
        ap.hold_blocked(values, torch.zeros(2, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="blocked must be a bool tensor"):
        ap.hold_blocked(values, torch.zeros(2, 4))
    with pytest.raises(ValueError, match="blocked must be a torch.Tensor"):
        ap.hold_blocked(values, [[True]])


# --------------------------------------------------------------------------- A4: empty batch
def test_empty_batch_everywhere():
    grid = ap.GridTransition.from_kernel(torch.full((2, 1, 1, 3, 3), 1 / 9, dtype=F64))
    tab = ap.TabularTransition.from_matrix(_matrix())
    b, z = torch.zeros(0, 1, 4, 4, dtype=F64), torch.zeros(0, 1, 4, 4, dtype=F64)
    a = torch.zeros(0, dtype=torch.int64)
    assert ap.histogram_update(b, z).shape == (0, 1, 4, 4)
    assert ap.log_histogram_update(b, z).shape == (0, 1, 4, 4)
    assert ap.histogram_step(b, grid, a, z).shape == (0, 1, 4, 4)
    assert ap.log_histogram_step(b, grid, a, z).shape == (0, 1, 4, 4)
    seq_a, seq_z = torch.zeros(3, 0, dtype=torch.int64), torch.zeros(3, 0, 1, 4, 4, dtype=F64)
    assert ap.histogram_filter(b, grid, seq_a, seq_z).shape == (3, 0, 1, 4, 4)
    assert ap.log_histogram_filter(b, grid, seq_a, seq_z).shape == (3, 0, 1, 4, 4)
    tb, tz = torch.zeros(0, 2, dtype=F64), torch.zeros(3, 0, 2, dtype=F64)
    assert ap.histogram_filter(tb, tab, seq_a, tz).shape == (3, 0, 2)
    assert ap.log_histogram_filter(tb, tab, seq_a, tz).shape == (3, 0, 2)
    assert ap.belief_readout(b, torch.zeros(0, 2, 1, 4, 4, dtype=F64)).shape == (0, 2)


# --------------------------------------------------------------------------- A5: mapping
def test_log_odds_update_with_infinite_logits():
    offsets = torch.tensor([[[0, 1]]])
    belief = torch.zeros(1, 1, 3, 3)
    belief[0, 0, 1, 1] = 1.0
    sure = torch.logit(torch.tensor([[1.0]]))  # +inf
    with pytest.raises(ValueError, match="logits.*evidence_limit"):
        ap.log_odds_update(torch.zeros(1, 3, 3), belief, sure, offsets)
    out = ap.log_odds_update(torch.zeros(1, 3, 3), belief, sure, offsets, evidence_limit=4.0)
    assert not out.isnan().any()
    assert out[0, 1, 2] == 4.0 and out.sum() == 4.0


def test_belief_scatter_rejects_nan_values_and_negative_beliefs():
    offsets = torch.tensor([[[0, 1]]])
    belief = torch.full((1, 1, 2, 2), 0.25)
    with pytest.raises(ValueError, match="values must be finite"):
        ap.belief_scatter(belief, torch.tensor([[math.nan]]), offsets)
    with pytest.raises(ValueError, match="belief must be non-negative"):
        ap.belief_scatter(-belief, torch.ones(1, 1), offsets)


def test_off_grid_offsets_allocate_nothing_extra():
    offsets = torch.tensor([[[4000, 0], [0, 1]]])
    belief = torch.zeros(1, 1, 3, 3)
    belief[0, 0, 1, 1] = 1.0
    seen: list[int] = []

    class Count(torch.overrides.TorchFunctionMode):
        def __torch_function__(self, func, types, args=(), kwargs=None):
            out = func(*args, **(kwargs or {}))
            if isinstance(out, torch.Tensor):
                seen.append(out.numel())
            return out

    with Count():
        out = ap.belief_scatter(belief, torch.ones(1, 2), offsets)
    assert max(seen) <= 9  # no padded (2r + 3)^2 canvas
    assert out[0].tolist() == [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]


# --------------------------------------------------------------------------- A6: overflow
def test_histogram_update_with_huge_likelihoods_normalises():
    out = ap.histogram_update(torch.tensor([[1.0, 1.0, 0.5]]), torch.tensor([[2e38, 2e38, 1e38]]))
    torch.testing.assert_close(out, torch.tensor([[4 / 9, 4 / 9, 1 / 9]]))


def test_value_iteration_raises_before_overflowing():
    stay = ap.TabularTransition.from_matrix(torch.eye(3).expand(2, 3, 3).clone())
    reward = torch.full((1, 2, 3), 1e36)
    with pytest.raises(ValueError, match="reward is too large"):
        ap.value_iteration(reward, stay, gamma=0.999, num_iterations=1000)
    with ap.validation(False):  # what the check prevents: inf, then NaN in the pull-back
        _, v = ap.value_iteration(reward, stay, gamma=0.999, num_iterations=1000)
    assert not torch.isfinite(v).any()
    ap.value_iteration(reward, stay, gamma=0.9, num_iterations=1000)  # 1e37 fits float32


# --------------------------------------------------------------------------- A7: implicit, no contraction
class _Inflated:
    """A user's transition whose rows sum to 1.2 (not a contraction for gamma = 0.95)."""

    def __init__(self, matrix):
        self.inner = ap.TabularTransition.from_matrix(matrix)
        self.num_actions, self.state_shape = matrix.shape[0], (matrix.shape[-1],)

    def expectation(self, values):
        return 1.2 * self.inner.expectation(values)


def test_implicit_backward_warns_when_the_update_does_not_contract():
    matrix = torch.softmax(torch.randn(2, 4, 4, dtype=F64, generator=torch.Generator().manual_seed(0)), -1)
    reward = torch.randn(1, 2, 4, dtype=F64, requires_grad=True)
    with pytest.warns(RuntimeWarning, match="does not contract"):
        ap.value_iteration(reward, _Inflated(matrix), gamma=0.95, num_iterations=20, backward="implicit")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for k in (3, 4, 30):
            ap.value_iteration(reward, ap.TabularTransition.from_matrix(matrix), gamma=0.95, num_iterations=k,
                               backward="implicit")[1].sum().backward()


# --------------------------------------------------------------------------- A8: implicit and V0
@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_implicit_initial_values_gradient_is_as_documented(k):
    matrix = torch.softmax(torch.randn(2, 3, 3, dtype=F64, generator=torch.Generator().manual_seed(1)), -1)
    v0 = torch.randn(1, 3, dtype=F64, requires_grad=True)
    reward = torch.randn(1, 2, 3, dtype=F64, requires_grad=True)
    _, v = ap.value_iteration(reward, ap.TabularTransition.from_matrix(matrix), gamma=0.9, num_iterations=k,
                              initial_values=v0, backward="implicit")
    v.sum().backward()
    if k <= 2:  # the implicit backward is the unrolled one
        assert v0.grad is not None and v0.grad.abs().sum() > 0
    else:
        assert v0.grad is None or not v0.grad.any()


# --------------------------------------------------------------------------- numpy scalars
def test_numpy_scalars_are_accepted():
    grid = ap.GridTransition(2, 1)
    reward = torch.randn(1, 2, 1, 3, 3)
    ref = ap.value_iteration(reward, grid, gamma=0.5, num_iterations=3)[1]
    got = ap.value_iteration(reward, grid, gamma=np.float32(0.5), num_iterations=np.int64(3))[1]
    torch.testing.assert_close(got, ref)
    assert ap.ValueIteration(grid, gamma=np.float64(0.5), num_iterations=np.int32(3)).num_iterations == 3
    with pytest.raises(TypeError, match="num_iterations must be an int"):
        ap.value_iteration(reward, grid, gamma=0.5, num_iterations=np.float64(3.0))
