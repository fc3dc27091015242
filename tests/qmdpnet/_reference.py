"""Dense numpy reference of the grid POMDP, written after ``grid.py`` / ``utils/qmdp.py`` of the
QMDP-net reference code (loops over cells, tabular ``T[a, s, s']``), independent of the torch code."""

from __future__ import annotations

import numpy as np

MOVES = ((0, 1), (1, 0), (0, -1), (-1, 0), (0, 0))


def build_tr(grid: np.ndarray, goal: tuple[int, int], p_move: float, r_step: float, r_obst: float, r_goal: float):
    """``T (A, S, S)`` and ``R (A, S, S)`` (reward of each transition), then the goal made terminal."""
    n = grid.shape[0]
    s_count = n * n
    T = np.zeros((5, s_count, s_count))
    R = np.zeros((5, s_count, s_count))
    for i in range(n):
        for j in range(n):
            s = i * n + j
            for a, (di, dj) in enumerate(MOVES):
                ti, tj = i + di, j + dj
                free = 0 <= ti < n and 0 <= tj < n and not grid[ti, tj]
                t = ti * n + tj if free else s
                if t == s:
                    T[a, s, s] = 1.0
                    R[a, s, s] = r_step if free else r_obst
                else:
                    T[a, s, s], T[a, s, t] = 1 - p_move, p_move
                    R[a, s, s], R[a, s, t] = r_step, r_step
    g = goal[0] * n + goal[1]
    # set_terminals: entering the goal pays r_goal, the goal is absorbing with reward 0
    R[:, :, g] = np.where(T[:, :, g] > 0, r_goal, R[:, :, g])
    T[:, g, :] = 0.0
    T[:, g, g] = 1.0
    R[:, g, :] = 0.0
    return T, R


def value_iteration(T: np.ndarray, R: np.ndarray, gamma: float, k: int) -> np.ndarray:
    """``Q (A, S)`` after ``k`` steps from ``V = 0``, with ``R(s, a) = sum_s' T R``."""
    r = (T * R).sum(-1)
    v = np.zeros(T.shape[1])
    q = r
    for _ in range(k):
        q = r + gamma * T @ v
        v = q.max(0)
    return q


def build_z(grid: np.ndarray, p_obs: float) -> np.ndarray:
    """``Z (S, 16)``: observation index ``sum_k bit_k 2^(3-k)``, bit ``k`` = neighbour ``MOVES[k]`` occupied."""
    n = grid.shape[0]
    Z = np.zeros((n * n, 16))
    for i in range(n):
        for j in range(n):
            bits = []
            for di, dj in MOVES[:4]:
                ti, tj = i + di, j + dj
                bits.append(not (0 <= ti < n and 0 <= tj < n) or bool(grid[ti, tj]))
            for o in range(16):
                obits = [(o >> (3 - k)) & 1 for k in range(4)]
                Z[i * n + j, o] = np.prod([p_obs if ob == b else 1 - p_obs for ob, b in zip(obits, bits)])
    return Z


def belief_update(b: np.ndarray, T: np.ndarray, Z: np.ndarray, a: int, o: int) -> np.ndarray:
    bp = b @ T[a]
    post = bp * Z[:, o]
    return post / post.sum()
