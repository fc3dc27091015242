"""Hypothesis strategies for random grid and tabular problems.

Strategies draw the sizes and an integer seed; the arrays come from a local
``numpy.random.Generator`` built from that seed, so hypothesis controls (and shrinks) every
example and no global random state is touched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from hypothesis import strategies as st

from ._reference import random_simplex

seeds = st.integers(min_value=0, max_value=2**32 - 1)
boundaries = st.sampled_from(["zero", "wrap"])


@dataclass
class GridProblem:
    """A random grid model. Arrays are float64 numpy; ``t()`` converts to torch."""

    batch: int
    num_actions: int
    num_orientations: int
    grid: tuple[int, int]
    kernel_size: int
    boundary: str
    kernel: np.ndarray  # (A, L, L, k, k) or (B, A, L, M, N, L, k, k)
    belief: np.ndarray  # (B, L, M, N), sums to 1
    values: np.ndarray  # (B, L, M, N)
    reward: np.ndarray  # (B, A, L, M, N)
    action: np.ndarray  # (B,) int
    action_weights: np.ndarray  # (B, A), rows sum to 1
    likelihood: np.ndarray  # (B, L, M, N), positive

    @property
    def state_shape(self) -> tuple[int, int, int]:
        return (self.num_orientations,) + self.grid

    @property
    def num_states(self) -> int:
        return int(np.prod(self.state_shape))

    @property
    def spatial(self) -> bool:
        return self.kernel.ndim == 8

    def t(self, name: str, dtype=torch.float64, device=None) -> torch.Tensor:
        x = getattr(self, name)
        if np.issubdtype(x.dtype, np.integer):
            return torch.as_tensor(x, dtype=torch.int64, device=device)
        return torch.as_tensor(x, dtype=dtype, device=device)


def make_grid_problem(
    seed,
    *,
    batch,
    num_actions,
    num_orientations,
    grid,
    kernel_size,
    boundary,
    spatial,
    sparsity=0.0,
) -> GridProblem:
    rng = np.random.default_rng(seed)
    B, A, L, k = batch, num_actions, num_orientations, kernel_size
    M, N = grid
    if spatial:
        kernel = random_simplex(rng, (B, A, L, M, N, L, k, k), axes=3, sparsity=sparsity)
    else:
        kernel = random_simplex(rng, (A, L, L, k, k), axes=3, sparsity=sparsity)
    belief = random_simplex(rng, (B, L, M, N), axes=3, sparsity=sparsity)
    return GridProblem(
        batch=B,
        num_actions=A,
        num_orientations=L,
        grid=(M, N),
        kernel_size=k,
        boundary=boundary,
        kernel=kernel,
        belief=belief,
        values=rng.normal(size=(B, L, M, N)),
        reward=rng.normal(size=(B, A, L, M, N)),
        action=rng.integers(0, A, size=(B,)),
        action_weights=random_simplex(rng, (B, A), axes=1),
        likelihood=rng.uniform(0.05, 1.0, size=(B, L, M, N)),
    )


@st.composite
def grid_problems(
    draw,
    *,
    max_batch=3,
    max_actions=3,
    max_orientations=3,
    max_side=6,
    kernel_sizes=(1, 3, 5),
    boundary=None,
    spatial=None,
    sparsity=None,
    small_grids=False,
):
    """Random :class:`GridProblem`; kernel_size <= min(M, N) unless ``small_grids``."""
    k = draw(st.sampled_from(kernel_sizes))
    low = 1 if small_grids else max(k, 1)
    M = draw(st.integers(low, max(max_side, low)))
    N = draw(st.integers(low, max(max_side, low)))
    return make_grid_problem(
        draw(seeds),
        batch=draw(st.integers(1, max_batch)),
        num_actions=draw(st.integers(1, max_actions)),
        num_orientations=draw(st.integers(1, max_orientations)),
        grid=(M, N),
        kernel_size=k,
        boundary=draw(boundaries) if boundary is None else boundary,
        spatial=draw(st.booleans()) if spatial is None else spatial,
        sparsity=draw(st.sampled_from([0.0, 0.5])) if sparsity is None else sparsity,
    )


@dataclass
class TabularProblem:
    batch: int
    num_actions: int
    num_states: int
    matrix: np.ndarray  # (A, S, S) or (B, A, S, S)
    belief: np.ndarray  # (B, S)
    values: np.ndarray  # (B, S)
    reward: np.ndarray  # (B, A, S)
    action: np.ndarray  # (B,)
    action_weights: np.ndarray  # (B, A)
    likelihood: np.ndarray  # (B, S)

    @property
    def batched(self) -> bool:
        return self.matrix.ndim == 4

    def dense(self) -> np.ndarray:
        """(B, A, S, S)."""
        if self.batched:
            return self.matrix
        return np.broadcast_to(self.matrix, (self.batch,) + self.matrix.shape).copy()

    def t(self, name: str, dtype=torch.float64, device=None) -> torch.Tensor:
        x = getattr(self, name)
        if np.issubdtype(x.dtype, np.integer):
            return torch.as_tensor(x, dtype=torch.int64, device=device)
        return torch.as_tensor(x, dtype=dtype, device=device)


def make_tabular_problem(seed, *, batch, num_actions, num_states, batched, sparsity=0.0) -> TabularProblem:
    rng = np.random.default_rng(seed)
    B, A, S = batch, num_actions, num_states
    shape = (B, A, S, S) if batched else (A, S, S)
    return TabularProblem(
        batch=B,
        num_actions=A,
        num_states=S,
        matrix=random_simplex(rng, shape, axes=1, sparsity=sparsity),
        belief=random_simplex(rng, (B, S), axes=1, sparsity=sparsity),
        values=rng.normal(size=(B, S)),
        reward=rng.normal(size=(B, A, S)),
        action=rng.integers(0, A, size=(B,)),
        action_weights=random_simplex(rng, (B, A), axes=1),
        likelihood=rng.uniform(0.05, 1.0, size=(B, S)),
    )


@st.composite
def tabular_problems(draw, *, max_batch=3, max_actions=4, max_states=8, batched=None, sparsity=None):
    return make_tabular_problem(
        draw(seeds),
        batch=draw(st.integers(1, max_batch)),
        num_actions=draw(st.integers(1, max_actions)),
        num_states=draw(st.integers(1, max_states)),
        batched=draw(st.booleans()) if batched is None else batched,
        sparsity=draw(st.sampled_from([0.0, 0.5])) if sparsity is None else sparsity,
    )
