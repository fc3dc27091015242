"""What NavNet carries from one step to the next, and what one observation contributes to a step.

:meth:`NavNet.step <examples.navnet.model.navnet.NavNet.step>` maps ``(NavNetState, observation,
previous action)`` to ``(NavNetState, logits)``. Both types are frozen: a step returns a new state
(``dataclasses.replace``) instead of changing the old one, so a belief is always an explicit
input and output, never hidden on the module.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch

__all__ = ["NavNetState", "StepEvidence"]


@dataclass(frozen=True)
class NavNetState:
    """The recurrent state of a batch of ``B`` episodes (``L`` orientations on an ``M x N`` grid).

    Attributes:
        q_values: ``(B, A, L, M, N)`` the plan the readout uses; a re-planning policy replaces it.
        map_embedding: ``(B, L, C, M, N)`` psi of the floor map, the map side of ``log z(s)``.
        initial_belief: ``(B, L, M, N)`` b_init, uniform over the free cells.
        belief: the filter's belief after the latest step ``(B, L, M, N)`` (logs in log space);
            None before the first observation.
        values: the latest readouts ``q_t (B, A)``, oldest first, at most ``history + 1``.
        image_features: the history actor's image features ``(B, F)`` of the same steps (else empty).
        plan_sections: the egocentric plan sections ``(B, w * w)`` of the same steps (only with
            ``plan_window``, else empty).
        previous_actions: the actions ``(B,)`` int64 taken before the latest step, oldest
            first, at most ``history``.
    """

    q_values: torch.Tensor
    map_embedding: torch.Tensor
    initial_belief: torch.Tensor
    belief: Optional[torch.Tensor] = None
    values: tuple[torch.Tensor, ...] = ()
    image_features: tuple[torch.Tensor, ...] = ()
    plan_sections: tuple[torch.Tensor, ...] = ()
    previous_actions: tuple[torch.Tensor, ...] = ()


@dataclass(frozen=True)
class StepEvidence:
    """What one observation contributes to a step, computed from the observation alone.

    :meth:`NavNet.forward` computes it for every step of a sequence in one batch (the image
    CNNs need no recurrence) and hands it to :meth:`NavNet.step` one step at a time.

    Attributes:
        likelihood: ``(B, L, M, N)`` what the filter multiplies in (:meth:`NavNet.likelihood_input`).
        image_features: ``(B, F)`` the history actor's image features, None for the linear actor.
    """

    likelihood: torch.Tensor
    image_features: Optional[torch.Tensor] = None
