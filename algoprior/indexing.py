"""Soft indexing: the differentiable weighted sum that replaces indexing by an action."""

from __future__ import annotations

import math

import torch

from ._validation import (
    InputTypeError,
    check_floating,
    check_index_range,
    check_same_dtype,
    check_shape,
    check_tensor,
)

__all__ = ["soft_index"]


def soft_index(values: torch.Tensor, weights: torch.Tensor, dim: int) -> torch.Tensor:
    """Index ``values`` along ``dim`` by integer indices or by a weighted sum.

    QMDP-net's "soft indexing": with float ``weights`` the result is
    ``sum_d weights[..., d] * values[..., d, ...]``, which is differentiable in both;
    with int64 indices (or one-hot weights) it is exactly the hard index.

    Convention:
        ``weights`` carries the leading dims of ``values`` up to and including
        ``dim``; there is no broadcasting, every leading dim must match exactly.

    Args:
        values: tensor of shape ``(d_0, ..., d_dim, ..., d_n)``.
        weights: float tensor of shape ``values.shape[:dim + 1]``, or int64 indices in
            ``[0, d_dim)`` of shape ``values.shape[:dim]``.
        dim: the dim of ``values`` to index (negative values count from the end).

    Returns:
        Tensor of shape ``values.shape[:dim] + values.shape[dim + 1:]``.

    Raises:
        ValueError: wrong shape of ``weights``, indices out of range, bad ``dim``.
        TypeError: ``weights`` neither float (of the dtype of ``values``) nor int64.

    Example:
        >>> import torch
        >>> from algoprior import soft_index
        >>> q = torch.tensor([[1., 2., 3.], [4., 5., 6.]])  # (B, A)
        >>> soft_index(q, torch.tensor([2, 0]), dim=1)
        tensor([3., 4.])
        >>> soft_index(q, torch.tensor([[0., 0.5, 0.5], [1., 0., 0.]]), dim=1)
        tensor([2.5000, 4.0000])
    """
    values = check_tensor(values, "values")
    weights = check_tensor(weights, "weights")
    if isinstance(dim, bool) or not isinstance(dim, int):
        raise InputTypeError(f"dim must be an int, got {type(dim).__name__}")
    if not -values.ndim <= dim < values.ndim:
        raise ValueError(f"dim must lie in [{-values.ndim}, {values.ndim}) for values of rank {values.ndim}, got {dim}")
    dim = dim % values.ndim
    lead = tuple(values.shape[:dim])
    size = values.shape[dim]
    symbols = tuple(f"d{i}" for i in range(dim + 1))
    if weights.dtype == torch.int64:
        check_shape(weights, "weights (int64 indices)", symbols[:dim], lead)
        check_index_range(weights, "weights (int64 indices)", size)
    else:
        check_floating(weights, "weights")
        check_floating(values, "values")
        check_same_dtype(weights, "weights", values, "values")
        check_shape(weights, "weights", symbols, lead + (size,))
    return _soft_index(values, weights, dim)


def _soft_index(values: torch.Tensor, weights: torch.Tensor, dim: int) -> torch.Tensor:
    """:func:`soft_index` without checks (``dim`` non-negative)."""
    lead = tuple(values.shape[:dim])
    size = values.shape[dim]
    rest = tuple(values.shape[dim + 1 :])
    p, r = math.prod(lead), math.prod(rest)
    if weights.dtype == torch.int64:
        # advanced indexing: several times faster than gather on an expanded index
        rows = torch.arange(p, device=values.device)
        return values.reshape(p, size, r)[rows, weights.reshape(p)].reshape(lead + rest)
    out = torch.bmm(weights.reshape(p, 1, size), values.reshape(p, size, r))
    return out.reshape(lead + rest)
