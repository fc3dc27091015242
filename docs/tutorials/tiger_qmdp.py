"""Tutorial: QMDP on the Tiger POMDP, built from the tabular layers.

Two doors; a tiger waits behind one of them, a treasure behind the other.
Listening costs 1 and reports the tiger's side correctly with probability 0.85.
Opening the tiger's door costs 100, the other door pays 10; either way the problem
restarts with the tiger placed uniformly at random. Discount 0.95.

Nothing here is a grid: the states are {tiger-left, tiger-right}, so the model is a
TabularTransition with matrix T[a, s, s'] of shape (A, S, S) = (3, 2, 2), rewards are
(B, A, S) and beliefs (B, S). The same filter and planner layers as on grids apply.

Checks: the planner's Q values equal the exact MDP solution (numpy linear solve over
all deterministic policies); the QMDP policy's switching belief equals the analytic one;
the simulated return of the filter + QMDP loop agrees with its exact value.

Run: python docs/tutorials/tiger_qmdp.py  (also draws docs/_static/tutorials/tiger_qmdp.png;
set ALGOPRIOR_DOCS_OUT=DIR to write it elsewhere).
"""

import itertools

import numpy as np
import torch

import algoprior

TIGER_LEFT, TIGER_RIGHT = 0, 1
LISTEN, OPEN_LEFT, OPEN_RIGHT = 0, 1, 2
ACTIONS = ("listen", "open-left", "open-right")
ACCURACY = 0.85
GAMMA = 0.95

# --- The model ------------------------------------------------------------------------
# T[a, s, s']: listening leaves the tiger where it is; opening a door restarts the problem.
matrix = np.empty((3, 2, 2))
matrix[LISTEN] = np.eye(2)
matrix[OPEN_LEFT] = 0.5
matrix[OPEN_RIGHT] = 0.5
# R[a, s]
reward = np.array(
    [
        [-1.0, -1.0],  # listen
        [-100.0, 10.0],  # open-left: the tiger if it is on the left, the treasure otherwise
        [10.0, -100.0],  # open-right
    ]
)

transition = algoprior.TabularTransition.from_matrix(torch.as_tensor(matrix))
qmdp = algoprior.QMDPLayer(transition, gamma=GAMMA, num_iterations=700)
reward_t = torch.as_tensor(reward).unsqueeze(0)  # (B=1, A, S)
q_values = qmdp.plan(reward_t)  # (1, A, S): Q_K(s, a) of eqs. 3-4

# --- Exact MDP solution (numpy) ----------------------------------------------------------
# Evaluate every deterministic policy with a linear solve, V = (I - gamma P_pi)^-1 R_pi,
# and keep the one whose values dominate; Q* = R + gamma T V*.
best = None
for policy in itertools.product(range(3), repeat=2):
    P_pi = np.stack([matrix[policy[s], s] for s in range(2)])
    R_pi = np.array([reward[policy[s], s] for s in range(2)])
    V_pi = np.linalg.solve(np.eye(2) - GAMMA * P_pi, R_pi)
    if best is None or np.all(V_pi >= best - 1e-12):
        best = V_pi
v_star = best
q_star = reward + GAMMA * matrix @ v_star  # (A, S)
np.testing.assert_allclose(v_star, q_star.max(axis=0), atol=1e-9)  # Bellman optimality
np.testing.assert_allclose(q_values[0].numpy(), q_star, rtol=0, atol=1e-8)

print("Q_MDP(s, a), checked against the exact MDP solution:")
print(f"{'':12s}{'tiger-left':>12s}{'tiger-right':>12s}")
for a, name in enumerate(ACTIONS):
    print(f"{name:12s}{q_star[a, 0]:12.2f}{q_star[a, 1]:12.2f}")
# With full observability one opens the treasure door every step: V* = 10 / (1 - 0.95) = 200.
np.testing.assert_allclose(v_star, [200.0, 200.0], atol=1e-9)

# --- The QMDP policy: q(a) = sum_s Q(s, a) b(s)  (eq. 5) ---------------------------------
p_left = torch.linspace(0, 1, 101, dtype=torch.float64)
beliefs = torch.stack([p_left, 1 - p_left], dim=1)  # (101, S)
q_of_belief = qmdp.readout(beliefs, q_values.expand(len(p_left), -1, -1))  # (101, A)
choice = q_of_belief.argmax(dim=1)
print("\nQMDP action as a function of b(tiger-left):")
for p, a in zip(p_left[::10].tolist(), choice[::10].tolist()):
    print(f"  b(tiger-left) = {p:.1f}: {ACTIONS[a]}")
# q(listen) = 189 whatever the belief; q(open-right) = 200 p + 90 (1 - p) beats it once p > 0.9.
threshold = (q_star[LISTEN, 0] - q_star[OPEN_RIGHT, 1]) / (q_star[OPEN_RIGHT, 0] - q_star[OPEN_RIGHT, 1])
assert abs(threshold - 0.9) < 1e-9
assert torch.all(choice[p_left > threshold + 1e-9] == OPEN_RIGHT)
assert torch.all(choice[p_left < 1 - threshold - 1e-9] == OPEN_LEFT)
middle = (p_left > 1 - threshold + 1e-9) & (p_left < threshold - 1e-9)
assert torch.all(choice[middle] == LISTEN)

