"""The partially observable grid navigation POMDP of QMDP-net (Karkus, Hsu and Lee, NeurIPS 2017).

A functional core in torch, batched over environments: every function takes ``B`` grids at once,
so that the 10,000 training environments of the paper are generated and solved in seconds.

The POMDP (after ``grid.py`` of the QMDP-net reference code):

* **Grid.** ``N x N`` cells, each interior cell an obstacle with probability ``p_obstacle``
  (0.25), the border all obstacles. Free space need not be connected; a start and goal are
  drawn in the same connected component.
* **States.** The free cells; a state tensor is ``(B, 1, N, N)`` (one orientation, ``L = 1``).
* **Actions** ``MOVES``: 0 right ``(0, +1)``, 1 down ``(+1, 0)``, 2 left ``(0, -1)``, 3 up
  ``(-1, 0)``, 4 stay. A move into a free cell succeeds with probability ``p_move``, otherwise the
  robot stays; a move into an obstacle keeps the robot where it is and is a *collision*.
* **Observations.** The occupancy of the 4 neighbouring cells (right, down, left, up), each bit
  correct with probability ``p_obs``, independently: 16 observations, index ``sum_k bit_k 2^(3-k)``.
* **Rewards.** ``r_step`` per action, ``r_obstacle`` (instead) for a move into an obstacle,
  ``r_goal`` (instead of the step cost) for entering the goal, which is absorbing with reward 0.
  ``R(s, a)`` is the expectation over the move's outcome.
* **Start.** The initial belief ``b0`` is uniform over a random set of free cells of size
  ``F / 2^j`` (``F`` free cells, ``j`` uniform among the sizes >= 1); the start is drawn from it.
* **Episodes** end at the goal or after ``step_limit = 4 (N + N)`` decisions. Before the first
  decision the robot executes "stay" and receives its first observation (as the reference code).

Everything derives from an environment's seed (:func:`sample_environment`), so shards are pure
functions of their seed block and a policy and the expert can be run on the same noise.

Example:
    >>> import torch
    >>> env = sample_environment(seed=3, config=GridConfig(size=7), trajectories=2)
    >>> env.grid.shape, env.b0.shape, env.noise.shape
    ((7, 7), (2, 7, 7), (2, 57, 5))
    >>> grid = torch.from_numpy(env.grid)[None]
    >>> kernel = true_kernel(grid, torch.tensor([env.goal]), 0.8)
    >>> kernel.shape  # (B, A, L, M, N, L, 3, 3)
    torch.Size([1, 5, 1, 7, 7, 1, 3, 3])
    >>> bool(torch.allclose(kernel.sum((-3, -2, -1)), torch.ones(1, 5, 1, 7, 7, dtype=kernel.dtype)))
    True
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from scipy import ndimage

__all__ = [
    "MOVES",
    "STAY",
    "NUM_ACTIONS",
    "NUM_OBSERVATIONS",
    "GridConfig",
    "Environment",
    "random_grid",
    "sample_environment",
    "true_kernel",
    "true_reward",
    "neighbour_bits",
    "observation_index",
    "observation_likelihood",
    "simulate_step",
]

#: Row and column offsets of the actions: right, down, left, up, stay.
MOVES = ((0, 1), (1, 0), (0, -1), (-1, 0), (0, 0))
STAY = 4
NUM_ACTIONS = 5
#: The observed neighbours are those of the four moves, in the same order.
NUM_OBSERVATIONS = 16


#: Largest grid: the expert plans over ``N^2`` states with ``N^2`` value-iteration steps, so the
#: cost grows as ``N^4`` (the paper's largest is 29; 64 already takes minutes per environment).
MAX_SIZE = 64


@dataclass(frozen=True)
class GridConfig:
    """Parameters of the grid POMDP (defaults: the stochastic variant of the reference code).

    Attributes:
        size: ``N``, the grid is ``N x N`` including its obstacle border.
        p_obstacle: probability that an interior cell is an obstacle.
        p_move: probability that a move into a free cell succeeds (1.0: deterministic).
        p_obs: probability that an observation bit is correct (1.0: noise free).
        r_goal: reward for entering the goal.
        r_step: reward of every other action.
        r_obstacle: reward of a move into an obstacle (a collision).
        gamma: discount of the expert's value iteration.
    """

    size: int = 10
    p_obstacle: float = 0.25
    p_move: float = 0.8
    p_obs: float = 0.9
    r_goal: float = 20.0
    r_step: float = -0.1
    r_obstacle: float = -10.0
    gamma: float = 0.99

    def __post_init__(self) -> None:
        if isinstance(self.size, bool) or not isinstance(self.size, int) or not 4 <= self.size <= MAX_SIZE:
            raise ValueError(f"size must be an int in [4, {MAX_SIZE}], got {self.size!r}")
        if not 0.0 <= self.p_obstacle < 1.0:
            raise ValueError(f"p_obstacle must be in [0, 1), got {self.p_obstacle}")
        if not 0.0 < self.p_move <= 1.0:
            raise ValueError(f"p_move must be in (0, 1], got {self.p_move}")
        if not 0.5 < self.p_obs <= 1.0:
            raise ValueError(f"p_obs must be in (0.5, 1], got {self.p_obs}")
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {self.gamma}")

    @property
    def step_limit(self) -> int:
        """Decisions per episode at most: ``4 (N + N)`` as in the reference code."""
        return 8 * self.size

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Environment:
    """One environment and the episodes drawn in it (numpy, as stored in a shard).

    Attributes:
        seed: the environment seed everything was drawn from.
        grid: bool ``(N, N)``, True = obstacle.
        goal: ``(i, j)``.
        b0: bool ``(E, N, N)``, support of each episode's uniform initial belief.
        start: int ``(E, 2)``, each episode's true start cell (in its ``b0``).
        noise: float32 ``(E, step_limit + 1, 5)`` uniforms in ``[0, 1)``: column 0 decides whether
            step ``t``'s move succeeds, columns 1-4 whether each observation bit is flipped.
            Step 0 is the initial "stay".
    """

    seed: int
    grid: np.ndarray
    goal: tuple[int, int]
    b0: np.ndarray
    start: np.ndarray
    noise: np.ndarray


def random_grid(rng: np.random.Generator, size: int, p_obstacle: float) -> np.ndarray:
    """An ``N x N`` bool grid: obstacle border, interior cells obstacles with probability ``p_obstacle``.

    Example:
        >>> g = random_grid(np.random.default_rng(0), 5, 0.0)
        >>> g.astype(int).tolist()[1]
        [1, 0, 0, 0, 1]
    """
    grid = rng.random((size, size)) < p_obstacle
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = True
    return grid


def sample_environment(seed: int, config: GridConfig, trajectories: int = 1, *, max_tries: int = 1000) -> Environment:
    """Draw a grid, a goal and ``trajectories`` episodes (initial belief, start, noise) from ``seed``.

    The grid is redrawn (from the same stream) if it has fewer than two free cells in one
    component. The goal is uniform over the free cells of a component with at least two cells;
    each episode's belief support has ``F / 2^j`` free cells (``F`` all free cells of the grid,
    ``j`` uniform over the sizes >= 1) and its start is drawn from the support, redrawn until it
    is not the goal and can reach it.

    Args:
        seed: environment seed (any int >= 0).
        config: the POMDP.
        trajectories: episodes ``E`` to draw in this environment.
        max_tries: redraws of a grid before giving up (ValueError), and of an episode's start
            before it is drawn inside the goal's component (:func:`_start_in`).

    Returns:
        An :class:`Environment`.
    """
    if isinstance(trajectories, bool) or not isinstance(trajectories, int) or trajectories < 1:
        raise ValueError(f"trajectories must be an int >= 1, got {trajectories!r}")
    if int(seed) < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    n = config.size
    rng = np.random.default_rng([int(seed), n])
    for _ in range(max_tries):
        grid = random_grid(rng, n, config.p_obstacle)
        labels, _ = ndimage.label(~grid)  # 4-connected components of free space
        counts = np.bincount(labels.ravel())
        counts[0] = 0
        if counts.max() >= 2:
            break
    else:
        raise ValueError(f"no grid with two connected free cells in {max_tries} draws (p_obstacle too high?)")
    free = np.flatnonzero(~grid.ravel())
    goal_candidates = free[counts[labels.ravel()[free]] >= 2]
    goal_flat = int(rng.choice(goal_candidates))
    goal_label = labels.ravel()[goal_flat]
    sizes = len(free) // 2 ** np.arange(20)
    sizes = sizes[sizes >= 1]
    b0 = np.zeros((trajectories, n * n), dtype=bool)
    start = np.zeros((trajectories, 2), dtype=np.int64)
    reachable = free[(labels.ravel()[free] == goal_label) & (free != goal_flat)]
    for e in range(trajectories):
        for _ in range(max_tries):
            size = int(rng.choice(sizes))
            support = rng.choice(free, size, replace=False)
            s = int(rng.choice(support))
            if s != goal_flat and labels.ravel()[s] == goal_label:
                break
        else:  # a goal in a small component (about 1 in 8,000 18 x 18 maps): start in it by construction
            s, support = _start_in(reachable, free, sizes, rng)
        b0[e, support] = True
        start[e] = divmod(s, n)
    noise = rng.random((trajectories, config.step_limit + 1, 5), dtype=np.float32)
    return Environment(int(seed), grid, divmod(goal_flat, n), b0.reshape(trajectories, n, n), start, noise)


def _start_in(reachable: np.ndarray, free: np.ndarray, sizes: np.ndarray,
              rng: np.random.Generator) -> tuple[int, np.ndarray]:
    """A start drawn from ``reachable`` (flat cells that reach the goal) and a belief support of a
    size from ``sizes`` that holds it, the rest drawn from the other ``free`` cells.

    The rejection loop of :func:`sample_environment` comes here only when the goal's component is a
    few cells of a large grid; every environment it draws itself is unchanged.
    """
    s = int(rng.choice(reachable))
    size = int(rng.choice(sizes))
    others = rng.choice(free[free != s], size - 1, replace=False)
    return s, np.concatenate([[s], others])


def _shifted(grid: torch.Tensor, di: int, dj: int, fill: bool = True) -> torch.Tensor:
    """``out[b, m, n] = grid[b, m + di, n + dj]`` (``fill`` off the grid)."""
    b, m, n = grid.shape
    padded = torch.full((b, m + 2, n + 2), fill, dtype=grid.dtype, device=grid.device)
    padded[:, 1:-1, 1:-1] = grid
    return padded[:, 1 + di : 1 + di + m, 1 + dj : 1 + dj + n]


def _goal_map(goal: torch.Tensor, shape: tuple[int, int, int]) -> torch.Tensor:
    out = torch.zeros(shape, dtype=torch.bool, device=goal.device)
    out[torch.arange(shape[0], device=goal.device), goal[:, 0], goal[:, 1]] = True
    return out


def _check_grid_goal(grid: torch.Tensor, goal: torch.Tensor) -> None:
    if grid.dtype != torch.bool or grid.ndim != 3:
        raise ValueError(f"grid must be a bool (B, N, N) tensor, got {grid.dtype} {tuple(grid.shape)}")
    if goal.shape != (grid.shape[0], 2):
        raise ValueError(f"goal must have shape (B, 2) = {(grid.shape[0], 2)}, got {tuple(goal.shape)}")


def true_kernel(grid: torch.Tensor, goal: torch.Tensor, p_move: float, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """The spatial transition kernel of the true POMDP, for :meth:`algoprior.GridTransition.from_kernel`.

    Args:
        grid: bool ``(B, N, N)``, True = obstacle.
        goal: int64 ``(B, 2)``.
        p_move: probability that a move into a free cell succeeds.
        dtype: float dtype of the kernel.

    Returns:
        ``(B, A, 1, N, N, 1, 3, 3)``: ``kernel[b, a, 0, m, n, 0, 1 + di, 1 + dj] = T((m, n), a,
        (m + di, n + dj))``; a move into an obstacle stays, and the goal is absorbing.
    """
    _check_grid_goal(grid, goal)
    b, m, n = grid.shape
    kernel = torch.zeros((b, NUM_ACTIONS, 1, m, n, 1, 3, 3), dtype=dtype, device=grid.device)
    for a, (di, dj) in enumerate(MOVES):
        if (di, dj) == (0, 0):
            kernel[:, a, 0, :, :, 0, 1, 1] = 1.0
            continue
        free = (~_shifted(grid, di, dj)).to(dtype)
        kernel[:, a, 0, :, :, 0, 1 + di, 1 + dj] = p_move * free
        kernel[:, a, 0, :, :, 0, 1, 1] = 1.0 - p_move * free
    at_goal = _goal_map(goal, (b, m, n))
    stay = torch.zeros((1, 1, 3, 3), dtype=dtype, device=grid.device)
    stay[0, 0, 1, 1] = 1.0
    kernel = torch.where(at_goal[:, None, None, :, :, None, None, None], stay, kernel)
    return kernel


def true_reward(grid: torch.Tensor, goal: torch.Tensor, config: GridConfig, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """Expected reward ``R(s, a)`` of the true POMDP, ``(B, A, 1, N, N)``.

    A move into a free cell costs ``r_step``, unless it enters the goal: then it earns ``r_goal``
    with probability ``p_move`` (and ``r_step`` if it fails). A move into an obstacle earns
    ``r_obstacle``; staying costs ``r_step``; every action at the goal earns 0.
    """
    _check_grid_goal(grid, goal)
    b, m, n = grid.shape
    at_goal = _goal_map(goal, (b, m, n))
    reward = torch.full((b, NUM_ACTIONS, 1, m, n), config.r_step, dtype=dtype, device=grid.device)
    for a, (di, dj) in enumerate(MOVES):
        if (di, dj) == (0, 0):
            continue
        blocked = _shifted(grid, di, dj)
        enters_goal = _shifted(at_goal, di, dj, fill=False) & ~blocked
        r = reward[:, a, 0]
        r[blocked] = config.r_obstacle
        r[enters_goal] = config.p_move * config.r_goal + (1 - config.p_move) * config.r_step
    return reward.masked_fill(at_goal[:, None, None], 0.0)


def neighbour_bits(grid: torch.Tensor) -> torch.Tensor:
    """Noise-free observation of every cell: bool ``(B, 4, N, N)``, bit ``k`` = neighbour ``MOVES[k]`` occupied."""
    if grid.dtype != torch.bool or grid.ndim != 3:
        raise ValueError(f"grid must be a bool (B, N, N) tensor, got {grid.dtype} {tuple(grid.shape)}")
    return torch.stack([_shifted(grid, di, dj) for di, dj in MOVES[:4]], 1)


def observation_index(bits: torch.Tensor) -> torch.Tensor:
    """Observation index ``sum_k bit_k 2^(3 - k)`` of bits ``(..., 4)``: int64 ``(...)``.

    Example:
        >>> observation_index(torch.tensor([[True, False, False, True]])).tolist()
        [9]
    """
    weights = torch.tensor([8, 4, 2, 1], device=bits.device)
    return (bits.long() * weights).sum(-1)


def observation_likelihood(cell_bits: torch.Tensor, observed: torch.Tensor, p_obs: float,
                           dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``Z(s, o) = prod_k (p_obs if o_k == bit_k(s) else 1 - p_obs)``: ``(B, 1, N, N)``.

    Args:
        cell_bits: bool ``(B, 4, N, N)`` from :func:`neighbour_bits`.
        observed: bool ``(B, 4)``.
        p_obs: probability that a bit is correct.
    """
    if observed.shape != cell_bits.shape[:2]:
        raise ValueError(f"observed must have shape (B, 4) = {tuple(cell_bits.shape[:2])}, got {tuple(observed.shape)}")
    match = cell_bits == observed[:, :, None, None].to(torch.bool)
    ones = torch.ones((), dtype=dtype, device=cell_bits.device)
    z = torch.where(match, ones * p_obs, ones * (1.0 - p_obs)).prod(1, keepdim=True)
    return z


