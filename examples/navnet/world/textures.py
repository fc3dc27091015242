"""Procedural texture images for walls, floors and furniture (numpy only).

Each texture is one repeat tile, an ``(S, S, 3)`` uint8 RGB image, a pure function of its
``TextureParams`` (the tile's own noise comes from ``numpy.random.default_rng(params.seed)``).
"""

from __future__ import annotations

import numpy as np

from .layout import PATTERNS, TextureParams

__all__ = ["TILE_SIZE", "texture_tile", "grain_tile"]

TILE_SIZE = 64


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Periodic value noise in [0, 1], ``(size, size)``, bilinear over a ``cells x cells`` lattice."""
    lattice = rng.random((cells, cells))
    t = np.arange(size) * cells / size
    i0 = np.floor(t).astype(int) % cells
    i1 = (i0 + 1) % cells
    f = t - np.floor(t)
    f = f * f * (3 - 2 * f)  # smoothstep
    rows = lattice[i0] * (1 - f)[:, None] + lattice[i1] * f[:, None]
    return rows[:, i0] * (1 - f)[None, :] + rows[:, i1] * f[None, :]


def texture_tile(params: TextureParams, size: int = TILE_SIZE) -> np.ndarray:
    """Render one repeat tile of a procedural texture.

    Args:
        params: pattern, colours, scale and seed.
        size: tile side in pixels.

    Returns:
        ``(size, size, 3)`` uint8 RGB.

    Example:
        >>> tile = texture_tile(TextureParams("bricks", (0.7, 0.3, 0.2), (0.9, 0.9, 0.85), 2, 1))
        >>> tile.shape, tile.dtype.name
        ((64, 64, 3), 'uint8')
    """
    if not isinstance(params, TextureParams):
        raise TypeError(f"params must be TextureParams, got {type(params).__name__}")
    if params.pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {params.pattern!r}")
    rng = np.random.default_rng(params.seed)
    a = np.asarray(params.color_a, dtype=np.float64)
    b = np.asarray(params.color_b, dtype=np.float64)
    s = int(params.scale)
    y, x = np.mgrid[0:size, 0:size] / size  # in [0, 1)
    pattern = params.pattern
    if pattern == "plain":
        mix = np.zeros((size, size))
    elif pattern == "stripes":
        mix = ((x * s * 2) % 2 < 1).astype(float) * 0.8
    elif pattern == "checker":
        mix = (((np.floor(x * s * 2) + np.floor(y * s * 2)) % 2) == 1).astype(float)
    elif pattern == "bricks":
        rows = max(2, 2 * s)
        row = np.floor(y * rows)
        offset = (row % 2) * 0.5
        bx = (x * max(1, s) + offset) % 1.0
        by = (y * rows) % 1.0
        mortar = (bx < 0.06) | (by < 0.12)
        mix = mortar.astype(float)
        # brick-to-brick colour variation
        brick_id = (row * 7 + np.floor(x * max(1, s) + offset) * 13) % 5
        shade = 1.0 + 0.06 * (brick_id - 2)
        a_img = a[None, None, :] * shade[..., None]
        img = a_img * (1 - mix[..., None]) + b[None, None, :] * mix[..., None]
        return _finish(img, rng, size)
    elif pattern == "planks":
        rows = max(2, 2 * s)
        row = np.floor(y * rows)
        seam = ((y * rows) % 1.0) < 0.07
        grain = _smooth_noise(rng, size, 16)
        stretched = np.sin((x * 3 + grain * 2 + row * 0.37) * np.pi * 4) * 0.5 + 0.5
        mix = 0.35 * stretched + 0.25 * ((row * 5) % 3) / 2
        mix = np.where(seam, 1.0, mix)
    elif pattern == "noise":
        mix = 0.6 * _smooth_noise(rng, size, 2 * s + 2) + 0.4 * _smooth_noise(rng, size, 8 * s)
    elif pattern == "dots":
        cx = (x * s * 2) % 1.0 - 0.5
        cy = (y * s * 2) % 1.0 - 0.5
        mix = ((cx**2 + cy**2) < 0.08).astype(float)
    else:  # pragma: no cover - guarded above
        raise ValueError(pattern)
    img = a[None, None, :] * (1 - mix[..., None]) + b[None, None, :] * mix[..., None]
    return _finish(img, rng, size)


def _finish(img: np.ndarray, rng: np.random.Generator, size: int) -> np.ndarray:
    img = img * (1.0 + 0.05 * (rng.random((size, size, 1)) - 0.5))  # fine grain so surfaces read as material
    return (np.clip(img, 0, 1) * 255).round().astype(np.uint8)


def grain_tile(kind: str, seed: int, size: int = TILE_SIZE) -> np.ndarray:
    """A light grey detail texture that multiplies a part's colour: ``"wood"`` or ``"fabric"``.

    Example:
        >>> grain_tile("wood", 3).shape
        (64, 64, 3)
    """
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size] / size
    if kind == "wood":
        warp = _smooth_noise(rng, size, 4)
        rings = np.sin((y * 6 + warp * 1.5) * np.pi * 2) * 0.5 + 0.5
        value = 0.78 + 0.22 * rings - 0.08 * _smooth_noise(rng, size, 32)
    elif kind == "fabric":
        weave = ((np.floor(x * 32) + np.floor(y * 32)) % 2) * 0.06
        value = 0.85 + weave + 0.09 * _smooth_noise(rng, size, 8)
    else:
        raise ValueError(f"kind must be 'wood' or 'fabric', got {kind!r}")
    value = np.clip(value, 0, 1)
    return (np.repeat(value[..., None], 3, axis=2) * 255).round().astype(np.uint8)
