"""Private tensor helpers: grid padding with its exact adjoint, and a safe logsumexp."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .indexing import soft_index

BOUNDARIES = ("zero", "wrap")


def _wrap_index(size: int, lo: int, hi: int, device: torch.device) -> torch.Tensor:
    return torch.arange(-lo, size + hi, device=device) % size


def pad_grid(x: torch.Tensor, lo: int, hi: int, boundary: str, fill: float = 0.0) -> torch.Tensor:
    """Pad the last two dims by ``lo`` before and ``hi`` after each.

    ``boundary="zero"`` fills with ``fill`` (0 for values, -inf for log values);
    ``"wrap"`` reads the torus.
    """
    if lo == 0 and hi == 0:
        return x
    if boundary == "zero":
        return F.pad(x, (lo, hi, lo, hi), value=fill)
    m, n = x.shape[-2:]
    if lo <= m and hi <= m and lo <= n and hi <= n and x.ndim in (3, 4):
        return F.pad(x, (lo, hi, lo, hi), mode="circular")
    x = x.index_select(-2, _wrap_index(m, lo, hi, x.device))
    return x.index_select(-1, _wrap_index(n, lo, hi, x.device))


def pad_grid_adjoint(y: torch.Tensor, lo: int, hi: int, boundary: str) -> torch.Tensor:
    """Adjoint of :func:`pad_grid` (with ``fill=0``): crop, or fold the overflow back (wrap)."""
    mp, np_ = y.shape[-2:]
    m, n = mp - lo - hi, np_ - lo - hi
    if boundary == "zero":
        return y[..., lo : lo + m, lo : lo + n]
    out = y.new_zeros(y.shape[:-2] + (m, np_))
    out = out.index_add(-2, _wrap_index(m, lo, hi, y.device), y)
    res = y.new_zeros(y.shape[:-2] + (m, n))
    return res.index_add(-1, _wrap_index(n, lo, hi, y.device), out)


def logsumexp(x: torch.Tensor, dim: int | tuple[int, ...]) -> torch.Tensor:
    """``log(sum(exp(x)))`` over ``dim`` that also differentiates where all terms are -inf.

    ``torch.logsumexp`` returns -inf there but a NaN gradient; here the gradient is 0,
    so log beliefs that are exactly zero somewhere never poison a backward pass.
    """
    m = x.detach().amax(dim=dim, keepdim=True)
    m = torch.where(torch.isfinite(m), m, torch.zeros_like(m))
    s = torch.exp(x - m).sum(dim=dim, keepdim=True)
    pos = s > 0
    out = torch.where(pos, torch.log(torch.where(pos, s, torch.ones_like(s))), -torch.inf) + m
    dims = (dim,) if isinstance(dim, int) else dim
    return out.squeeze(dims)


def log_soft_index(log_values: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """Select actions in log space: hard index, or log of the weighted mixture."""
    if action.dtype == torch.int64:
        return soft_index(log_values, action, 1)
    logw = torch.log(action).reshape(action.shape + (1,) * (log_values.ndim - 2))
    return logsumexp(log_values + logw, 1)
