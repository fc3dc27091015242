"""Quickstart: a learned transition model, a histogram filter and a QMDP planner,
trained end to end through the algorithm (all shapes batch first)."""

import torch

import algoprior

torch.manual_seed(0)
B, A, L, M, N = 2, 4, 4, 9, 9  # batch, actions, orientations, grid rows, grid columns

# A learned transition model: logits (A, L, L, 3, 3), softmax over each kernel.
transition = algoprior.GridTransition(num_actions=A, num_orientations=L, kernel_size=3)
hist_filter = algoprior.HistogramFilter(transition)
qmdp = algoprior.QMDPLayer(transition, gamma=0.9, num_iterations=20)

# The filter: a uniform initial belief, T = 5 steps of actions and observation likelihoods.
T = 5
belief0 = torch.full((B, L, M, N), 1.0 / (L * M * N))
actions = torch.randint(0, A, (T, B))  # (T, B) int64; float weights (T, B, A) also work
likelihoods = torch.rand(T, B, L, M, N)  # Z(s, o_t), unnormalised
beliefs = hist_filter.forward_sequence(belief0, actions, likelihoods)  # (T, B, L, M, N)
assert beliefs.shape == (T, B, L, M, N)
assert torch.allclose(beliefs.sum(dim=(2, 3, 4)), torch.ones(T, B))

# The planner: rewards over state-action pairs, planned once, read out under the belief.
reward = torch.randn(B, A, L, M, N, requires_grad=True)
q_values = qmdp.plan(reward)  # (B, A, L, M, N)
action_values = qmdp.readout(beliefs[-1], q_values)  # (B, A)
assert action_values.shape == (B, A)

# Everything is differentiable: a loss on the action values trains the model.
target_actions = torch.tensor([0, 2])
loss = torch.nn.functional.cross_entropy(action_values, target_actions)
loss.backward()
print(f"loss {loss.item():.4f}; gradient norms: reward {reward.grad.norm():.3e}, "
      f"transition logits {next(transition.parameters()).grad.norm():.3e}")
assert reward.grad is not None and next(transition.parameters()).grad is not None
