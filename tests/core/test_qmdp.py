"""Belief readout (paper eq. 5) and QMDPLayer = value iteration + readout, against a dense reference."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

import algoprior as ap

from ._reference import batch_grid_matrix, dense_readout, dense_value_iteration
from ._strategies import grid_problems, make_grid_problem, make_tabular_problem, seeds, tabular_problems

BACKWARDS = ["unrolled", "checkpoint", "implicit"]


def _grid_problem(seed=0, *, boundary="zero", spatial=False, B=2, A=3, L=2, grid=(3, 4)):
    return make_grid_problem(
        seed, batch=B, num_actions=A, num_orientations=L, grid=grid, kernel_size=3, boundary=boundary, spatial=spatial
    )


@given(p=grid_problems())
def test_readout_matches_dense_reference(p, assert_close):
    out = ap.belief_readout(p.t("belief"), p.t("reward"))
    assert out.shape == (p.batch, p.num_actions)
    expected = dense_readout(p.belief.reshape(p.batch, -1), p.reward.reshape(p.batch, p.num_actions, -1))
    assert_close(out, expected)


@given(p=tabular_problems())
def test_tabular_readout_matches_dense_reference(p, assert_close):
    assert_close(ap.belief_readout(p.t("belief"), p.t("reward")), dense_readout(p.belief, p.reward))


@given(p=grid_problems(), seed=seeds)
def test_readout_of_one_hot_belief_is_q_of_that_state(p, seed):
    rng = np.random.default_rng(seed)
    states = rng.integers(0, p.num_states, size=p.batch)
    belief = torch.zeros(p.batch, p.num_states, dtype=torch.float64)
    belief[torch.arange(p.batch), torch.as_tensor(states)] = 1.0
    q = p.t("reward")
    out = ap.belief_readout(belief.reshape(p.batch, *p.state_shape), q)
    expected = q.reshape(p.batch, p.num_actions, -1)[torch.arange(p.batch), :, torch.as_tensor(states)]
    assert torch.equal(out, expected) or torch.allclose(out, expected, rtol=0, atol=1e-15)


@given(p=grid_problems(max_side=4), gamma=st.floats(0.0, 0.95), K=st.integers(1, 5))
def test_qmdp_layer_matches_dense_reference(p, gamma, K, assert_close):
    T = batch_grid_matrix(p.kernel, p.batch, p.grid, p.boundary)
    Q_ref, _ = dense_value_iteration(p.reward.reshape(p.batch, p.num_actions, -1), T, gamma, K)
    expected = dense_readout(p.belief.reshape(p.batch, -1), Q_ref)
    layer = ap.QMDPLayer(ap.GridTransition.from_kernel(p.t("kernel"), boundary=p.boundary), gamma=gamma, num_iterations=K)
    assert_close(layer(p.t("reward"), p.t("belief")), expected)
    q_values = layer.plan(p.t("reward"))
    assert_close(q_values.reshape(p.batch, p.num_actions, -1), Q_ref)
    assert_close(layer.readout(p.t("belief"), q_values), expected)


@pytest.mark.parametrize("backward", BACKWARDS)
def test_module_equals_functional(backward, dtype, device, assert_close):
    p = _grid_problem(1)
    transition = ap.GridTransition.from_kernel(p.t("kernel", dtype, device))
    layer = ap.QMDPLayer(transition, gamma=0.7, num_iterations=6, backward=backward)
    reward, belief, v0 = p.t("reward", dtype, device), p.t("belief", dtype, device), p.t("values", dtype, device)
    q, _ = ap.value_iteration(reward, transition, gamma=0.7, num_iterations=6, backward=backward)
    plan = layer.plan(reward)
    assert plan.dtype == dtype
    assert_close(plan, q)
    assert_close(layer.readout(belief, plan), ap.belief_readout(belief, q))
    assert_close(layer(reward, belief), ap.belief_readout(belief, q))
    q0, _ = ap.value_iteration(reward, transition, gamma=0.7, num_iterations=6, initial_values=v0, backward=backward)
    assert_close(layer.plan(reward, initial_values=v0), q0)


def test_plan_once_read_out_many_beliefs(assert_close):
    """Plans are reusable across steps: reading out a sequence of beliefs = one readout each."""
    p = make_tabular_problem(2, batch=2, num_actions=3, num_states=5, batched=False)
    layer = ap.QMDPLayer(ap.TabularTransition.from_matrix(p.t("matrix")), gamma=0.9, num_iterations=10)
    plan = layer.plan(p.t("reward"))
    gen = torch.Generator().manual_seed(2)
    for _ in range(3):
        belief = torch.softmax(torch.randn(2, 5, dtype=torch.float64, generator=gen), -1)
        assert_close(layer.readout(belief, plan), layer(p.t("reward"), belief))


def test_gradcheck_readout():
    gen = torch.Generator().manual_seed(3)
    belief = torch.softmax(torch.randn(2, 2, 3, 3, dtype=torch.float64, generator=gen).flatten(1), -1)
    belief = belief.reshape(2, 2, 3, 3).requires_grad_()
    q = torch.randn(2, 3, 2, 3, 3, dtype=torch.float64, generator=gen, requires_grad=True)
    assert torch.autograd.gradcheck(ap.belief_readout, (belief, q))


@pytest.mark.parametrize("backward", BACKWARDS)
def test_gradcheck_qmdp_layer(backward):
    p = _grid_problem(4, B=1, A=2, L=1, grid=(3, 3))
    logits = torch.randn(p.kernel.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(4), requires_grad=True)
    reward = p.t("reward").requires_grad_()
    belief = p.t("belief").requires_grad_()
    gamma, K = (0.5, 60) if backward == "implicit" else (0.9, 4)

    def f(r, b, lg):
        kernel = torch.softmax(lg.flatten(-3), -1).reshape(lg.shape)
        layer = ap.QMDPLayer(ap.GridTransition.from_kernel(kernel), gamma=gamma, num_iterations=K, backward=backward)
        return layer(r, b)

    assert torch.autograd.gradcheck(f, (reward, belief, logits))


def test_float32_and_float64():
    p = _grid_problem(5)
    out = {}
    for dt in (torch.float32, torch.float64):
        layer = ap.QMDPLayer(ap.GridTransition.from_kernel(p.t("kernel", dt)), gamma=0.9, num_iterations=10)
        out[dt] = layer(p.t("reward", dt), p.t("belief", dt))
        assert out[dt].dtype == dt
    torch.testing.assert_close(out[torch.float32].double(), out[torch.float64], rtol=1e-5, atol=1e-5)


class TestBadInput:
    def setup_method(self):
        self.p = _grid_problem(6)
        self.belief = self.p.t("belief")
        self.q = self.p.t("reward")

    def test_belief_and_q_values_mismatch(self):
        with pytest.raises(ValueError, match="belief|q_values"):
            ap.belief_readout(self.belief[..., :-1], self.q)
        with pytest.raises(ValueError, match="belief|q_values"):
            ap.belief_readout(self.belief[:1], self.q)  # would broadcast over the batch
        with pytest.raises(ValueError, match="q_values"):
            ap.belief_readout(self.belief, self.q[:, 0])

    def test_belief_negative_or_nan(self):
        bad = self.belief.clone()
        bad[0, 0, 0, 0] = float("nan")
        with pytest.raises(ValueError, match="belief"):
            ap.belief_readout(bad, self.q)
        bad[0, 0, 0, 0] = -1.0
        with pytest.raises(ValueError, match="belief"):
            ap.belief_readout(bad, self.q)

    def test_layer_checks_gamma_and_iterations(self):
        transition = ap.GridTransition.from_kernel(self.p.t("kernel"))
        with pytest.raises(ValueError, match="gamma"):
            ap.QMDPLayer(transition, gamma=1.5, num_iterations=3)
        with pytest.raises(ValueError, match="num_iterations"):
            ap.QMDPLayer(transition, gamma=0.5, num_iterations=0)

    def test_layer_reward_shape(self):
        layer = ap.QMDPLayer(ap.GridTransition.from_kernel(self.p.t("kernel")), gamma=0.5, num_iterations=3)
        with pytest.raises(ValueError, match="reward"):
            layer.plan(self.q[:, :-1])
