"""Training losses of a NavNet: imitation, the auxiliary localisation loss and the detector's.

Every loss averages over the real (unpadded) steps of a batch of trajectories: ``mask`` is
bool ``(B, T)``, True on real steps.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

__all__ = ["masked_loss", "belief_nll", "cone_bce"]


def masked_loss(logits: torch.Tensor, actions: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Mean cross-entropy over real steps, number of correct argmax actions, number of steps."""
    picked = logits[mask]
    target = actions[mask]
    loss = F.cross_entropy(picked, target)
    correct = (picked.argmax(-1) == target).sum()
    return loss, correct, target.new_tensor(target.numel())


def belief_nll(beliefs: torch.Tensor, poses: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean ``-log b_t(true pose)`` over real steps: the auxiliary localisation loss.

    Imitation alone gives f_Z and f_T a learning signal only through the plan, and the plan
    is informative only once the belief localises: learned jointly from scratch, both stay
    diffuse and the actor settles for a reactive policy. The demonstrations' poses break
    that deadlock. They are used in training only; the network never sees a pose.

    Args:
        beliefs: ``(B, T, L, M, N)`` probabilities (after the observation at step ``t``).
        poses: int64 ``(B, T, 3)`` true poses ``(i, j, l)``.
        mask: bool ``(B, T)``.

    Example:
        >>> b = torch.full((1, 2, 4, 3, 3), 1 / 36)
        >>> round(float(belief_nll(b, torch.zeros(1, 2, 3, dtype=torch.long), torch.ones(1, 2, dtype=torch.bool))), 4)
        3.5835
    """
    bsz, t = mask.shape
    rows = torch.arange(bsz, device=poses.device)[:, None].expand(bsz, t)
    steps = torch.arange(t, device=poses.device)[None, :].expand(bsz, t)
    p_true = beliefs[rows, steps, poses[..., 2], poses[..., 0], poses[..., 1]]
    return -(torch.log(p_true.clamp_min(1e-30)) * mask).sum() / mask.sum().clamp_min(1)


def cone_bce(cone_logits: torch.Tensor, cones: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean binary cross-entropy of the obstacle detector against the cone readings, over real steps.

    Args:
        cone_logits: ``(B, T, 9)``; cones: ``(B, T, 9)`` in {0, 1}; mask: bool ``(B, T)``.
    """
    return F.binary_cross_entropy_with_logits(cone_logits[mask], cones[mask])
