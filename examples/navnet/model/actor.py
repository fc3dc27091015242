"""Actor components: q(a) (plus history and an image for Task C) -> action logits."""

from __future__ import annotations

from typing import Optional

import torch
from torch import nn
from torch.nn import functional as F

from .encoders import ImageEncoder

__all__ = ["LinearActor", "HistoryActor", "action_history", "value_history", "center_values"]


def _small_init(layer: nn.Linear, std: float = 0.01) -> None:
    """Near-zero output layer: the first logits are almost uniform whatever the scale of the
    planned values, so training does not start by unlearning a random strong preference."""
    nn.init.normal_(layer.weight, std=std)
    nn.init.zeros_(layer.bias)


def center_values(q_values: torch.Tensor) -> torch.Tensor:
    """Subtract the mean over actions (last dim).

    QMDP's choice is invariant to a common shift of q(a), but a fully connected layer is not:
    after K value-iteration steps the common part can be large (about K times the reward
    scale) and would swamp the action differences at initialisation.

    Example:
        >>> center_values(torch.tensor([[1.0, 2.0, 3.0, 6.0]])).tolist()
        [[-2.0, -1.0, 0.0, 3.0]]
    """
    return q_values - q_values.mean(dim=-1, keepdim=True)


class LinearActor(nn.Module):
    """Tasks A, B and the grid stage: one fully connected layer on q(a) (centred over actions).

    Shape:
        - Input: ``q (B, T, A)``.
        - Output: logits ``(B, T, A)``.

    Example:
        >>> LinearActor(4)(torch.zeros(2, 5, 4)).shape
        torch.Size([2, 5, 4])
    """

    def __init__(self, num_actions: int = 4) -> None:
        super().__init__()
        self.fc = nn.Linear(num_actions, num_actions)
        _small_init(self.fc)

    def forward(self, q_values: torch.Tensor, **_: torch.Tensor) -> torch.Tensor:
        return self.fc(center_values(q_values))


def value_history(q_values: torch.Tensor, history: int) -> torch.Tensor:
    """Stack ``q_t, q_{t-1}, ..., q_{t-history}`` along the last dim (zeros before ``t = 0``).

    Args:
        q_values: ``(B, T, A)``.
        history: number of past steps.

    Returns:
        ``(B, T, (history + 1) * A)``.

    Example:
        >>> q = torch.arange(3.0).view(1, 3, 1)
        >>> value_history(q, 2)[0].tolist()
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 1.0, 0.0]]
    """
    b, t, a = q_values.shape
    padded = torch.cat([q_values.new_zeros(b, history, a), q_values], dim=1)
    return torch.cat([padded[:, history - tau : history - tau + t] for tau in range(history + 1)], dim=2)


def action_history(actions: torch.Tensor, num_actions: int, history: int) -> torch.Tensor:
    """One-hot previous actions ``u_{t-1}, ..., u_{t-history}`` for every step (zeros before the start).

    Args:
        actions: int64 ``(B, T)``, ``actions[:, t]`` is the action taken at step ``t``.
        num_actions: ``|A|``.
        history: number of previous actions.

    Returns:
        ``(B, T, history * num_actions)``.

    Example:
        >>> action_history(torch.tensor([[1, 0, 2]]), 3, 1)[0].tolist()
        [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]
    """
    b, t = actions.shape
    onehot = F.one_hot(actions.clamp(0, num_actions - 1), num_actions).float()
    padded = torch.cat([onehot.new_zeros(b, history, num_actions), onehot], dim=1)
    return torch.cat([padded[:, history - tau : history - tau + t] for tau in range(1, history + 1)], dim=2)


class HistoryActor(nn.Module):
    """Task C actor (Fig. 5): its own image CNN F_o plus pi_t into fc layers.

    pi_t holds the current and ``history`` past action-value vectors ``q_{t-tau}`` (each
    centred over actions, see :func:`center_values`) and the
    ``history`` previous actions ``u_{t-tau}`` (one-hot). The image CNN has the structure of
    f_Z's F_o, with separate weights.

    Two extensions the paper proposes for Task C (Sec. V: "multiple steps of past camera
    observations" and "a larger local section of the high-level plan"), both off by default:
    ``image_history`` feeds the image features of the past ``history`` steps as well, and
    ``plan_window > 0`` adds the egocentric ``plan_window x plan_window`` section of the plan
    (:func:`~examples.navnet.model.plan_section.plan_section`) to pi_t.

    Shape:
        - Input: ``q (B, T, A)``, ``image_features (B, T, F)`` from :attr:`image_encoder`,
          ``actions`` int64 ``(B, T)`` (the action taken at each step; shifted inside), and
          with ``plan_window``: ``plan_section (B, T, plan_window ** 2)``.
        - Output: logits ``(B, T, A)``.

    Example:
        >>> actor = HistoryActor(4, 2, 16, image_encoder=ImageEncoder((60, 80, 3), (4, 4, 4), 8), features=8)
        >>> actor(torch.zeros(1, 3, 4), image_features=torch.zeros(1, 3, 8),
        ...       actions=torch.zeros(1, 3, dtype=torch.long)).shape
        torch.Size([1, 3, 4])
    """

    def __init__(self, num_actions: int, history: int, hidden: int, *, image_encoder: ImageEncoder,
                 features: int, image_history: bool = False, plan_window: int = 0) -> None:
        super().__init__()
        self.num_actions = num_actions
        self.history = history
        self.image_history = bool(image_history)
        self.plan_window = int(plan_window)
        self.image_encoder = image_encoder
        plan_size = (history + 1) * num_actions + history * num_actions + self.plan_window ** 2
        self.plan_fc = nn.Sequential(nn.Linear(plan_size, hidden), nn.ReLU(inplace=True))
        image_size = features * (history + 1 if self.image_history else 1)
        self.head = nn.Sequential(
            nn.Linear(hidden + image_size, hidden), nn.ReLU(inplace=True),
            nn.Linear(hidden, num_actions),
        )
        _small_init(self.head[-1])

    def forward(self, q_values: torch.Tensor, *, image_features: torch.Tensor, actions: torch.Tensor,
                plan_section: Optional[torch.Tensor] = None, **_: torch.Tensor) -> torch.Tensor:
        parts = [value_history(center_values(q_values), self.history),
                 action_history(actions, self.num_actions, self.history)]
        if self.plan_window:
            want = (*q_values.shape[:2], self.plan_window ** 2)
            if plan_section is None or tuple(plan_section.shape) != want:
                got = None if plan_section is None else tuple(plan_section.shape)
                raise ValueError(f"plan_section must have shape {want} for plan_window={self.plan_window}, got {got}")
            parts.append(plan_section)
        if self.image_history:
            image_features = value_history(image_features, self.history)
        return self.head(torch.cat([self.plan_fc(torch.cat(parts, dim=2)), image_features], dim=2))
