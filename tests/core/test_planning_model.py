"""Planning-only models (VIN's features): signed kernels, gamma = 1, V_0 = max_a R, learned-kernel initialisation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

import algoprior as ap

from ._reference import batch_grid_matrix, dense_expectation, dense_value_iteration
from ._strategies import boundaries, seeds

BACKWARDS = ["unrolled", "checkpoint", "implicit"]


def _signed_problem(seed, *, B=2, A=3, L=1, grid=(4, 5), k=3):
    rng = np.random.default_rng(seed)
    weight = rng.normal(size=(A, L, L, k, k)) * 0.3
    reward = rng.normal(size=(B, A, L) + grid)
    return weight, reward


@given(seed=seeds, boundary=boundaries, L=st.integers(1, 2), k=st.integers(1, 4),
       m=st.integers(1, 5), n=st.integers(1, 5))
def test_signed_expectation_matches_the_dense_matrix(seed, boundary, L, k, m, n, assert_close):
    weight, _ = _signed_problem(seed, L=L, k=k, grid=(m, n))
    values = np.random.default_rng(seed + 1).normal(size=(2, L * m * n))
    T = batch_grid_matrix(weight, 2, (m, n), boundary)  # any weights: the matrix is linear in them
    model = ap.SignedGridKernel.from_weight(torch.as_tensor(weight), boundary=boundary)
    out = model.expectation(torch.as_tensor(values).reshape(2, L, m, n))
    assert_close(out.reshape(2, weight.shape[0], -1), dense_expectation(values, T))


@given(seed=seeds, gamma=st.sampled_from([0.0, 0.5, 1.0]), K=st.integers(1, 7), boundary=boundaries,
       start=st.sampled_from(["zeros", "max_reward"]))
def test_signed_value_iteration_matches_the_dense_reference(seed, gamma, K, boundary, start, assert_close):
    weight, reward = _signed_problem(seed)
    B, A = reward.shape[:2]
    T = batch_grid_matrix(weight, B, reward.shape[-2:], boundary)
    R = reward.reshape(B, A, -1)
    V0 = R.max(axis=1) if start == "max_reward" else None
    Q_ref, V_ref = dense_value_iteration(R, T, gamma, K, V0)
    model = ap.SignedGridKernel.from_weight(torch.as_tensor(weight), boundary=boundary)
    q, v = ap.value_iteration(torch.as_tensor(reward), model, gamma=gamma, num_iterations=K,
                              initial_values=None if start == "zeros" else "max_reward")
    assert_close(q.reshape(B, A, -1), Q_ref)
    assert_close(v.reshape(B, -1), V_ref)


def test_max_reward_start_is_one_iteration_from_zero(assert_close):
    # With gamma = 1, V_1 from zeros is max_a R, so VIN's K steps are K + 1 steps from V_0 = 0.
    weight, reward = _signed_problem(3)
    model = ap.SignedGridKernel.from_weight(torch.as_tensor(weight))
    reward = torch.as_tensor(reward)
    q_vin, v_vin = ap.value_iteration(reward, model, gamma=1.0, num_iterations=5, initial_values="max_reward")
    q_zero, v_zero = ap.value_iteration(reward, model, gamma=1.0, num_iterations=6)
    assert_close(q_vin, q_zero)
    assert_close(v_vin, v_zero)


@pytest.mark.parametrize("backward", BACKWARDS)
@pytest.mark.parametrize("boundary", ["zero", "wrap"])
def test_signed_value_iteration_gradcheck(backward, boundary):
    weight, reward = _signed_problem(7, B=1, A=2, grid=(3, 3))
    weight = torch.as_tensor(weight).requires_grad_(True)
    reward = torch.as_tensor(reward).requires_grad_(True)

    def run(w, r):
        model = ap.SignedGridKernel.from_weight(w, boundary=boundary, learnable=False)
        q, v = ap.value_iteration(r, model, gamma=1.0, num_iterations=4, initial_values="max_reward",
                                  backward=backward)
        return q, v

    if backward == "implicit":  # its gradient is the unrolled one only at convergence: the same forward
        model = ap.SignedGridKernel.from_weight(weight, boundary=boundary)
        implicit = ap.value_iteration(reward, model, gamma=1.0, num_iterations=4, initial_values="max_reward",
                                      backward="implicit")
        unrolled = run(weight, reward)
        assert all(torch.equal(a, b) for a, b in zip(implicit, unrolled))
        return
    assert torch.autograd.gradcheck(run, (weight, reward), eps=1e-6, atol=1e-6)


def test_signed_kernel_parameters_get_the_unrolled_gradient(assert_close):
    # The fused solver (hand-written backward) and plain autograd through the pull-back agree.
    weight, reward = _signed_problem(11, grid=(6, 6))
    grads = []
    for fused in (True, False):
        model = ap.SignedGridKernel.from_weight(torch.as_tensor(weight))
        if not fused:
            model._conv_weight = lambda scale: None  # the generic path
        r = torch.as_tensor(reward).requires_grad_(True)
        q, v = ap.value_iteration(r, model, gamma=1.0, num_iterations=6, initial_values="max_reward")
        (q.square().sum() + v.sum()).backward()
        grads.append((model.weight.grad.clone(), r.grad.clone()))
    assert_close(grads[0][0], grads[1][0])
    assert_close(grads[0][1], grads[1][1])


class TestSignedGridKernel:
    def test_defaults_and_init(self):
        torch.manual_seed(0)
        model = ap.SignedGridKernel(num_actions=10)
        assert model.weight.shape == (10, 1, 1, 3, 3) and model.state_shape == (1, None, None)
        assert isinstance(model, ap.PlanningModel) and not isinstance(model, ap.Transition)
        w = model.weight.detach()
        assert float(w.abs().max()) <= 1 / 3 and float(w.min()) < 0  # conv2d's bound
        assert "learned" in repr(model)

    def test_from_weight_copies_or_wraps(self):
        w = torch.randn(2, 1, 1, 3, 3, requires_grad=True)
        learned = ap.SignedGridKernel.from_weight(w)
        assert isinstance(learned.weight, torch.nn.Parameter) and learned.weight.data_ptr() != w.data_ptr()
        fixed = ap.SignedGridKernel.from_weight(w * 2, learnable=False)
        fixed.expectation(torch.ones(1, 1, 3, 3)).sum().backward()
        assert w.grad is not None and "fixed" in repr(fixed)

    @pytest.mark.parametrize("bad, match", [
        (torch.zeros(2, 1, 3, 3), "weight"),
        (torch.zeros(2, 1, 1, 3, 2), "weight"),
        (torch.full((2, 1, 1, 3, 3), float("nan")), "weight must be finite"),
        (torch.zeros(2, 1, 1, 3, 3, dtype=torch.int64), "weight"),
    ])
    def test_bad_weight(self, bad, match):
        with pytest.raises((ValueError, TypeError), match=match):
            ap.SignedGridKernel.from_weight(bad)

    def test_bad_values_and_arguments(self):
        model = ap.SignedGridKernel(num_actions=2, num_orientations=2)
        with pytest.raises(ValueError, match="values"):
            model.expectation(torch.zeros(1, 1, 3, 3))
        with pytest.raises(ValueError, match="boundary"):
            ap.SignedGridKernel(num_actions=2, boundary="reflect")
        with pytest.raises(ValueError, match="num_actions"):
            ap.SignedGridKernel(num_actions=0)


class TestGammaOneAndInitialValues:
    def test_gamma_one_is_the_undiscounted_sum(self):
        stay = ap.TabularTransition.from_matrix(torch.eye(2, dtype=torch.float64).unsqueeze(0))
        q, v = ap.value_iteration(torch.tensor([[[1.0, -2.0]]], dtype=torch.float64), stay, gamma=1.0,
                                  num_iterations=4)
        assert v.tolist() == [[4.0, -8.0]]
        assert ap.ValueIteration(stay, gamma=1, num_iterations=3).gamma == 1.0

    def test_bad_initial_values_string(self):
        stay = ap.TabularTransition.from_matrix(torch.eye(2).unsqueeze(0))
        with pytest.raises(ValueError, match="initial_values"):
            ap.value_iteration(torch.zeros(1, 1, 2), stay, gamma=0.5, num_iterations=2, initial_values="max")


class TestFromLogits:
    def test_grid_transition_starts_from_the_logits(self, assert_close):
        logits = torch.randn(3, 2, 2, 3, 3, dtype=torch.float64)
        model = ap.GridTransition.from_logits(logits, boundary="wrap")
        assert isinstance(model.logits, torch.nn.Parameter) and model.boundary == "wrap"
        assert_close(model.kernel, torch.softmax(logits.reshape(3, 2, -1), -1).reshape(logits.shape))
        logits.add_(1.0)  # a copy: the model does not follow the caller's tensor
        assert not torch.equal(model.logits.detach(), logits)

    def test_tabular_transition_starts_from_the_logits(self, assert_close):
        logits = torch.randn(2, 4, 4, dtype=torch.float64)
        model = ap.TabularTransition.from_logits(logits)
        assert_close(model.matrix, torch.softmax(logits, -1))

    @pytest.mark.parametrize("bad", [torch.zeros(3, 3), torch.full((1, 1, 1, 3, 3), float("inf"))])
    def test_bad_logits(self, bad):
        with pytest.raises(ValueError, match="logits"):
            ap.GridTransition.from_logits(bad)
        with pytest.raises(ValueError, match="logits"):
            ap.TabularTransition.from_logits(bad)
