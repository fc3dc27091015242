"""Independent numpy references: explicit transition matrices, dense VI, policy iteration.

Nothing here imports algoprior. States of an (L, M, N) grid are flattened row-major,
s = (l * M + m) * N + n, matching ``tensor.reshape(B, -1)``.
"""

from __future__ import annotations

import numpy as np


def grid_matrix(kernel: np.ndarray, grid: tuple[int, int], boundary: str) -> np.ndarray:
    """Dense T[a, s, s'] from grid kernels.

    Args:
        kernel: shared ``(A, L, L, k, k)`` or one batch element's spatial kernel
            ``(A, L, M, N, L, k, k)``; kernel[a, l, (m, n,) l2, i, j] = T((l, m, n), a, (l2, m + i - c, n + j - c)).
        grid: ``(M, N)``.
        boundary: "zero" (mass off the grid is dropped) or "wrap" (torus).

    Returns:
        ``(A, S, S)`` with S = L * M * N.
    """
    M, N = grid
    if kernel.ndim == 5:
        A, L, _, k, _ = kernel.shape
        kernel = np.broadcast_to(kernel[:, :, None, None], (A, L, M, N, L, k, k))
    A, L, _, _, _, k, _ = kernel.shape
    c = k // 2
    S = L * M * N
    T = np.zeros((A, S, S))
    l, m, n = np.meshgrid(np.arange(L), np.arange(M), np.arange(N), indexing="ij")
    src = ((l * M + m) * N + n).ravel()
    for a in range(A):
        for l2 in range(L):
            for i in range(k):
                for j in range(k):
                    m2 = (m + i - c).ravel()
                    n2 = (n + j - c).ravel()
                    w = kernel[a, :, :, :, l2, i, j].ravel()
                    if boundary == "wrap":
                        m2, n2, keep = m2 % M, n2 % N, np.ones_like(src, dtype=bool)
                    elif boundary == "zero":
                        keep = (m2 >= 0) & (m2 < M) & (n2 >= 0) & (n2 < N)
                    else:
                        raise ValueError(boundary)
                    dst = (l2 * M + m2) * N + n2
                    # several offsets may land on one cell (wrap on a small torus): accumulate
                    np.add.at(T[a], (src[keep], dst[keep]), w[keep])
    return T


def batch_grid_matrix(kernel: np.ndarray, batch: int, grid: tuple[int, int], boundary: str) -> np.ndarray:
    """``(B, A, S, S)`` for a shared ``(A, L, L, k, k)`` or spatial ``(B, A, L, M, N, L, k, k)`` kernel."""
    if kernel.ndim == 5:
        T = grid_matrix(kernel, grid, boundary)
        return np.broadcast_to(T, (batch,) + T.shape).copy()
    return np.stack([grid_matrix(kernel[b], grid, boundary) for b in range(kernel.shape[0])])


def dense_predict_all(belief: np.ndarray, T: np.ndarray) -> np.ndarray:
    """b'(s) = sum_{s'} T(s', a, s) b(s'): ``belief (B, S)``, ``T (B, A, S, S)`` -> ``(B, A, S)``."""
    return np.einsum("bats,bt->bas", T, belief)


def dense_expectation(values: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(T V)(s, a) = sum_{s'} T(s, a, s') V(s'): ``values (B, S)`` -> ``(B, A, S)``."""
    return np.einsum("bast,bt->bas", T, values)


def dense_value_iteration(reward, T, gamma, num_iterations, initial_values=None):
    """K Bellman backups. ``reward (B, A, S)``, ``T (B, A, S, S)`` -> ``(Q_K (B, A, S), V_K (B, S))``."""
    V = np.zeros(reward.shape[:1] + reward.shape[2:]) if initial_values is None else initial_values
    for _ in range(num_iterations):
        Q = reward + gamma * dense_expectation(V, T)
        V = Q.max(axis=1)
    return Q, V


def dense_readout(belief: np.ndarray, q_values: np.ndarray) -> np.ndarray:
    """q(a) = sum_s Q(s, a) b(s): ``belief (B, S)``, ``q_values (B, A, S)`` -> ``(B, A)``."""
    return np.einsum("bas,bs->ba", q_values, belief)


def policy_iteration(reward: np.ndarray, T: np.ndarray, gamma: float, max_rounds: int = 1000):
    """Exact optimal Q* of one MDP by Howard's policy iteration (linear solves, no VI).

    Args:
        reward: ``(A, S)``.
        T: ``(A, S, S)``, rows sum to 1.

    Returns:
        ``(Q* (A, S), V* (S,), policy (S,))``.
    """
    A, S = reward.shape
    policy = np.zeros(S, dtype=int)
    rows = np.arange(S)
    for _ in range(max_rounds):
        T_pi = T[policy, rows]  # (S, S)
        R_pi = reward[policy, rows]
        V = np.linalg.solve(np.eye(S) - gamma * T_pi, R_pi)
        Q = reward + gamma * T @ V
        # keep the current action on ties so the loop terminates
        best = Q.max(axis=0)
        improved = Q[policy, rows] < best - 1e-12
        if not improved.any():
            return Q, V, policy
        policy = np.where(improved, Q.argmax(axis=0), policy)
    raise RuntimeError("policy iteration did not converge")


def random_simplex(rng: np.random.Generator, shape, axes: int, sparsity: float = 0.0) -> np.ndarray:
    """Random non-negative array whose last ``axes`` dims sum to 1 (optionally with exact zeros)."""
    x = rng.gamma(1.0, size=shape)
    if sparsity > 0:
        x = x * (rng.random(shape) >= sparsity)
        # at least one non-zero per distribution
        flat = x.reshape(-1, int(np.prod(shape[len(shape) - axes :])))
        empty = flat.sum(axis=1) == 0
        flat[empty, 0] = 1.0
        x = flat.reshape(shape)
    axis = tuple(range(len(shape) - axes, len(shape)))
    return x / x.sum(axis=axis, keepdims=True)