def simulate_step(grid: torch.Tensor, cell_bits: torch.Tensor, position: torch.Tensor, action: torch.Tensor,
                  noise: torch.Tensor, config: GridConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One step of the true POMDP for ``B`` robots.

    Args:
        grid: bool ``(B, N, N)``.
        cell_bits: bool ``(B, 4, N, N)`` (:func:`neighbour_bits` of ``grid``).
        position: int64 ``(B, 2)``.
        action: int64 ``(B,)`` in ``[0, 5)``.
        noise: ``(B, 5)`` uniforms: ``noise[:, 0] < p_move`` lets a move succeed, ``noise[:, 1 + k] >= p_obs``
            flips bit ``k`` of the observation.
        config: the POMDP.

    Returns:
        ``(position, observation, collision)``: the new int64 ``(B, 2)`` position, the observed bits bool
        ``(B, 4)`` at it, and bool ``(B,)``, whether the action was a move into an obstacle.
    """
    moves = torch.tensor(MOVES, device=position.device)
    target = position + moves[action]
    rows = torch.arange(grid.shape[0], device=grid.device)
    blocked = grid[rows, target[:, 0], target[:, 1]]
    collision = blocked & (action != STAY)
    moved = ~blocked & (noise[:, 0] < config.p_move)
    position = torch.where(moved[:, None], target, position)
    true_bits = cell_bits[rows, :, position[:, 0], position[:, 1]]
    observation = true_bits ^ (noise[:, 1:] >= config.p_obs)
    return position, observation, collision
