"""Clairvoyant QMDP expert: the demonstrator of the NavNet paper, built from algoprior layers.

The expert knows the true collision grid (every wall and every collider object), the goal and
the deterministic motion model; it does not know its pose. It starts from a uniform belief over
the free (cell, orientation) states, tracks the belief with a histogram Bayes filter on the
9-bit cone observations (``world/sensing.py``) and acts with QMDP on the true model:

* transition: ``GridTransition.from_kernel`` with a spatial kernel ``(1, A, L, M, N, L, 3, 3)``;
  forward into an occupied or off-grid cell keeps the pose, turns change the heading,
  the goal cell is absorbing (the episode ends there);
* reward ``(1, A, L, M, N)``: ``goal_reward`` for a move that enters the goal cell,
  ``-step_cost`` for every action, ``-collision_penalty`` for a forward move that is blocked;
* planning: ``QMDPLayer.plan`` (value iteration, ``num_iterations`` steps, discount ``gamma``)
  once per environment, ``belief_readout`` every step, action = argmax.

Nothing here is learned and nothing bypasses the library: the expert is what a NavNet computes
when its transition, reward and observation models are the true ones.

Task C: a clairvoyant expert knows every object, so Tasks B and C are the same problem for it
(same collision grid, same observations, same episodes). ``sensing_map="floor"`` is the variant
that keeps planning on the true collision grid but computes the filter's observation model on
the robot's walls-only floor map: unmapped furniture then reads as sensor noise, localisation
suffers and success drops while collisions stay near zero, the pattern of the paper's Task C
QMDP row. The default (``"collision"``) is the fully clairvoyant expert used for demonstrations.

Example:
    >>> import numpy as np
    >>> from examples.navnet.world.layout import Layout
    >>> walls = np.ones((5, 7), bool); walls[1:4, 1:6] = False
    >>> expert = ClairvoyantExpert()
    >>> expert.reset_grid(walls, goal=(2, 5))
    >>> expert.act({"cone": sensing.cone_observation(walls, (2, 1, 0))}, {}) in range(4)
    True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from algoprior import GridTransition, HistogramFilter, QMDPLayer, belief_readout, histogram_update

from examples.common.cli import check_discount
from examples.navnet.world import sensing
from examples.navnet.world.episodes import task_maps
from examples.navnet.world.grid import FORWARD, HEADINGS, NUM_ACTIONS, NUM_ORIENTATIONS, STAY, TURN_LEFT, TURN_RIGHT

__all__ = ["ExpertConfig", "ClairvoyantExpert", "true_kernel", "true_reward"]


@dataclass(frozen=True)
class ExpertConfig:
    """Design parameters of the clairvoyant expert (tuned on training seeds only).

    Attributes:
        noise: bit flip probability of the cone sensor model used by the filter.
        goal_reward: reward for entering the goal cell.
        step_cost: cost of every action.
        collision_penalty: cost of a blocked forward move.
        gamma: discount.
        num_iterations: value-iteration steps K.
        allow_stay: let the expert choose "stay". Staying never helps in a deterministic world,
            yet QMDP picks it when the belief is split between hypotheses that need opposite
            turns, and then it is stuck: the observation never changes. Off by default.
        sensing_map: map the filter's observation model is computed on: ``"collision"``
            (the true occupancy, fully clairvoyant) or ``"floor"`` (the robot's floor map; in
            Task C unmapped furniture then surprises the filter).
    """

    noise: float = sensing.CONE_NOISE
    goal_reward: float = 20.0
    step_cost: float = 0.1
    collision_penalty: float = 10.0
    gamma: float = 0.99
    num_iterations: int = 120
    allow_stay: bool = False
    sensing_map: str = "collision"

    def __post_init__(self) -> None:
        if not 0.0 < self.noise < 0.5:
            raise ValueError(f"noise must be in (0, 0.5), got {self.noise}")
        check_discount(self.gamma, "gamma")
        if self.num_iterations < 1:
            raise ValueError(f"num_iterations must be >= 1, got {self.num_iterations}")
        if self.sensing_map not in ("collision", "floor"):
            raise ValueError(f"sensing_map must be 'collision' or 'floor', got {self.sensing_map!r}")


def true_kernel(occupied: np.ndarray, goal: tuple[int, int]) -> torch.Tensor:
    """Deterministic spatial transition kernel of a grid.

    Args:
        occupied: bool ``(M, N)``, True = the robot cannot enter.
        goal: ``(i, j)`` absorbing goal cell.

    Returns:
        float64 ``(1, A, L, M, N, L, 3, 3)``: ``kernel[0, a, l, m, n, l2, 1 + di, 1 + dj]``
        is ``T((l, m, n), a, (l2, m + di, n + dj))``.

    Example:
        >>> occ = np.zeros((3, 3), bool); occ[1, 2] = True
        >>> k = true_kernel(occ, goal=(0, 0))
        >>> float(k[0, 0, 0, 1, 1, 0, 1, 1])  # forward east from (1, 1) is blocked: stay
        1.0
        >>> float(k[0, 0, 1, 1, 1, 1, 0, 1])  # forward north moves to (0, 1)
        1.0
    """
    occ = np.asarray(occupied, dtype=bool)
    m, n = occ.shape
    kernel = np.zeros((1, NUM_ACTIONS, NUM_ORIENTATIONS, m, n, NUM_ORIENTATIONS, 3, 3))
    padded = np.ones((m + 2, n + 2), dtype=bool)  # off-grid blocks like a wall
    padded[1:-1, 1:-1] = occ
    for l in range(NUM_ORIENTATIONS):
        di, dj = HEADINGS[l]
        blocked = padded[1 + di : 1 + di + m, 1 + dj : 1 + dj + n]
        kernel[0, FORWARD, l, :, :, l, 1 + di, 1 + dj] = ~blocked
        kernel[0, FORWARD, l, :, :, l, 1, 1] = blocked
        kernel[0, TURN_LEFT, l, :, :, (l + 1) % NUM_ORIENTATIONS, 1, 1] = 1.0
        kernel[0, TURN_RIGHT, l, :, :, (l - 1) % NUM_ORIENTATIONS, 1, 1] = 1.0
        kernel[0, STAY, l, :, :, l, 1, 1] = 1.0
    gi, gj = goal
    kernel[0, :, :, gi, gj] = 0.0
    for l in range(NUM_ORIENTATIONS):
        kernel[0, :, l, gi, gj, l, 1, 1] = 1.0  # absorbing: the episode ends at the goal
    return torch.from_numpy(kernel)


def true_reward(occupied: np.ndarray, goal: tuple[int, int], config: ExpertConfig) -> torch.Tensor:
    """Reward over state-action pairs.

    Returns:
        float64 ``(1, A, L, M, N)``; zero at the (absorbing) goal.
    """
    occ = np.asarray(occupied, dtype=bool)
    m, n = occ.shape
    reward = np.full((1, NUM_ACTIONS, NUM_ORIENTATIONS, m, n), -config.step_cost)
    padded = np.ones((m + 2, n + 2), dtype=bool)
    padded[1:-1, 1:-1] = occ
    gi, gj = goal
    for l in range(NUM_ORIENTATIONS):
        di, dj = HEADINGS[l]
        blocked = padded[1 + di : 1 + di + m, 1 + dj : 1 + dj + n]
        reward[0, FORWARD, l][blocked] -= config.collision_penalty
        # The cell from which forward enters the goal.
        si, sj = gi - di, gj - dj
        if 0 <= si < m and 0 <= sj < n and not occ[si, sj]:
            reward[0, FORWARD, l, si, sj] += config.goal_reward
    reward[0, :, :, gi, gj] = 0.0
    return torch.from_numpy(reward)


class ClairvoyantExpert:
    """QMDP policy on the true model with a histogram filter on cone observations.

    Implements the rollout ``Policy`` protocol: ``reset(layout, task, floor_map, goal)`` then
    ``act(observation, info) -> int`` once per step. ``observation["cone"]`` (9,) is the cone
    reading; if it is missing, the expert computes its own reading from ``info["pose"]`` (the
    pose is used for nothing else).

    Args:
        config: an ``ExpertConfig`` (default: the tuned design).
    """

    def __init__(self, config: ExpertConfig | None = None, **overrides) -> None:
        if config is None:
            config = ExpertConfig(**overrides)
        elif overrides:
            raise TypeError("pass either config or keyword overrides, not both")
        self.config = config
        self._q = None

    # ------------------------------------------------------------------ episodes
    def reset(self, layout, task: str, floor_map=None, goal=None) -> None:
        """Start an episode in ``layout`` under ``task`` (re-plans only for a new environment).

        ``floor_map`` and ``goal`` are the robot's inputs; the clairvoyant expert reads the
        true maps from ``layout`` instead (``goal`` may be ``(i, j)`` or a one-hot map and
        must agree with ``layout.goal`` when given).
        """
        floor, collide = task_maps(layout, task)
        if goal is not None:
            g = np.asarray(goal)
            cell = tuple(int(v) for v in (np.unravel_index(int(g.argmax()), g.shape) if g.ndim == 2 else g))
            if cell != tuple(layout.goal):
                raise ValueError(f"goal {cell} disagrees with layout.goal {tuple(layout.goal)}")
        sense = collide if self.config.sensing_map == "collision" else floor > 0.5
        self.reset_grid(collide, layout.goal, sensing_occupied=sense)

    def reset_grid(self, occupied, goal, *, sensing_occupied=None) -> None:
        """Start an episode on a bare occupancy grid (hand-made maps, tests).

        Args:
            occupied: bool ``(M, N)`` true collision grid.
            goal: ``(i, j)`` goal cell (free).
            sensing_occupied: bool ``(M, N)`` grid the observation model is computed on
                (default ``occupied``).
        """
        occ = np.asarray(occupied, dtype=bool)
        if occ.ndim != 2:
            raise ValueError(f"occupied must be a 2-D (M, N) grid, got shape {occ.shape}")
        goal = (int(goal[0]), int(goal[1]))
        if not (0 <= goal[0] < occ.shape[0] and 0 <= goal[1] < occ.shape[1]) or occ[goal]:
            raise ValueError(f"goal {goal} must be a free cell of the {occ.shape} grid")
        key = (occ.tobytes(), occ.shape, goal)
        if self._q is None or key != self._key:
            cfg = self.config
            kernel = true_kernel(occ, goal)
            self.transition = GridTransition.from_kernel(kernel)
            self.planner = QMDPLayer(self.transition, gamma=cfg.gamma, num_iterations=cfg.num_iterations)
            self.filter = HistogramFilter(self.transition, zero_mass="uniform")
            with torch.no_grad():
                self._q = self.planner.plan(true_reward(occ, goal, cfg))
            self._key = key
        sense = occ if sensing_occupied is None else np.asarray(sensing_occupied, dtype=bool)
        self._sense = sense
        self._world = occ  # what the sensor actually sees
        self._expected = sensing.expected_cone_observations(sense)
        prior = np.broadcast_to(~occ, (NUM_ORIENTATIONS, *occ.shape)).astype(np.float64)
        prior[:, goal[0], goal[1]] = 0.0  # an episode never starts at the goal
        self.belief = torch.from_numpy(prior / prior.sum())[None]
        self._last_action = None

    def act(self, observation: dict, info: dict | None = None) -> int:
        """Update the belief with this step's cone reading and return the QMDP action.

        Args:
            observation: dict with "cone" float (9,) (or the expert reads from ``info["pose"]``).
            info: dict with "pose" ``(i, j, l)`` (only needed without "cone").

        Returns:
            int action in ``[0, 4)``.
        """
        if self._q is None:
            raise RuntimeError("call reset(...) before act(...)")
        cone = observation.get("cone") if isinstance(observation, dict) else None
        if cone is None:
            if not info or "pose" not in info:
                raise ValueError('act needs observation["cone"] or info["pose"]')
            cone = sensing.cone_observation(self._world, info["pose"])
        z = sensing.cone_likelihood(cone, self._sense, noise=self.config.noise, expected=self._expected)
        z = torch.from_numpy(z.astype(np.float64))[None]
        with torch.no_grad():
            if self._last_action is None:
                self.belief = histogram_update(self.belief, z, zero_mass="uniform")
            else:
                self.belief = self.filter(self.belief, torch.tensor([self._last_action]), z)
            q = belief_readout(self.belief, self._q)
        self.last_q = q[0]
        if not self.config.allow_stay:
            q = q.clone()
            q[:, STAY] = -torch.inf
        self._last_action = int(torch.argmax(q[0]))
        return self._last_action

    def executed(self, action: int) -> None:
        """Record that ``action``, not the one :meth:`act` returned, was executed.

        The belief is then predicted with the action the robot really took, so the expert can
        label the states of another driver (DAgger).
        """
        if self._q is None or self._last_action is None:
            raise RuntimeError("executed() follows an act() call")
        if isinstance(action, bool) or not isinstance(action, (int, np.integer)) or not 0 <= action < NUM_ACTIONS:
            raise ValueError(f"action must be an int in [0, {NUM_ACTIONS}), got {action!r}")
        self._last_action = int(action)
