"""Every public operation on each test device and dtype, against the same call on CPU in float64.

Run with ``--device cuda`` (or the default ``all``) on a machine with a GPU; on a CPU-only
machine the cuda cases are skipped. Forward values and gradients are compared.
"""

from __future__ import annotations

import pytest
import torch

import algoprior as ap

from ._strategies import make_grid_problem, make_tabular_problem

_TOL = {torch.float32: 1e-4, torch.float64: 1e-10}


def _grid(boundary="zero"):
    return make_grid_problem(3, batch=2, num_actions=3, num_orientations=2, grid=(4, 5), kernel_size=3,
                             boundary=boundary, spatial=False)


def _check(fn, inputs, device, dtype):
    """``fn`` on ``inputs`` moved to ``device``/``dtype`` equals ``fn`` on CPU float64, values and gradients."""
    def run(dev, dt):
        args = [x.to(device=dev, dtype=dt if x.is_floating_point() else x.dtype) if isinstance(x, torch.Tensor) else x
                for x in inputs]
        leaves = [a for a in args if isinstance(a, torch.Tensor) and a.is_floating_point()]
        for a in leaves:
            a.requires_grad_()
        outs = fn(*args)
        outs = outs if isinstance(outs, tuple) else (outs,)
        for o in outs:
            assert o.device.type == torch.device(dev).type
        loss = sum(torch.where(torch.isfinite(o), o, 0).sum() for o in outs)
        grads = torch.autograd.grad(loss, leaves, allow_unused=True)
        return [o.detach().cpu().double() for o in outs], [g.cpu().double() if g is not None else None for g in grads]

    got, got_g = run(device, dtype)
    want, want_g = run("cpu", torch.float64)
    tol = _TOL[dtype]
    for a, b in zip(got, want):
        torch.testing.assert_close(a, b, rtol=tol, atol=tol)
    for a, b in zip(got_g, want_g):
        if b is not None:
            torch.testing.assert_close(a, b, rtol=tol, atol=tol)


@pytest.mark.parametrize("boundary", ["zero", "wrap"])
def test_grid_operations(boundary, device, dtype):
    p = _grid(boundary)
    kernel, belief, values, act = p.t("kernel"), p.t("belief"), p.t("values"), p.t("action")
    _check(lambda b, k: ap.grid_predict(b, k, act.to(b.device), boundary=boundary), [belief, kernel], device, dtype)
    _check(lambda b, k: ap.grid_predict_all(b, k, boundary=boundary), [belief, kernel], device, dtype)
    _check(lambda v, k: ap.grid_expectation(v, k, boundary=boundary), [values, kernel], device, dtype)
    _check(lambda b, k: ap.grid_log_predict(b.log(), k, act.to(b.device), boundary=boundary), [belief, kernel], device, dtype)
    _check(lambda b, k, w: ap.grid_log_predict(b.log(), k, w, boundary=boundary),
           [belief, kernel, p.t("action_weights")], device, dtype)


def test_one_row_grid(device, dtype):
    gen = torch.Generator().manual_seed(0)
    kernel = torch.rand(2, 1, 1, 3, 3, dtype=torch.float64, generator=gen)
    kernel = kernel / kernel.sum((-3, -2, -1), keepdim=True)
    belief = torch.softmax(torch.randn(2, 9, dtype=torch.float64, generator=gen), -1).view(2, 1, 1, 9)
    act = torch.tensor([1, 0])
    for boundary in ("zero", "wrap"):
        _check(lambda b, k: ap.grid_predict(b, k, act.to(b.device), boundary=boundary), [belief, kernel], device, dtype)
        _check(lambda b, k: ap.grid_expectation(b, k, boundary=boundary), [belief, kernel], device, dtype)


def test_tabular_operations(device, dtype):
    p = make_tabular_problem(2, batch=2, num_actions=3, num_states=5, batched=False)
    matrix, belief, values, act = p.t("matrix"), p.t("belief"), p.t("values"), p.t("action")
    _check(lambda b, m: ap.tabular_predict(b, m, act.to(b.device)), [belief, matrix], device, dtype)
    _check(lambda v, m: ap.tabular_expectation(v, m), [values, matrix], device, dtype)
    _check(lambda b, m: ap.tabular_log_predict(b.log(), m, act.to(b.device)), [belief, matrix], device, dtype)


@pytest.mark.parametrize("log_space", [False, True])
def test_filter_step_and_sequence(log_space, device, dtype):
    p = _grid()
    act = p.t("action")
    lik = p.t("likelihood")

    def step(b, k, z):
        t = ap.GridTransition.from_kernel(k)
        if log_space:
            return ap.log_histogram_step(b.log(), t, act.to(b.device), z.log(), zero_mass="uniform")
        return ap.histogram_step(b, t, act.to(b.device), z, zero_mass="uniform")

    _check(step, [p.t("belief"), p.t("kernel"), lik], device, dtype)

    def sequence(b, k, z):
        t = ap.GridTransition.from_kernel(k)
        acts = act.to(b.device).expand(3, -1)
        zs = z.expand(3, *z.shape)
        run = ap.log_histogram_filter if log_space else ap.histogram_filter
        return run(b.log() if log_space else b, t, acts, zs.log() if log_space else zs, zero_mass="uniform")

    _check(sequence, [p.t("belief"), p.t("kernel"), lik], device, dtype)


@pytest.mark.parametrize("backward", ["unrolled", "checkpoint", "implicit"])
def test_value_iteration_and_readout(backward, device, dtype):
    p = _grid()

    def plan(r, k, b):
        q, v = ap.value_iteration(r, ap.GridTransition.from_kernel(k), gamma=0.9, num_iterations=6, backward=backward)
        return q, v, ap.belief_readout(b, q)

    _check(plan, [p.t("reward"), p.t("kernel"), p.t("belief")], device, dtype)


def test_soft_index_and_mapping(device, dtype):
    gen = torch.Generator().manual_seed(1)
    values = torch.randn(2, 3, 4, dtype=torch.float64, generator=gen)
    weights = torch.softmax(torch.randn(2, 3, dtype=torch.float64, generator=gen), -1)
    _check(lambda v, w: ap.soft_index(v, w, 1), [values, weights], device, dtype)
    belief = torch.softmax(torch.randn(1, 9, dtype=torch.float64, generator=gen), -1).view(1, 1, 3, 3)
    offsets = torch.tensor([[[0, 0], [1, 0]]])  # (L=1, E=2, 2)
    obs = torch.rand(1, 2, dtype=torch.float64, generator=gen)
    _check(lambda b, o: ap.belief_scatter(b, o, offsets.to(b.device)), [belief, obs], device, dtype)
