"""The QMDP expert of the grid POMDP, built from algoprior's layers (batched over episodes).

It knows the true POMDP (:mod:`examples.qmdpnet.pomdp`): the grid, the goal, ``p_move`` and
``p_obs``, and each episode's true initial belief ``b0``; it does not know where in ``b0`` it
starts. It is what a QMDP-net computes when its models are the true ones:

* transition: ``GridTransition.from_kernel`` with the spatial kernel of :func:`~examples.qmdpnet.pomdp.true_kernel`;
* planning: ``QMDPLayer.plan`` on :func:`~examples.qmdpnet.pomdp.true_reward`, ``num_iterations`` steps
  (default ``N * N``, more than any path in an ``N x N`` grid is long), discount ``gamma``;
* filtering: ``HistogramFilter`` on the same transition with the likelihood
  :func:`~examples.qmdpnet.pomdp.observation_likelihood`;
* acting: ``belief_readout`` and the argmax over all five actions (stay included, as the
  reference code's ``qmdp_action``; ties go to the first action).

Example:
    >>> import torch
    >>> from examples.qmdpnet.pomdp import GridConfig, sample_environment
    >>> from examples.qmdpnet.rollout import rollout, stack_episodes
    >>> config = GridConfig(size=7)
    >>> episodes = stack_episodes([sample_environment(s, config, 2) for s in range(3)])
    >>> out = rollout(QMDPExpert(config), episodes, config)
    >>> out["success"].shape, out["actions"].shape[0]
    (torch.Size([6]), 6)
"""

from __future__ import annotations

import torch

from algoprior import GridTransition, HistogramFilter, QMDPLayer, belief_readout

from examples.qmdpnet.pomdp import GridConfig, neighbour_bits, observation_likelihood, true_kernel, true_reward

__all__ = ["QMDPExpert", "expert_q_values"]


def expert_q_values(grid: torch.Tensor, goal: torch.Tensor, config: GridConfig, num_iterations: int | None = None,
                    dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``Q_K(s, a)`` of the true POMDP's underlying MDP: ``(B, A, 1, N, N)``.

    Args:
        grid: bool ``(B, N, N)``.
        goal: int64 ``(B, 2)``.
        config: the POMDP.
        num_iterations: ``K`` (default ``N * N``).
        dtype: float dtype.
    """
    k = config.size**2 if num_iterations is None else num_iterations
    transition = GridTransition.from_kernel(true_kernel(grid, goal, config.p_move, dtype))
    planner = QMDPLayer(transition, gamma=config.gamma, num_iterations=k)
    with torch.no_grad():
        return planner.plan(true_reward(grid, goal, config, dtype))


class QMDPExpert:
    """Batched QMDP policy on the true model (the ``BatchPolicy`` protocol of :mod:`examples.qmdpnet.rollout`).

    Args:
        config: the POMDP (the expert's models are the true ones).
        num_iterations: value-iteration steps (default ``N * N``).
        dtype: float dtype of beliefs and values (float64: the reference).
    """

    def __init__(self, config: GridConfig, num_iterations: int | None = None, dtype: torch.dtype = torch.float64) -> None:
        self.config = config
        self.num_iterations = num_iterations
        self.dtype = dtype

    def reset(self, grid: torch.Tensor, goal: torch.Tensor, b0: torch.Tensor, env_index: torch.Tensor | None = None) -> None:
        """Plan for each environment and start each episode's belief at ``b0``.

        Args:
            grid: bool ``(B, N, N)`` per episode.
            goal: int64 ``(B, 2)``.
            b0: ``(B, N, N)`` non-negative initial beliefs (normalised here).
            env_index: optional int64 ``(B,)``: episodes with the same index share a grid and goal,
                and are planned once.
        """
        if env_index is None:
            env_index = torch.arange(grid.shape[0])
        first = torch.unique(env_index, return_inverse=True)
        unique, inverse = first
        # one representative episode per environment
        rep = torch.zeros(len(unique), dtype=torch.long)
        rep[inverse] = torch.arange(len(env_index))
        q = expert_q_values(grid[rep], goal[rep], self.config, self.num_iterations, self.dtype)
        self.q_values = q[inverse]
        self.transition = GridTransition.from_kernel(true_kernel(grid, goal, self.config.p_move, self.dtype))
        self.filter = HistogramFilter(self.transition, zero_mass="uniform")
        self.cell_bits = neighbour_bits(grid)
        b = b0.to(self.dtype)[:, None]
        self.belief = b / b.sum((1, 2, 3), keepdim=True)

    def act(self, last_action: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        """Filter with the last action and this observation, then the QMDP action: int64 ``(B,)``.

        Args:
            last_action: int64 ``(B,)`` (the initial "stay" at the first call).
            observation: bool ``(B, 4)`` bits.
        """
        z = observation_likelihood(self.cell_bits, observation, self.config.p_obs, self.dtype)
        with torch.no_grad():
            self.belief = self.filter(self.belief, last_action, z)
            self.last_q = belief_readout(self.belief, self.q_values)
        return self.last_q.argmax(1)
