"""QMDP: value iteration on the underlying MDP plus a belief readout (paper eq. 5)."""

from __future__ import annotations

import torch

from . import _validation as V
from .planning import ValueIteration

__all__ = ["QMDPLayer", "belief_readout"]


def belief_readout(belief: torch.Tensor, q_values: torch.Tensor) -> torch.Tensor:
    """Action values under a belief: ``q(a) = sum_s Q(s, a) b(s)`` (paper eq. 5).

    Args:
        belief: ``(B, *state)``, e.g. ``(B, L, M, N)`` or ``(B, S)``.
        q_values: ``(B, A, *state)``.

    Returns:
        ``(B, A)``.

    Example:
        >>> import torch
        >>> from algoprior import belief_readout
        >>> q = torch.tensor([[[1.0, 3.0], [2.0, 0.0]]])  # (B=1, A=2, S=2)
        >>> belief_readout(torch.tensor([[0.5, 0.5]]), q)
        tensor([[2., 1.]])
    """
    V.check_floating(belief, "belief")
    V.check_floating(q_values, "q_values")
    V.check_same_dtype(q_values, "q_values", belief, "belief")
    if belief.ndim < 2:
        raise ValueError(f"belief must have shape (B, *state), got {tuple(belief.shape)}")
    state = tuple(belief.shape[1:])
    syms = tuple(f"s{i}" for i in range(len(state)))
    V.check_shape(q_values, "q_values", ("B", "A") + syms, (belief.shape[0], None) + state)
    V.check_nonnegative(belief, "belief")
    V.check_finite(q_values, "q_values")
    return torch.bmm(q_values.flatten(2), belief.flatten(1).unsqueeze(-1)).squeeze(-1)


class QMDPLayer(ValueIteration):
    """QMDP planner: :func:`~algoprior.value_iteration` once per environment, readout every step.

    Args:
        transition: transition model (shared with the filter if you like).
        gamma: discount in ``[0, 1)``.
        num_iterations: ``K >= 1`` value-iteration steps.
        backward: ``"unrolled"``, ``"checkpoint"`` or ``"implicit"``.

    Shape:
        ``plan``: reward ``(B, A, *state)`` -> ``Q_K (B, A, *state)``;
        ``readout``: ``(B, *state)``, ``(B, A, *state)`` -> ``(B, A)``;
        ``forward``: reward, belief -> ``(B, A)``.

    Example:
        >>> import torch
        >>> from algoprior import QMDPLayer, TabularTransition
        >>> stay = TabularTransition.from_matrix(torch.eye(2).expand(2, 2, 2).clone())
        >>> qmdp = QMDPLayer(stay, gamma=0.5, num_iterations=2)
        >>> reward = torch.tensor([[[1.0, 0.0], [0.0, 2.0]]])  # (B=1, A=2, S=2)
        >>> q = qmdp.plan(reward)
        >>> qmdp.readout(torch.tensor([[1.0, 0.0]]), q)
        tensor([[1.5000, 0.5000]])
    """

    def plan(self, reward: torch.Tensor, initial_values: torch.Tensor | None = None,
             blocked: torch.Tensor | None = None) -> torch.Tensor:
        """``Q_K`` for ``reward (B, A, *state)``: ``(B, A, *state)``; ``blocked`` as in :func:`~algoprior.value_iteration`."""
        q, _ = super().forward(reward, initial_values, blocked)
        return q

    def readout(self, belief: torch.Tensor, q_values: torch.Tensor) -> torch.Tensor:
        """``q(a) = sum_s Q(s, a) b(s)``: ``(B, A)``."""
        return belief_readout(belief, q_values)

    def forward(self, reward: torch.Tensor, belief: torch.Tensor) -> torch.Tensor:
        """Plan and read out in one call: ``(B, A)``."""
        return self.readout(belief, self.plan(reward))

    def extra_repr(self) -> str:
        return f"gamma={self.gamma}, num_iterations={self.num_iterations}, backward={self.backward.value!r}"
