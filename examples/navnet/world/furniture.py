"""3-D shapes of the 23 furniture kinds, composed of boxes, cylinders and spheres.

Each kind is a function returning a list of ``Part`` in the object's local frame:
metres, origin at the cell centre on the floor, ``+x`` = the object's front, ``+z`` up.
A part's ``material`` is a role name resolved by ``scene.py`` against the object's
colour (``"main"``, ``"wood"``, ``"fabric"``, ``"dark"``, ...) or an RGB triple.
Everything fits inside the cell (|x|, |y| <= 0.46) so neighbouring objects never overlap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Union

import numpy as np

from .layout import FURNITURE

__all__ = ["Part", "furniture_parts", "SHAPES", "MATERIAL_ROLES", "MAIN_COLOR_SCALE"]

Material = Union[str, tuple[float, float, float]]

#: Material roles resolved by the scene; any other material is an explicit RGB triple.
MATERIAL_ROLES = (
    "main", "wood", "wood_light", "wood_dark", "fabric", "cushion", "dark",
    "white", "black", "metal", "glass", "screen", "sheet", "shade",
)


@dataclass(frozen=True)
class Part:
    """One primitive of a furniture model.

    ``material`` is a role name, an RGB triple, or ``(role, factor)`` for a role's colour
    scaled by ``factor``.

    Attributes:
        shape: ``"box"``, ``"cylinder"`` or ``"sphere"``.
        center: ``(x, y, z)`` in the object's frame.
        size: box half extents ``(hx, hy, hz)``; cylinder ``(radius, half_length)``;
            sphere ``(radius,)``.
        material: role name or RGB triple.
        axis: cylinder axis, ``"x"``, ``"y"`` or ``"z"``.
    """

    shape: str
    center: tuple[float, float, float]
    size: tuple[float, ...]
    material: Material
    axis: str = "z"


def _box(c, h, m) -> Part:
    return Part("box", tuple(c), tuple(h), m)


def _cyl(c, r, hl, m, axis="z") -> Part:
    return Part("cylinder", tuple(c), (r, hl), m, axis)


def _legs(hx: float, hy: float, height: float, t: float, m: Material, z0: float = 0.0) -> list[Part]:
    return [_box((sx * hx, sy * hy, z0 + height / 2), (t, t, height / 2), m) for sx in (-1, 1) for sy in (-1, 1)]


def _chair(rng):
    parts = [_box((0, 0, 0.46), (0.23, 0.23, 0.03), "wood")]
    parts += _legs(0.2, 0.2, 0.43, 0.025, "wood_dark")
    for sy in (-1, 1):
        parts.append(_box((-0.2, sy * 0.2, 0.73), (0.025, 0.025, 0.27), "wood_dark"))
    parts.append(_box((-0.2, 0, 0.9), (0.025, 0.2, 0.08), "wood"))
    parts.append(_box((-0.2, 0, 0.68), (0.02, 0.2, 0.03), "wood"))
    return parts


def _armchair(rng):
    parts = [_box((0, 0, 0.22), (0.34, 0.4, 0.13), "fabric")]
    parts.append(_box((0.05, 0, 0.39), (0.29, 0.29, 0.06), "cushion"))
    parts.append(_box((-0.27, 0, 0.62), (0.08, 0.4, 0.3), "fabric"))
    for sy in (-1, 1):
        parts.append(_box((0.0, sy * 0.34, 0.46), (0.34, 0.07, 0.12), "fabric"))
    parts += _legs(0.3, 0.35, 0.09, 0.03, "wood_dark")
    return parts


def _stool(rng):
    parts = [_cyl((0, 0, 0.63), 0.2, 0.03, "wood")]
    parts += _legs(0.12, 0.12, 0.6, 0.022, "wood_dark")
    parts += [_box((0, sy * 0.12, 0.25), (0.12, 0.012, 0.012), "wood_dark") for sy in (-1, 1)]
    parts += [_box((sx * 0.12, 0, 0.32), (0.012, 0.12, 0.012), "wood_dark") for sx in (-1, 1)]
    return parts


def _table(rng):
    parts = [_box((0, 0, 0.73), (0.43, 0.43, 0.03), "wood")]
    parts += _legs(0.37, 0.37, 0.7, 0.035, "wood_dark")
    parts += [_box((0, sy * 0.37, 0.64), (0.34, 0.015, 0.05), "wood_dark") for sy in (-1, 1)]
    if rng.random() < 0.6:  # a vase on the table
        parts.append(_cyl((0.05, -0.08, 0.85), 0.05, 0.09, tuple(rng.uniform(0.2, 0.9, 3).round(3))))
    return parts


def _coffee_table(rng):
    parts = [_box((0, 0, 0.4), (0.4, 0.3, 0.03), "wood")]
    parts.append(_box((0, 0, 0.12), (0.36, 0.26, 0.015), "wood_dark"))
    parts += _legs(0.36, 0.26, 0.38, 0.03, "wood_dark")
    parts.append(_box((0.1, 0.08, 0.445), (0.12, 0.08, 0.015), tuple(rng.uniform(0.2, 0.9, 3).round(3))))
    return parts


def _desk(rng):
    parts = [_box((0, 0, 0.75), (0.3, 0.45, 0.025), "wood")]
    parts.append(_box((0, -0.3, 0.36), (0.28, 0.14, 0.36), "wood"))
    for k, z in enumerate((0.16, 0.4, 0.62)):
        parts.append(_box((0.285, -0.3, z), (0.008, 0.12, 0.09), "wood_light"))
        parts.append(_box((0.295, -0.3, z + 0.03), (0.008, 0.04, 0.012), "metal"))
    parts += [_box((sx * 0.26, 0.41, 0.36), (0.03, 0.03, 0.37), "wood_dark") for sx in (-1, 1)]
    parts.append(_box((-0.15, 0.08, 0.82), (0.03, 0.04, 0.05), "black"))
    parts.append(_box((-0.15, 0.08, 0.99), (0.015, 0.23, 0.14), "black"))
    parts.append(_box((-0.133, 0.08, 0.99), (0.003, 0.21, 0.12), "screen"))
    parts.append(_box((0.1, 0.08, 0.78), (0.06, 0.17, 0.01), (0.25, 0.25, 0.27)))
    return parts


def _bed(rng):
    parts = [_box((0, 0, 0.17), (0.45, 0.43, 0.13), "wood")]
    parts += _legs(0.42, 0.4, 0.06, 0.03, "wood_dark")
    parts.append(_box((0.02, 0, 0.37), (0.42, 0.41, 0.07), "sheet"))
    parts.append(_box((0.13, 0, 0.43), (0.31, 0.42, 0.045), "fabric"))
    parts.append(_box((-0.32, 0, 0.47), (0.08, 0.3, 0.05), "white"))
    parts.append(_box((-0.44, 0, 0.5), (0.025, 0.45, 0.48), "wood_dark"))
    parts.append(_box((0.445, 0, 0.3), (0.015, 0.45, 0.22), "wood_dark"))
    return parts


def _sofa(rng):
    parts = [_box((0, 0, 0.22), (0.34, 0.46, 0.13), "fabric")]
    parts += [_box((0.05, sy * 0.19, 0.41), (0.29, 0.185, 0.06), "cushion") for sy in (-1, 1)]
    parts.append(_box((-0.28, 0, 0.58), (0.08, 0.46, 0.28), "fabric"))
    parts += [_box((-0.17, sy * 0.19, 0.62), (0.05, 0.18, 0.16), "cushion") for sy in (-1, 1)]
    parts += [_box((0.0, sy * 0.41, 0.44), (0.34, 0.055, 0.12), "fabric") for sy in (-1, 1)]
    parts += _legs(0.3, 0.42, 0.09, 0.03, "wood_dark")
    return parts


def _bench(rng):
    parts = [_box((0, 0, 0.46), (0.19, 0.45, 0.035), "wood")]
    parts += [_box((0, sy * 0.38, 0.21), (0.16, 0.03, 0.21), "wood_dark") for sy in (-1, 1)]
    parts.append(_box((0, 0, 0.15), (0.03, 0.36, 0.03), "wood_dark"))
    return parts


def _wardrobe(rng):
    parts = [_box((-0.16, 0, 0.7), (0.28, 0.44, 0.62), "wood")]
    parts.append(_box((-0.16, 0, 0.05), (0.27, 0.43, 0.05), "wood_dark"))
    parts.append(_box((-0.16, 0, 1.34), (0.3, 0.46, 0.025), "wood_dark"))
    for sy in (-1, 1):
        parts.append(_box((0.125, sy * 0.215, 0.71), (0.01, 0.2, 0.58), "wood_light"))
        parts.append(_box((0.14, sy * 0.04, 0.78), (0.012, 0.01, 0.09), "metal"))
    return parts


_BOOK_COLORS = ((0.7, 0.15, 0.12), (0.15, 0.3, 0.6), (0.2, 0.5, 0.25), (0.85, 0.75, 0.3), (0.9, 0.9, 0.85),
                (0.35, 0.2, 0.45), (0.1, 0.1, 0.1), (0.8, 0.45, 0.15))


def _bookshelf(rng):
    x0, depth = -0.25, 0.17
    parts = [_box((x0, sy * 0.42, 0.66), (depth, 0.025, 0.66), "wood") for sy in (-1, 1)]
    parts.append(_box((-0.415, 0, 0.66), (0.01, 0.42, 0.66), "wood_dark"))
    shelves = (0.03, 0.36, 0.69, 1.02, 1.31)
    parts += [_box((x0, 0, z), (depth, 0.4, 0.02), "wood") for z in shelves]
    for z in shelves[:4]:
        y = -0.38
        while True:
            w = float(rng.uniform(0.02, 0.045))
            if y + 2 * w > 0.38:
                break
            h = float(rng.uniform(0.1, 0.14))
            if rng.random() < 0.85:
                color = _BOOK_COLORS[int(rng.integers(len(_BOOK_COLORS)))]
                parts.append(_box((x0 + 0.02, y + w, z + 0.02 + h), (0.12, w * 0.92, h), color))
            y += 2 * w
    return parts


def _cabinet(rng):
    parts = [_box((-0.2, 0, 0.44), (0.22, 0.42, 0.42), "wood")]
    parts.append(_box((-0.2, 0, 0.885), (0.24, 0.44, 0.025), "wood_dark"))
    parts.append(_box((-0.2, 0, 0.03), (0.21, 0.41, 0.03), "wood_dark"))
    for sy in (-1, 1):
        parts.append(_box((0.025, sy * 0.205, 0.46), (0.008, 0.195, 0.38), "wood_light"))
        parts.append(_box((0.036, sy * 0.04, 0.6), (0.008, 0.01, 0.07), "metal"))
    return parts


def _dresser(rng):
    parts = [_box((-0.18, 0, 0.46), (0.24, 0.42, 0.44), "wood")]
    parts.append(_box((-0.18, 0, 0.915), (0.26, 0.44, 0.02), "wood_dark"))
    for z in (0.18, 0.46, 0.74):
        parts.append(_box((0.065, 0, z), (0.01, 0.4, 0.12), "wood_light"))
        parts += [_box((0.08, sy * 0.2, z), (0.012, 0.03, 0.012), "metal") for sy in (-1, 1)]
    parts.append(_box((-0.38, 0, 1.24), (0.02, 0.3, 0.3), "wood_dark"))
    parts.append(_box((-0.355, 0, 1.24), (0.005, 0.26, 0.26), "glass"))
    return parts


def _nightstand(rng):
    parts = [_box((-0.2, 0, 0.27), (0.2, 0.2, 0.27), "wood")]
    parts.append(_box((0.005, 0, 0.4), (0.008, 0.18, 0.09), "wood_light"))
    parts.append(_box((0.018, 0, 0.4), (0.01, 0.03, 0.012), "metal"))
    parts.append(_cyl((-0.2, 0, 0.56), 0.07, 0.02, "metal"))
    parts.append(_cyl((-0.2, 0, 0.68), 0.012, 0.11, "metal"))
    parts.append(_cyl((-0.2, 0, 0.83), 0.12, 0.08, "shade"))
    return parts


def _tv_stand(rng):
    parts = [_box((-0.2, 0, 0.22), (0.2, 0.45, 0.22), "wood")]
    parts.append(_box((0.005, 0, 0.22), (0.006, 0.4, 0.15), "wood_dark"))
    parts.append(_box((-0.25, 0, 0.455), (0.08, 0.14, 0.015), "black"))
    parts.append(_box((-0.27, 0, 0.52), (0.02, 0.03, 0.06), "black"))
    parts.append(_box((-0.27, 0, 0.82), (0.02, 0.44, 0.26), "black"))
    parts.append(_box((-0.248, 0, 0.82), (0.003, 0.42, 0.24), "screen"))
    return parts


def _floor_lamp(rng):
    return [
        _cyl((0, 0, 0.02), 0.16, 0.02, "dark"),
        _cyl((0, 0, 0.7), 0.018, 0.68, "metal"),
        _cyl((0, 0, 1.38), 0.2, 0.14, "shade"),
    ]


def _plant(rng):
    parts = [
        _cyl((0, 0, 0.17), 0.17, 0.17, (0.72, 0.36, 0.2)),
        _cyl((0, 0, 0.35), 0.18, 0.025, (0.6, 0.3, 0.17)),
        _cyl((0, 0, 0.37), 0.15, 0.01, (0.22, 0.15, 0.1)),
        _cyl((0, 0, 0.55), 0.03, 0.2, (0.35, 0.25, 0.12)),
    ]
    for _ in range(int(rng.integers(4, 8))):
        ang = rng.uniform(0, 2 * np.pi)
        rad = rng.uniform(0.0, 0.17)
        z = rng.uniform(0.62, 1.0)
        shade = float(rng.uniform(0.7, 1.15))
        parts.append(Part("sphere", (rad * np.cos(ang), rad * np.sin(ang), z), (float(rng.uniform(0.12, 0.2)),),
                          ("main", shade)))
    return parts


def _fridge(rng):
    parts = [_box((-0.12, 0, 0.66), (0.3, 0.38, 0.66), "white")]
    parts.append(_box((0.185, 0, 0.44), (0.008, 0.37, 0.42), "white"))
    parts.append(_box((0.185, 0, 1.09), (0.008, 0.37, 0.21), "white"))
    parts.append(_box((0.19, 0, 0.875), (0.005, 0.38, 0.008), "dark"))
    parts.append(_box((0.2, 0.3, 0.6), (0.012, 0.015, 0.16), "metal"))
    parts.append(_box((0.2, 0.3, 1.02), (0.012, 0.015, 0.08), "metal"))
    return parts


def _stove(rng):
    parts = [_box((-0.1, 0, 0.43), (0.32, 0.38, 0.43), "white")]
    parts.append(_box((-0.1, 0, 0.865), (0.32, 0.38, 0.008), "black"))
    for sx in (-0.25, 0.05):
        for sy in (-0.17, 0.17):
            parts.append(_cyl((sx, sy, 0.88), 0.085, 0.008, (0.3, 0.3, 0.3)))
    parts.append(_box((0.225, 0, 0.38), (0.005, 0.28, 0.2), "black"))
    parts.append(_box((0.24, 0, 0.63), (0.015, 0.26, 0.012), "metal"))
    parts += [_cyl((0.23, y, 0.76), 0.025, 0.015, "dark", "x") for y in (-0.24, -0.08, 0.08, 0.24)]
    parts.append(_box((-0.41, 0, 1.0), (0.01, 0.38, 0.13), "white"))
    return parts


def _washing_machine(rng):
    parts = [_box((-0.1, 0, 0.42), (0.3, 0.3, 0.42), "white")]
    parts.append(_cyl((0.205, 0, 0.38), 0.19, 0.01, "metal", "x"))
    parts.append(_cyl((0.215, 0, 0.38), 0.14, 0.01, (0.2, 0.25, 0.3), "x"))
    parts.append(_box((0.205, 0, 0.76), (0.005, 0.28, 0.05), (0.75, 0.75, 0.78)))
    parts.append(_cyl((0.215, 0.18, 0.76), 0.03, 0.01, "dark", "x"))
    return parts


def _toilet(rng):
    return [
        _cyl((0.05, 0, 0.11), 0.13, 0.11, "white"),
        _cyl((0.06, 0, 0.3), 0.21, 0.1, "white"),
        _cyl((0.06, 0, 0.41), 0.22, 0.012, (0.92, 0.92, 0.9)),
        _cyl((0.06, 0, 0.415), 0.15, 0.01, (0.55, 0.7, 0.8)),
        _box((-0.26, 0, 0.64), (0.1, 0.25, 0.24), "white"),
        _box((-0.26, 0, 0.89), (0.11, 0.26, 0.015), (0.92, 0.92, 0.9)),
        _box((-0.155, 0.17, 0.8), (0.02, 0.035, 0.012), "metal"),
    ]


def _bathtub(rng):
    parts = [_box((0, 0, 0.3), (0.45, 0.38, 0.24), "white")]
    parts.append(_box((0, 0, 0.55), (0.45, 0.38, 0.02), (0.95, 0.95, 0.93)))
    parts.append(_box((0.02, 0, 0.565), (0.4, 0.32, 0.005), (0.45, 0.65, 0.85)))
    parts += _legs(0.38, 0.31, 0.06, 0.04, "metal")
    parts.append(_cyl((-0.38, 0, 0.68), 0.02, 0.1, "metal"))
    parts.append(_cyl((-0.33, 0, 0.76), 0.02, 0.06, "metal", "x"))
    return parts


def _piano(rng):
    parts = [_box((-0.25, 0, 0.64), (0.18, 0.45, 0.6), "main")]
    parts.append(_box((-0.25, 0, 1.25), (0.2, 0.46, 0.02), "main"))
    parts.append(_box((-0.02, 0, 0.7), (0.1, 0.45, 0.04), "main"))
    parts.append(_box((0.05, 0, 0.76), (0.08, 0.42, 0.02), "white"))
    for k in range(-9, 10):
        if k % 7 in (2, 6):  # gaps in the black keys as on a real keyboard
            continue
        parts.append(_box((0.01, k * 0.042, 0.787), (0.045, 0.011, 0.008), "black"))
    parts += [_cyl((0.06, sy * 0.4, 0.34), 0.03, 0.34, "main") for sy in (-1, 1)]
    parts += [_box((0.0, y, 0.04), (0.04, 0.012, 0.006), (0.85, 0.7, 0.3)) for y in (-0.05, 0.05)]
    parts.append(_box((-0.07, 0, 0.95), (0.01, 0.25, 0.1), "main"))
    return parts


SHAPES: dict[str, Callable[[np.random.Generator], list[Part]]] = {
    "chair": _chair,
    "armchair": _armchair,
    "stool": _stool,
    "table": _table,
    "coffee_table": _coffee_table,
    "desk": _desk,
    "bed": _bed,
    "sofa": _sofa,
    "bench": _bench,
    "wardrobe": _wardrobe,
    "bookshelf": _bookshelf,
    "cabinet": _cabinet,
    "dresser": _dresser,
    "nightstand": _nightstand,
    "tv_stand": _tv_stand,
    "floor_lamp": _floor_lamp,
    "plant": _plant,
    "fridge": _fridge,
    "stove": _stove,
    "washing_machine": _washing_machine,
    "toilet": _toilet,
    "bathtub": _bathtub,
    "piano": _piano,
}
if set(SHAPES) != set(FURNITURE):  # keep the two tables in step
    raise RuntimeError(f"furniture shapes and FURNITURE differ: {sorted(set(SHAPES) ^ set(FURNITURE))}")

#: Kinds whose "main" colour is darkened (a piano is black or dark wood, whatever the layout's colour).
MAIN_COLOR_SCALE = {"piano": 0.3}


def furniture_parts(kind: str, seed: int = 0) -> list[Part]:
    """The primitives of one furniture kind.

    Args:
        kind: one of ``FURNITURE``.
        seed: seed for small per-object variation (books, leaves, vases).

    Returns:
        List of ``Part`` in the object's local frame.

    Example:
        >>> parts = furniture_parts("chair")
        >>> len(parts), parts[0].shape
        (9, 'box')
    """
    if kind not in SHAPES:
        raise ValueError(f"kind must be one of the {len(FURNITURE)} FURNITURE kinds, got {kind!r}")
    return SHAPES[kind](np.random.default_rng(seed))
