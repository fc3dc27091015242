"""VIN written the way the reference PyTorch code writes it: one ``conv2d`` over ``cat(r, v)`` per iteration.

The same network as :class:`examples.vin.model.VIN` (the same parameters, the same arithmetic
up to summation order) without algoprior: the baseline of ``benchmarks/vin.py`` and the
reference of the test that both compute the same logits and gradients. :func:`copy_weights`
moves its weights into a :class:`~examples.vin.model.VIN`.

Example:
    >>> import torch
    >>> from examples.vin.data import network_inputs
    >>> from examples.vin.model import VIN, VINConfig
    >>> _ = torch.manual_seed(0)
    >>> plain, vin = PlainVIN(k=4), VIN(VINConfig(k=4))
    >>> copy_weights(plain, vin)
    >>> grids, goals = (torch.rand(2, 6, 6) > 0.7).float(), torch.tensor([[2, 2], [3, 4]])
    >>> q_plain = plain.q_values(network_inputs(grids, goals))
    >>> bool(torch.allclose(q_plain, vin.q_values(grids, goals), atol=1e-5))
    True
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["PlainVIN", "copy_weights"]


class PlainVIN(nn.Module):
    """VIN with its VI module as ``K`` plain convolutions of ``cat(r, v)`` and a max over channels.

    The max is ``torch.max(q, dim=1)``, values and indices, as the reference writes it (its
    gradient goes to one maximising channel, as algoprior's does). With ``values_only_max``
    it is ``q.amax(1)``, the values alone, faster on CPU (its gradient is split among ties).

    Shape:
        image ``(E, 2, M, M)`` -> Q-values ``(E, l_q, M, M)``; logits at cells ``(S, 8)``.
    """

    def __init__(self, k: int = 10, l_h: int = 150, l_q: int = 10, values_only_max: bool = False) -> None:
        super().__init__()
        self.k = k
        self.values_only_max = values_only_max
        self.h = nn.Conv2d(2, l_h, 3, padding=1, bias=True)
        self.r = nn.Conv2d(l_h, 1, 1, bias=False)
        self.q = nn.Conv2d(1, l_q, 3, padding=1, bias=False)
        self.w = nn.Parameter(torch.randn(l_q, 1, 3, 3) * 0.1)
        self.fc = nn.Linear(l_q, 8, bias=False)

    def q_values(self, image: torch.Tensor) -> torch.Tensor:
        r = self.r(self.h(image))
        q = self.q(r)
        v = self._max(q)
        weight = torch.cat([self.q.weight, self.w], 1)
        for _ in range(self.k):
            q = F.conv2d(torch.cat([r, v], 1), weight, padding=1)
            v = self._max(q)
        return q

    def _max(self, q: torch.Tensor) -> torch.Tensor:
        if self.values_only_max:
            return q.amax(1, keepdim=True)
        return torch.max(q, dim=1, keepdim=True).values  # as the reference: values and indices

    def forward(self, image: torch.Tensor, sample_env: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        q = self.q_values(image)
        return self.fc(q[sample_env, :, positions[:, 0], positions[:, 1]])


def copy_weights(plain: PlainVIN, vin) -> None:
    """Load ``plain``'s weights into ``vin`` (an :class:`~examples.vin.model.VIN` of the same sizes)."""
    with torch.no_grad():
        for name in ("h", "r", "q", "fc"):
            getattr(vin, name).load_state_dict(getattr(plain, name).state_dict())
        vin.transition.weight.copy_(plain.w.unsqueeze(2))  # (l_q, 1, 3, 3) -> (A, L, L, k, k)
