"""The egocentric plan section: a dense loop reference, rotation equivariance, gradients, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from examples.navnet.model.plan_section import cell_values, egocentric_offsets, plan_section
from examples.navnet.world.grid import HEADINGS


def reference_section(belief: np.ndarray, values: np.ndarray, window: int) -> np.ndarray:
    """Loops over every heading, cell and window cell, straight from the definition."""
    r = window // 2
    *lead, headings, m_size, n_size = belief.shape
    out = np.zeros((*lead, window * window))
    for index in np.ndindex(*lead):
        v = values[index[0]]
        for i in range(window):
            for j in range(window):
                ahead, right = r - i, j - r
                total = 0.0
                for heading, (fr, fc) in enumerate(HEADINGS):
                    lr, lc = HEADINGS[(heading + 1) % 4]  # left of the heading
                    for m in range(m_size):
                        for n in range(n_size):
                            mm, nn = m + ahead * fr - right * lr, n + ahead * fc - right * lc
                            inside = 0 <= mm < m_size and 0 <= nn < n_size
                            total += belief[index][heading, m, n] * (v[mm, nn] if inside else v.min())
                out[index][i * window + j] = total
    return out - out.mean(-1, keepdims=True)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), window=st.sampled_from([1, 3, 5]), m=st.integers(3, 6),
       n=st.integers(3, 6), steps=st.integers(1, 3))
def test_matches_the_dense_reference(seed, window, m, n, steps):
    rng = np.random.default_rng(seed)
    belief = rng.random((2, steps, 4, m, n))
    belief /= belief.sum(axis=(-3, -2, -1), keepdims=True)
    values = rng.normal(size=(2, m, n))
    got = plan_section(torch.from_numpy(belief), torch.from_numpy(values), window)
    np.testing.assert_allclose(got.numpy(), reference_section(belief, values, window), rtol=1e-10, atol=1e-10)


def test_robot_frame_ahead_and_right():
    values = torch.zeros(1, 7, 7)
    values[0, 1, 3] = 1.0  # two cells north of the centre
    belief = torch.zeros(1, 4, 7, 7)
    belief[0, 1, 3, 3] = 1.0  # at the centre, facing north
    ego = plan_section(belief, values, 5).view(5, 5)
    assert divmod(int(ego.argmax()), 5) == (0, 2)  # two ahead, straight on
    belief = torch.zeros(1, 4, 7, 7)
    belief[0, 2, 3, 3] = 1.0  # facing west: north is on the right
    ego = plan_section(belief, values, 5).view(5, 5)
    assert divmod(int(ego.argmax()), 5) == (2, 4)  # level with the robot, two to the right


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), window=st.sampled_from([3, 5]))
def test_rotating_the_world_leaves_the_section_unchanged(seed, window):
    # A quarter turn anticlockwise (np.rot90) maps heading l to l + 1 (east -> north, ...).
    rng = np.random.default_rng(seed)
    belief = rng.random((1, 4, 5, 6))
    belief /= belief.sum()
    values = rng.normal(size=(1, 5, 6))
    turned_belief = np.roll(np.rot90(belief, axes=(-2, -1)), 1, axis=-3).copy()
    turned_values = np.rot90(values, axes=(-2, -1)).copy()
    a = plan_section(torch.from_numpy(belief), torch.from_numpy(values), window)
    b = plan_section(torch.from_numpy(turned_belief), torch.from_numpy(turned_values), window)
    torch.testing.assert_close(a, b)


def test_float64_gradcheck():
    g = torch.Generator().manual_seed(0)
    belief = torch.rand(1, 2, 4, 4, 5, generator=g, dtype=torch.float64)
    belief = (belief / belief.sum((-3, -2, -1), keepdim=True)).requires_grad_()
    values = torch.randn(1, 4, 5, generator=g, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda b, v: plan_section(b, v, 3), (belief, values))


def test_cell_values_is_the_best_action_and_heading():
    q = torch.randn(2, 4, 4, 5, 6)
    expected = q.permute(0, 3, 4, 1, 2).reshape(2, 5, 6, 16).max(-1).values
    torch.testing.assert_close(cell_values(q), expected)


def test_offsets_and_bad_input():
    offsets = egocentric_offsets(3)
    assert offsets.shape == (4, 9, 2)
    assert torch.equal(offsets[:, 4], torch.zeros(4, 2, dtype=torch.long))  # the robot's own cell
    assert [tuple(o) for o in offsets[:, 1].tolist()] == list(HEADINGS)  # the cell ahead, per heading
    with pytest.raises(ValueError, match="window must be a positive odd int"):
        egocentric_offsets(4)
    with pytest.raises(ValueError, match="belief must have shape"):
        plan_section(torch.rand(1, 3, 5, 5), torch.rand(1, 5, 5), 3)
    with pytest.raises(ValueError, match="values must have shape"):
        plan_section(torch.rand(1, 4, 5, 5), torch.rand(1, 5, 6), 3)
