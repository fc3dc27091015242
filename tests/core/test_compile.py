"""torch.compile gives the eager results (opt in: ALGOPRIOR_TEST_COMPILE=1; slow to compile)."""

from __future__ import annotations

import pytest
import torch

import algoprior as ap

from ._strategies import make_grid_problem

pytestmark = pytest.mark.compile


def _problem():
    return make_grid_problem(0, batch=2, num_actions=3, num_orientations=2, grid=(4, 5), kernel_size=3,
                             boundary="zero", spatial=False)


@pytest.fixture(autouse=True)
def _fresh_dynamo():
    torch._dynamo.reset()
    yield
    torch._dynamo.reset()


@pytest.mark.parametrize("boundary", ["zero", "wrap"])
def test_compiled_filter_step(boundary, assert_close):
    p = _problem()
    transition = ap.GridTransition.from_kernel(p.t("kernel", torch.float32), boundary=boundary)
    module = ap.HistogramFilter(transition)
    args = (p.t("belief", torch.float32), p.t("action"), p.t("likelihood", torch.float32))
    compiled = torch.compile(module, fullgraph=False)
    assert_close(compiled(*args), module(*args))


@pytest.mark.parametrize("backward", ["unrolled", "checkpoint"])
def test_compiled_qmdp_layer(backward, assert_close):
    p = _problem()
    layer = ap.QMDPLayer(ap.GridTransition.from_kernel(p.t("kernel", torch.float32)), gamma=0.9,
                         num_iterations=5, backward=backward)
    reward = p.t("reward", torch.float32)
    belief = p.t("belief", torch.float32)
    compiled = torch.compile(layer)
    assert_close(compiled(reward, belief), layer(reward, belief), rtol=1e-5, atol=1e-5)


def test_compiled_gradients(assert_close):
    p = _problem()
    transition = ap.GridTransition(num_actions=3, num_orientations=2, kernel_size=3)
    layer = ap.QMDPLayer(transition, gamma=0.9, num_iterations=4)
    reward = p.t("reward", torch.float32)
    belief = p.t("belief", torch.float32)

    layer(reward, belief).square().sum().backward()
    eager = [q.grad.clone() for q in layer.parameters()]
    layer.zero_grad()
    torch.compile(layer)(reward, belief).square().sum().backward()
    for q, g in zip(layer.parameters(), eager):
        assert_close(q.grad, g, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("backward", ["unrolled", "checkpoint", "implicit"])
def test_compiled_value_iteration_gradients_in_every_backward_mode(backward, assert_close):
    """Learned kernel (unrolled: the hand-written _ConvValueIteration); implicit's adjoint solve runs eagerly."""
    p = _problem()
    torch.manual_seed(0)
    transition = ap.GridTransition(num_actions=3, num_orientations=2, kernel_size=3)
    vi = ap.ValueIteration(transition, gamma=0.9, num_iterations=5, backward=backward)
    reward = p.t("reward", torch.float32).requires_grad_()

    def grads(fn):
        reward.grad, transition.logits.grad = None, None
        q, v = fn(reward)
        (q.square().sum() + v.sum()).backward()
        return q.detach(), reward.grad.clone(), transition.logits.grad.clone()

    eager, compiled = grads(vi), grads(torch.compile(vi))
    for got, want in zip(compiled, eager):
        assert_close(got, want, rtol=1e-4, atol=1e-5)


def test_compiled_log_filter_step_with_gradients(assert_close):
    """Compiled, the log-space push-forward takes the per-target shifted matmul (no data-dependent fallback)."""
    p = _problem()
    transition = ap.GridTransition(num_actions=3, num_orientations=2, kernel_size=3)
    module = ap.HistogramFilter(transition, log_space=True, zero_mass="uniform")
    log_b = p.t("belief", torch.float32).log().requires_grad_()
    log_z = p.t("likelihood", torch.float32).log()

    def run(fn):
        log_b.grad, transition.logits.grad = None, None
        out = fn(log_b, p.t("action"), log_z)
        torch.where(torch.isfinite(out), out, 0).sum().backward()
        return out.detach(), log_b.grad.clone(), transition.logits.grad.clone()

    for got, want in zip(run(torch.compile(module)), run(module)):
        assert_close(got, want, rtol=1e-4, atol=1e-5)
