"""The three layers of a QMDP network on a batch of 19 x 19 grids."""

import torch

import algoprior

B, A, L, M, N = 2, 4, 4, 19, 19  # batch, actions, orientations, grid rows, grid columns
transition = algoprior.GridTransition(num_actions=A, num_orientations=L)  # learned f_T: 3 x 3 kernels
hist_filter = algoprior.HistogramFilter(transition)
qmdp = algoprior.QMDPLayer(transition, gamma=0.9, num_iterations=50)

belief = torch.full((B, L, M, N), 1.0 / (L * M * N))  # b_0: uniform
action = torch.tensor([0, 3])  # a_0 per batch element
likelihood = torch.rand(B, L, M, N)  # Z(s, o_1), e.g. from an observation network
belief = hist_filter(belief, action, likelihood)  # eqs. 1-2: (B, L, M, N)
reward = torch.randn(B, A, L, M, N)  # R(s, a), e.g. from a reward network
action_values = qmdp(reward, belief)  # eqs. 3-5: (B, A)
print(tuple(action_values.shape))
assert action_values.shape == (B, A)
