"""Tutorial: learning a motion model through the filter.

The point of a differentiable filter is that its model can be learned from data by
backpropagating through the algorithm. Here robots drive around a circular corridor of
20 cells whose floor has one of four colours per cell; a noisy sensor reads the colour
under the robot. We record their actions and readings, never their positions, and fit a
learned GridTransition by maximising the likelihood of the readings, which the filter
computes on the way: p(o_t | o_<t, a) = sum_s Z(s, o_t) b'_t(s), the normaliser of eq. 2.

Checks: the learned move probabilities are within the estimation error of the true ones,
and on fresh data the learned model explains the readings as well as the true model.

Run: python docs/tutorials/learn_motion.py
"""

import numpy as np
import torch

import algoprior

N, K = 20, 5  # cells (a ring: boundary="wrap"), kernel size (displacements -2..2)
C = K // 2
COLOURS = np.random.default_rng(123).integers(0, 4, N)  # the floor colour of each cell
P_CORRECT = 0.85  # the sensor reads the right colour, else one of the other three
SENSOR = np.where(COLOURS[None, :] == np.arange(4)[:, None], P_CORRECT, (1 - P_CORRECT) / 3)  # (reading, cell)
# True displacement probabilities for displacements -2..2 (unknown to the learner).
TRUE_MOVES = np.array(
    [
        [0.0, 0.0, 0.1, 0.8, 0.1],  # action 0, right: +1, sometimes 0 or +2
        [0.1, 0.8, 0.1, 0.0, 0.0],  # action 1, left
        [0.0, 0.0, 1.0, 0.0, 0.0],  # action 2, stay
    ]
)


def simulate(batch: int, steps: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Random actions (T, B) and reading likelihoods Z(s, o_t) (T, B, L=1, M=1, N) of `batch` robots."""
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 3, (steps, batch))
    cell = rng.integers(0, N, batch)
    likelihoods = np.empty((steps, batch, N))
    for t in range(steps):
        displacement = (rng.random((batch, 1)) > TRUE_MOVES[actions[t]].cumsum(axis=1)).sum(axis=1) - C
        cell = (cell + displacement) % N
        reading = (rng.random((batch, 1)) > SENSOR[:, cell].T.cumsum(axis=1)).sum(axis=1)
        likelihoods[t] = SENSOR[reading]  # Z(s, o_t) for every cell s
    return torch.as_tensor(actions), torch.as_tensor(likelihoods).reshape(steps, batch, 1, 1, N)


def negative_log_likelihood(transition, actions: torch.Tensor, likelihoods: torch.Tensor) -> torch.Tensor:
    """-log p(o_1..o_T | a) per reading, from the filter's normalisers (eqs. 1-2)."""
    steps, batch = actions.shape
    belief = torch.full((batch, 1, 1, N), 1.0 / N, dtype=torch.float64)  # (B, L, M, N)
    total = 0.0
    for t in range(steps):
        predicted = transition.predict(belief, actions[t])  # b'_t, eq. 1
        evidence = (likelihoods[t] * predicted).flatten(1).sum(dim=1)  # p(o_t | o_<t, a), (B,)
        total = total - evidence.log().sum()
        belief = algoprior.histogram_update(predicted, likelihoods[t])  # eq. 2
    return total / (steps * batch)


torch.manual_seed(0)
actions, likelihoods = simulate(batch=192, steps=20, seed=0)
model = algoprior.GridTransition(num_actions=3, num_orientations=1, kernel_size=K, boundary="wrap").double()
optimiser = torch.optim.Adam(model.parameters(), lr=0.25)
for step in range(40):
    loss = negative_log_likelihood(model, actions, likelihoods)
    optimiser.zero_grad()
    loss.backward()  # through 20 filter steps
    optimiser.step()
    if step % 10 == 0:
        print(f"step {step:2d}: -log p(o | a) per reading = {loss.item():.4f}")

# On a one-row ring a move's row offset does not matter: compare displacement probabilities,
# the kernel summed over its rows, (A, K).
learned = model.kernel.detach()[:, 0, 0].sum(dim=1).numpy()
print("displacement     -2     -1      0     +1     +2")
for a, name in enumerate(("right", "left", "stay")):
    print(f"{name:6s} true   " + " ".join(f"{p:6.3f}" for p in TRUE_MOVES[a]))
    print(f"{'':6s} learned" + " ".join(f"{p:6.3f}" for p in learned[a]))
# 192 x 20 readings pin the probabilities down to a few hundredths.
assert np.abs(learned - TRUE_MOVES).max() < 0.08

# On fresh data the learned model is as good as the truth (and far better than a blank model).
true_kernel = torch.zeros(3, 1, 1, K, K, dtype=torch.float64)
true_kernel[:, 0, 0, C, :] = torch.as_tensor(TRUE_MOVES)
truth = algoprior.GridTransition.from_kernel(true_kernel, boundary="wrap")
blank = algoprior.GridTransition(num_actions=3, num_orientations=1, kernel_size=K, boundary="wrap").double()
test_actions, test_likelihoods = simulate(batch=192, steps=20, seed=1)
with torch.no_grad():
    nll = {
        name: negative_log_likelihood(m, test_actions, test_likelihoods).item()
        for name, m in (("true", truth), ("learned", model), ("blank", blank))
    }
print("held-out -log p(o | a) per reading: " + ", ".join(f"{k} {v:.4f}" for k, v in nll.items()))
assert nll["learned"] < nll["true"] + 0.01 < nll["blank"] - 0.1
