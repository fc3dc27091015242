"""Tutorial: your own transition model.

The filter and the planners need only the small interface of :class:`algoprior.Transition`:
``state_shape``, ``num_actions``, ``predict`` / ``predict_all`` (push-forward, eq. 1),
``expectation`` (pull-back, eq. 3) and the log-space ``log_predict`` / ``log_predict_all``.
Here a robot on a ring of S cells moves with ``torch.roll`` instead of an S x S matrix:
O(S) memory and time per step. We check that it gives exactly what the equivalent dense
TabularTransition gives, in the filter and in value iteration.

Run: python docs/tutorials/custom_transition.py
"""

import math

import torch

import algoprior

P_MOVE = 0.9  # a move succeeds with probability 0.9, else the robot stays


class RingTransition:
    """Actions 0 = one cell clockwise (+1), 1 = one cell counter-clockwise (-1), 2 = stay.

    Tabular state shape ``(S,)``: beliefs and values ``(B, S)``, per-action results ``(B, A, S)``.
    """

    num_actions = 3

    def __init__(self, num_states: int) -> None:
        self.state_shape = (num_states,)

    def predict_all(self, belief: torch.Tensor) -> torch.Tensor:
        # b'(s) = sum_{s'} T(s', a, s) b(s'): the mass at s' moves to s' + d.
        moved = [torch.roll(belief, d, dims=-1) for d in (1, -1)]
        mixed = [P_MOVE * m + (1 - P_MOVE) * belief for m in moved]
        return torch.stack(mixed + [belief], dim=1)

    def predict(self, belief: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return algoprior.soft_index(self.predict_all(belief), action, dim=1)

    def expectation(self, values: torch.Tensor) -> torch.Tensor:
        # (T V)(s, a) = sum_{s'} T(s, a, s') V(s'): read V where the move leads, at s + d.
        ahead = [torch.roll(values, -d, dims=-1) for d in (1, -1)]
        mixed = [P_MOVE * v + (1 - P_MOVE) * values for v in ahead]
        return torch.stack(mixed + [values], dim=1)

    def log_predict_all(self, log_belief: torch.Tensor) -> torch.Tensor:
        moved = [torch.roll(log_belief, d, dims=-1) for d in (1, -1)]
        mixed = [torch.logaddexp(math.log(P_MOVE) + m, math.log(1 - P_MOVE) + log_belief) for m in moved]
        return torch.stack(mixed + [log_belief], dim=1)

    def log_predict(self, log_belief: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        if action.dtype != torch.int64:
            raise TypeError("this model takes int64 actions (B,) in log space")
        return algoprior.soft_index(self.log_predict_all(log_belief), action, dim=1)


S, B, T = 12, 3, 20
ring = RingTransition(S)

# The same model as a dense matrix T[a, s, s'] for reference.
matrix = torch.zeros(3, S, S, dtype=torch.float64)
for s in range(S):
    matrix[0, s, (s + 1) % S] += P_MOVE
    matrix[1, s, (s - 1) % S] += P_MOVE
    matrix[0, s, s] += 1 - P_MOVE
    matrix[1, s, s] += 1 - P_MOVE
    matrix[2, s, s] = 1.0
dense = algoprior.TabularTransition.from_matrix(matrix)

generator = torch.Generator().manual_seed(0)
belief = torch.softmax(torch.randn(B, S, generator=generator, dtype=torch.float64), dim=-1)
values = torch.randn(B, S, generator=generator, dtype=torch.float64)

# The two directions are adjoint: <predict_all(b)[:, a], V> = <b, expectation(V)[:, a]>.
lhs = (ring.predict_all(belief) * values[:, None]).sum(-1)
rhs = (belief[:, None] * ring.expectation(values)).sum(-1)
torch.testing.assert_close(lhs, rhs, rtol=0, atol=1e-12)

# Same results as the dense model: filter (probability and log space) and value iteration.
actions = torch.randint(0, 3, (T, B), generator=generator)
likelihoods = torch.rand(T, B, S, generator=generator, dtype=torch.float64) + 0.01
ours = algoprior.histogram_filter(belief, ring, actions, likelihoods)
reference = algoprior.histogram_filter(belief, dense, actions, likelihoods)
torch.testing.assert_close(ours, reference, rtol=0, atol=1e-12)
ours_log = algoprior.log_histogram_filter(belief.log(), ring, actions, likelihoods.log())
torch.testing.assert_close(ours_log.exp(), reference, rtol=0, atol=1e-10)

reward = torch.zeros(B, 3, S, dtype=torch.float64)
reward[:, :, 0] = 1.0  # being in cell 0 pays 1 per step
q_ring, v_ring = algoprior.value_iteration(reward, ring, gamma=0.9, num_iterations=50)
q_dense, v_dense = algoprior.value_iteration(reward, dense, gamma=0.9, num_iterations=50)
torch.testing.assert_close(q_ring, q_dense, rtol=0, atol=1e-12)

print(f"ring of {S} cells: filter and value iteration match the dense {S} x {S} model")
print("values V_50(s), s = 0..11:", " ".join(f"{v:.2f}" for v in v_ring[0].tolist()))
print("greedy action per cell (0 = +1, 1 = -1, 2 = stay):", q_ring[0].argmax(dim=0).tolist())