# --- The QMDP loop: histogram filter + readout, 4000 tigers in parallel ------------------
# After listening the likelihood of "hear left" is Z = (0.85, 0.15); after opening a door
# the observation carries no information, Z = (1, 1).
def likelihood(action: torch.Tensor, heard_left: torch.Tensor) -> torch.Tensor:
    """Z(s, o_t) of shape (B, S) for the actions (B,) just taken and what was heard (B,)."""
    hear = torch.where(heard_left, ACCURACY, 1 - ACCURACY).to(torch.float64)
    z_listen = torch.stack([hear, 1 - hear], dim=1)
    return torch.where((action == LISTEN).unsqueeze(1), z_listen, torch.ones_like(z_listen))


batch, horizon = 4000, 200
generator = torch.Generator().manual_seed(0)
tiger = torch.randint(0, 2, (batch,), generator=generator)
belief = torch.full((batch, 2), 0.5, dtype=torch.float64)  # (B, S)
q_batch = q_values.expand(batch, -1, -1)
discounted_return = torch.zeros(batch, dtype=torch.float64)
opened_at_uniform = 0
for t in range(horizon):
    action = qmdp.readout(belief, q_batch).argmax(dim=1)  # (B,)
    if t == 0:
        opened_at_uniform = int((action != LISTEN).sum())
    discounted_return += GAMMA**t * torch.as_tensor(reward)[action, tiger]
    # The world moves on: opening a door places a new tiger.
    new_tiger = torch.randint(0, 2, (batch,), generator=generator)
    tiger = torch.where(action == LISTEN, tiger, new_tiger)
    correct = torch.rand(batch, generator=generator, dtype=torch.float64) < ACCURACY
    heard_left = torch.where(correct, tiger == TIGER_LEFT, tiger == TIGER_RIGHT)
    belief = algoprior.histogram_step(belief, transition, action, likelihood(action, heard_left))
assert opened_at_uniform == 0  # at the uniform belief QMDP listens: 189 > 145

# --- Exact value of this policy (numpy): a Markov chain on (tiger side, net count) -------
# The belief depends only on n = (#heard left - #heard right) since the last opening;
# the QMDP policy (read off the numpy Q*) picks an action for each n.
def belief_left(n: int) -> float:
    odds = (ACCURACY / (1 - ACCURACY)) ** n
    return odds / (1 + odds)


counts = range(-6, 7)
policy = {n: int(np.argmax(q_star @ np.array([belief_left(n), 1 - belief_left(n)]))) for n in counts}
assert all(policy[n] == LISTEN for n in (-1, 0, 1)) and policy[2] == OPEN_RIGHT and policy[-2] == OPEN_LEFT
index = {(s, n): i for i, (s, n) in enumerate(itertools.product((0, 1), range(-2, 3)))}
P = np.zeros((len(index), len(index)))
R = np.zeros(len(index))
for (s, n), i in index.items():
    a = policy[n]
    R[i] = reward[a, s]
    if a == LISTEN:
        p_hear_left = ACCURACY if s == TIGER_LEFT else 1 - ACCURACY
        P[i, index[(s, n + 1)]] += p_hear_left
        P[i, index[(s, n - 1)]] += 1 - p_hear_left
    else:  # a new tiger, and the count starts again
        P[i, index[(0, 0)]] += 0.5
        P[i, index[(1, 0)]] += 0.5
V_policy = np.linalg.solve(np.eye(len(index)) - GAMMA * P, R)
exact_value = 0.5 * (V_policy[index[(0, 0)]] + V_policy[index[(1, 0)]])
mean = discounted_return.mean().item()
stderr = discounted_return.std().item() / batch**0.5
print(f"\nreturn of the filter + QMDP loop from the uniform belief: {mean:.2f} +- {stderr:.2f} "
      f"(simulated, {batch} runs), exact {exact_value:.2f}")
print(f"QMDP's own estimate at the uniform belief, q(listen) = {q_star[LISTEN] @ [0.5, 0.5]:.2f}")
# The horizon cuts off at most gamma^horizon * max|R| / (1 - gamma) = 0.07 of each return.
truncation = GAMMA**horizon * 100 / (1 - GAMMA)
assert abs(mean - exact_value) < 4 * stderr + truncation

# --- A picture: q(a) as a function of the belief ---------------------------------------------
import os  # noqa: E402
from pathlib import Path  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

out_dir = Path(os.environ.get("ALGOPRIOR_DOCS_OUT", Path(__file__).resolve().parents[1] / "_static" / "tutorials"))
fig, ax = plt.subplots(figsize=(6, 3.6))
for a, name in enumerate(ACTIONS):
    ax.plot(p_left, q_of_belief[:, a], label=f"q({name})")
for p in (1 - threshold, threshold):
    ax.axvline(p, color="grey", lw=0.6, ls="--")
ax.set_xlabel("b(tiger-left)")
ax.set_ylabel("QMDP action value q(a)")
ax.set_title("QMDP listens unless b > 0.9 or b < 0.1", fontsize=10)
ax.legend(fontsize=8)
fig.tight_layout()
out_dir.mkdir(parents=True, exist_ok=True)
fig.savefig(out_dir / "tiger_qmdp.png", dpi=100)
plt.close(fig)

# --- The limitation ----------------------------------------------------------------------
# Q_MDP never looks at the observation model: the values are the same for any listening
# accuracy, even 0.5, when listening tells nothing. QMDP listens at the uniform belief only
# because it assumes the tiger's side is known after this step (q = -1 + 0.95 * 200 = 189),
# which is why its estimate (189) is far above the real value of its own policy (above).
