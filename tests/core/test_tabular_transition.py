"""TabularTransition and the tabular_* functions against numpy matrix products."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given

import algoprior as ap

from ._reference import dense_expectation, dense_predict_all
from ._strategies import make_tabular_problem, tabular_problems


def _problem(seed=0, *, batched=False, B=2, A=3, S=5):
    return make_tabular_problem(seed, batch=B, num_actions=A, num_states=S, batched=batched)


def _transition(p, dtype=torch.float64, device=None):
    return ap.TabularTransition.from_matrix(p.t("matrix", dtype, device))


class TestSmoke:
    def test_learned_module_rows_are_distributions(self):
        module = ap.TabularTransition(num_actions=3, num_states=4)
        assert module.num_actions == 3 and tuple(module.state_shape) == (4,)
        params = [q for q in module.parameters() if q.requires_grad]
        assert len(params) == 1 and params[0].shape == (3, 4, 4)
        with torch.no_grad():
            params[0].normal_()
        belief = torch.full((2, 4), 0.25)
        out = module.predict_all(belief)
        assert out.shape == (2, 3, 4)
        torch.testing.assert_close(out.sum(-1), torch.ones(2, 3))
        # the matrix is the row softmax of the logits
        expected = dense_predict_all(
            belief.double().numpy(),
            np.broadcast_to(torch.softmax(params[0].detach().double(), -1).numpy(), (2, 3, 4, 4)),
        )
        torch.testing.assert_close(out.double(), torch.as_tensor(expected), rtol=1e-5, atol=1e-6)

    @pytest.mark.parametrize("batched", [False, True])
    def test_cardinality(self, batched, dtype, device):
        p = _problem(batched=batched)
        module = _transition(p, dtype, device)
        B, A, S = p.batch, p.num_actions, p.num_states
        assert module.predict(p.t("belief", dtype, device), p.t("action", device=device)).shape == (B, S)
        assert module.predict_all(p.t("belief", dtype, device)).shape == (B, A, S)
        out = module.expectation(p.t("values", dtype, device))
        assert out.shape == (B, A, S) and out.dtype == dtype
        assert module.log_predict_all(p.t("belief", dtype, device).log()).shape == (B, A, S)


@given(p=tabular_problems())
def test_predict_and_expectation_match_numpy(p, assert_close):
    T = p.dense()
    module = _transition(p)
    expected_all = dense_predict_all(p.belief, T)
    assert_close(module.predict_all(p.t("belief")), expected_all)
    assert_close(module.predict(p.t("belief"), p.t("action")), expected_all[np.arange(p.batch), p.action])
    assert_close(
        module.predict(p.t("belief"), p.t("action_weights")),
        np.einsum("ba,bas->bs", p.action_weights, expected_all),
    )
    assert_close(module.expectation(p.t("values")), dense_expectation(p.values, T))


@given(p=tabular_problems())
def test_predict_conserves_mass_and_is_adjoint(p, assert_close):
    module = _transition(p)
    b, V = p.t("belief"), p.t("values")
    out = module.predict_all(b)
    assert (out >= 0).all()
    assert_close(out.sum(-1), torch.ones(p.batch, p.num_actions, dtype=torch.float64))
    lhs = (out * V.unsqueeze(1)).sum(-1)
    rhs = (b.unsqueeze(1) * module.expectation(V)).sum(-1)
    assert_close(lhs, rhs)


@given(p=tabular_problems(sparsity=0.5))
def test_log_predict_matches_log_of_predict(p, assert_close):
    module = _transition(p)
    expected = dense_predict_all(p.belief, p.dense())
    got = module.log_predict_all(p.t("belief").log()).numpy()
    assert not np.isnan(got).any()
    clear = expected > 1e-12
    with np.errstate(divide="ignore"):
        assert_close(torch.as_tensor(got[clear]), np.log(expected[clear]))
    assert (got[expected == 0] < -20).all()
    assert_close(
        module.log_predict(p.t("belief").log(), p.t("action")),
        torch.as_tensor(got[np.arange(p.batch), p.action]),
    )


@pytest.mark.parametrize("batched", [False, True])
def test_module_equals_functional(batched, dtype, device, assert_close):
    p = _problem(1, batched=batched)
    matrix, b, V = p.t("matrix", dtype, device), p.t("belief", dtype, device), p.t("values", dtype, device)
    module = ap.TabularTransition.from_matrix(matrix)
    assert_close(module.predict(b, p.t("action", device=device)), ap.tabular_predict(b, matrix, p.t("action", device=device)))
    assert_close(module.predict_all(b), ap.tabular_predict_all(b, matrix))
    assert_close(module.expectation(V), ap.tabular_expectation(V, matrix))


def test_gradcheck():
    p = _problem(2, batched=True, S=4)
    logits = torch.randn(p.matrix.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    belief = p.t("belief").requires_grad_()
    values = p.t("values").requires_grad_()
    weights = p.t("action_weights").requires_grad_()
    action = p.t("action")
    logits.requires_grad_()
    assert torch.autograd.gradcheck(lambda b, lg: ap.tabular_predict(b, lg.softmax(-1), action), (belief, logits))
    assert torch.autograd.gradcheck(lambda b, lg, w: ap.tabular_predict(b, lg.softmax(-1), w), (belief, logits, weights))
    assert torch.autograd.gradcheck(lambda v, lg: ap.tabular_expectation(v, lg.softmax(-1)), (values, logits))
    log_b = p.t("belief").log().requires_grad_()
    assert torch.autograd.gradcheck(lambda lb: _transition(p).log_predict_all(lb), (log_b,))


class TestBadInput:
    def setup_method(self):
        self.p = _problem(3)
        self.matrix = self.p.t("matrix")
        self.belief = self.p.t("belief")
        self.action = self.p.t("action")

    def test_matrix_wrong_rank_or_not_square(self):
        with pytest.raises(ValueError, match="matrix"):
            ap.TabularTransition.from_matrix(self.matrix[0])
        with pytest.raises(ValueError, match="matrix"):
            ap.TabularTransition.from_matrix(torch.ones(2, 3, 4, dtype=torch.float64) / 4)

    def test_matrix_rows_not_normalised(self):
        with pytest.raises(ValueError, match="matrix"):
            ap.TabularTransition.from_matrix(self.matrix * 1.5)
        with pytest.raises(ValueError, match="matrix"):
            ap.tabular_predict(self.belief, self.matrix * 1.5, self.action)

    def test_matrix_negative_or_nan(self):
        bad = self.matrix.clone()
        bad[0, 0, 0] += 0.5
        bad[0, 0, 1] -= 0.5
        assert (bad < 0).any()
        with pytest.raises(ValueError, match="matrix"):
            ap.TabularTransition.from_matrix(bad)
        bad = self.matrix.clone()
        bad[0, 0, 0] = float("nan")
        with pytest.raises(ValueError, match="matrix"):
            ap.TabularTransition.from_matrix(bad)

    def test_belief_shape_mismatch(self):
        with pytest.raises(ValueError, match="belief"):
            ap.tabular_predict(self.belief[:, :-1], self.matrix, self.action)
        with pytest.raises(ValueError, match="belief"):
            ap.tabular_predict(self.belief[0], self.matrix, self.action)

    def test_belief_negative(self):
        bad = self.belief.clone()
        bad[0, 0] = -1.0
        with pytest.raises(ValueError, match="belief"):
            ap.tabular_predict(bad, self.matrix, self.action)

    def test_batched_matrix_batch_mismatch(self):
        p = _problem(4, batched=True, B=2)
        with pytest.raises(ValueError, match="belief|matrix|batch"):
            ap.tabular_predict(p.t("belief")[:1], p.t("matrix"), p.t("action")[:1])

    def test_values_shape_mismatch(self):
        with pytest.raises(ValueError, match="values"):
            ap.tabular_expectation(torch.zeros(2, 4, dtype=torch.float64), self.matrix)

    def test_float_action_wrong_shape(self):
        with pytest.raises(ValueError, match="action"):
            ap.tabular_predict(self.belief, self.matrix, torch.full((2, 4), 0.25, dtype=torch.float64))
        with pytest.raises(ValueError, match="action"):
            ap.tabular_predict(self.belief, self.matrix, torch.zeros(2, dtype=torch.float64))

    def test_learned_module_bad_sizes(self):
        with pytest.raises(ValueError, match="num_states"):
            ap.TabularTransition(num_actions=2, num_states=0)
        with pytest.raises(ValueError, match="num_actions"):
            ap.TabularTransition(num_actions=0, num_states=3)


@pytest.mark.parametrize("num_actions", [1, 3])
def test_gradcheck_int64_predict_of_a_shared_matrix(num_actions):
    """int64 actions multiply only the chosen matrix (``index_select``, or one plain product for a
    single action), through the functional form and the learned module."""
    g = torch.Generator().manual_seed(1)
    logits = torch.randn(num_actions, 4, 4, dtype=torch.float64, generator=g).requires_grad_()
    belief = torch.rand(3, 4, dtype=torch.float64, generator=g).requires_grad_()
    action = torch.randint(0, num_actions, (3,), generator=g)
    assert torch.autograd.gradcheck(lambda b, lg: ap.tabular_predict(b, lg.softmax(-1), action), (belief, logits))
    module = ap.TabularTransition.from_logits(logits.detach())
    out = module.predict(belief, action)
    expected = torch.einsum("bs,bst->bt", belief, module.matrix[action])
    torch.testing.assert_close(out, expected, rtol=1e-12, atol=1e-14)
    assert torch.autograd.gradcheck(lambda b: module.predict(b, action), (belief,))
