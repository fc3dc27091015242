"""Worked example: which way T points in predict and in expectation.

A 1 x 5 grid (L = 1, M = 1, N = 5) and one action, "east", that moves the robot
one cell to the right (+j) with certainty. The shared kernel has shape
(A, L, L, k, k) = (1, 1, 1, 3, 3) and kernel[a, l, l2, i, j] = T((l, m, n), a, (l2, m + i - 1, n + j - 1)),
so "one cell east" is the entry at (i, j) = (1, 2).
"""

import torch

import algoprior

kernel = torch.zeros(1, 1, 1, 3, 3, dtype=torch.float64)
kernel[0, 0, 0, 1, 2] = 1.0  # from (m, n) to (m, n + 1)
east = algoprior.GridTransition.from_kernel(kernel, boundary="zero")

# predict pushes belief mass along the move: the robot was in cell 1, now it is in cell 2.
belief = torch.tensor([[[[0.0, 1.0, 0.0, 0.0, 0.0]]]], dtype=torch.float64)  # (B, L, M, N)
action = torch.tensor([0])  # (B,)
print(east.predict(belief, action))  # [[[[0., 0., 1., 0., 0.]]]]
assert east.predict(belief, action)[0, 0, 0].tolist() == [0.0, 0.0, 1.0, 0.0, 0.0]

# expectation pulls values back against the move: the value of being in cell n is the
# value of the cell the move leads to, (T V)(n) = V(n + 1). Cell 4 is the goal (V = 10);
# cell 3 is one move from it. Cell 4 itself moves off the grid, where V reads 0 (boundary="zero").
values = torch.tensor([[[[0.0, 0.0, 0.0, 0.0, 10.0]]]], dtype=torch.float64)  # (B, L, M, N)
print(east.expectation(values))  # (B, A, L, M, N): [[[[[0., 0., 0., 10., 0.]]]]]
assert east.expectation(values)[0, 0, 0, 0].tolist() == [0.0, 0.0, 0.0, 10.0, 0.0]

# The mass that moved off the east edge is lost under boundary="zero" ...
edge = torch.tensor([[[[0.0, 0.0, 0.0, 0.0, 1.0]]]], dtype=torch.float64)
assert east.predict(edge, action).sum() == 0.0
# ... and comes back on the west edge under boundary="wrap" (a torus).
ring = algoprior.GridTransition.from_kernel(kernel, boundary="wrap")
assert ring.predict(edge, action)[0, 0, 0].tolist() == [1.0, 0.0, 0.0, 0.0, 0.0]
assert ring.expectation(values)[0, 0, 0, 0].tolist() == [0.0, 0.0, 0.0, 10.0, 0.0]

# predict and expectation are adjoint: <predict(b), V> = <b, expectation(V)>.
b = torch.rand(1, 1, 1, 5, dtype=torch.float64)
V = torch.rand(1, 1, 1, 5, dtype=torch.float64)
lhs = (east.predict_all(b)[:, 0] * V).sum()
rhs = (b * east.expectation(V)[:, 0]).sum()
assert torch.allclose(lhs, rhs)
